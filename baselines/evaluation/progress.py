"""One progress reporter on stderr: a tqdm bar on a terminal, plain lines otherwise, or nothing.

The one copy of this plumbing (``nlink-eval paper`` and ``policies``, ``nlink-train ppo`` and
``sweep``). :func:`progress_mode` picks how: ``None`` when progress is off (``--no-progress``),
``"bar"`` when stderr is a terminal (:func:`stderr_is_terminal`) or a bar is asked for, else
``"lines"``. :class:`Progress` counts units of work toward a total:

* ``update(n)`` / ``advance_to(done)`` count work; on a bar they move it, as lines (with
  ``tenths``) they print one line per tenth of the total reached::

      <label>: <done> / <total> <unit>s (<pct> %), <rate> <unit>s/s, <elapsed> s

* ``event(text)`` reports something that happened (a block done, a trial failed): a line
  ``<label>: <text>`` in lines mode, written above the bar on a terminal (or, with
  ``bar_events=False``, only in lines mode); ``postfix(text)`` sets the bar's postfix (bar only);
* ``close()`` (or leaving its ``with`` block) closes the bar. Nothing is printed when off.

A reporter made with ``position`` / ``leave=False`` is a nested bar (the sweep's one bar per
running trial under its overall bar). ``sys.stderr`` is looked up when the reporter is made, so
a test that replaces it sees the output.

Example::

    with Progress("nlink-eval paper", total, unit="solve", initial=kept, enabled=show) as bar:
        for key in todo:
            ...
            bar.update()
"""

from __future__ import annotations

import sys
import time
from typing import Any, Literal

__all__ = ["Mode", "Progress", "progress_mode", "stderr_is_terminal"]

Mode = Literal["bar", "lines"]


def stderr_is_terminal() -> bool:
    """Whether ``sys.stderr`` is a terminal (``False`` for a replaced or closed stderr)."""
    try:
        return bool(sys.stderr.isatty())
    except (AttributeError, ValueError):
        return False


def progress_mode(enabled: bool, bar: bool | None = None) -> Mode | None:
    """How to show progress: ``None`` (off), ``"bar"`` or ``"lines"``.

    Args:
        enabled: Progress is on (``--no-progress`` turns it off).
        bar: ``True`` asks for a bar even off a terminal, ``False`` for lines even on one;
            ``None`` picks a bar on a terminal (:func:`stderr_is_terminal`).
    """
    if not enabled:
        return None
    if bar is None:
        bar = stderr_is_terminal()
    return "bar" if bar else "lines"


class Progress:
    """Progress of one job toward ``total`` units, on stderr (see the module docstring).

    Args:
        label: The job's name: the bar's description and every line's prefix.
        total: Units of work in all.
        unit: The unit's name (singular: ``"solve"``, ``"episode"``, ``"step"``).
        initial: Units done before (a resumed run's).
        enabled: Progress is on; ignored when ``mode`` is given.
        mode: ``"bar"``, ``"lines"`` or ``None`` (off) as :func:`progress_mode` gives; by
            default ``progress_mode(enabled)``.
        tenths: In lines mode, print a line per tenth of ``total`` reached.
        bar_events: Write :meth:`event` lines above the bar too (on a terminal).
        mininterval: The bar's least seconds between redraws.
        position: The bar's line (0 the first; nested bars below it).
        leave: Keep the bar on screen when closed.
    """

    def __init__(
        self,
        label: str,
        total: int,
        *,
        unit: str = "item",
        initial: int = 0,
        enabled: bool = True,
        mode: Mode | Literal["auto"] | None = "auto",
        tenths: bool = True,
        bar_events: bool = True,
        mininterval: float = 0.5,
        position: int | None = None,
        leave: bool = True,
    ) -> None:
        self.label = label
        self.total = int(total)
        self.unit = unit
        self.done = int(initial)
        self.mode: Mode | None = progress_mode(enabled) if mode == "auto" else mode
        self.tenths = tenths
        self.bar_events = bar_events
        self._file = sys.stderr
        self._start = time.perf_counter()
        self._initial = self.done
        self._tenth = self._tenth_of(self.done)
        self.bar: Any = None
        if self.mode == "bar":
            from tqdm import tqdm

            self.bar = tqdm(
                total=self.total,
                initial=self.done,
                desc=label,
                unit=unit,
                mininterval=mininterval,
                position=position,
                leave=leave,
                dynamic_ncols=True,
                file=self._file,
            )

    def _tenth_of(self, done: int) -> int:
        return min(10, 10 * done // self.total) if self.total > 0 else 10

    def line(self, text: str) -> None:
        """Print ``<label>: <text>`` on stderr (in any mode but off; above a bar)."""
        if self.mode is None:
            return
        if self.bar is not None:
            self.bar.write(f"{self.label}: {text}", file=self._file)
        else:
            print(f"{self.label}: {text}", file=self._file, flush=True)

    def update(self, n: int = 1) -> None:
        """Count ``n`` more units done."""
        self.advance_to(self.done + n)

    def advance_to(self, done: int) -> None:
        """Count ``done`` units done in all (capped at ``total`` on the bar)."""
        self.done = int(done)
        if self.bar is not None:
            self.bar.update(min(self.done, self.total) - self.bar.n)
            return
        if self.mode != "lines" or not self.tenths:
            return
        tenth = self._tenth_of(self.done)
        if tenth <= self._tenth:
            return
        self._tenth = tenth
        elapsed = time.perf_counter() - self._start
        rate = (self.done - self._initial) / elapsed if elapsed > 0 else float("nan")
        percent = 100 * min(self.done, self.total) // self.total if self.total > 0 else 100
        self.line(
            f"{self.done} / {self.total} {self.unit}s ({percent} %), "
            f"{rate:.0f} {self.unit}s/s, {elapsed:.1f} s"
        )

    def event(self, text: str) -> None:
        """Report an event: a line in lines mode, above the bar with ``bar_events``."""
        if self.bar is not None and not self.bar_events:
            return
        self.line(text)

    def postfix(self, text: str, refresh: bool = True) -> None:
        """Set the bar's postfix (nothing in lines mode)."""
        if self.bar is not None:
            self.bar.set_postfix_str(text, refresh=refresh)

    def close(self) -> None:
        """Close the bar, if any (lines need no closing)."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
