"""The progress of a sweep on stderr, on :class:`baselines.evaluation.progress.Progress`.

On a terminal: a bar of the trials (``nlink-train sweep``, with the running and left counts)
and under it one bar of the steps of each running trial; failures are written above the bars.
Otherwise: a line before the first trial and one per finished or failed trial::

    nlink-train sweep: [2/4 done, 1 running, 1 left] n=3 joints 10deg seed=1: success 100 %, ...
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from baselines.evaluation.progress import Progress, progress_mode
from train.sweep.runs import RunRow
from train.sweep.settings import PROG, Trial

__all__ = ["SweepProgress"]


class SweepProgress:
    """The sweep's progress: bars on a terminal, else a line per finished trial.

    Args:
        enabled: Show anything (``--no-progress`` turns it off).
        trials: Every trial of the grid.
        kept: Trials finished before (kept).
        backend: The backend's name, for the first line.
        workers: Trials at once, for the first line.
    """

    def __init__(
        self, enabled: bool, trials: Sequence[Trial], kept: int, backend: str, workers: int
    ) -> None:
        self.total = len(trials)
        self.done = kept
        self.failed = 0
        self.running: dict[int, Progress] = {}
        self.slots: dict[int, int] = {}
        self.labels = {t.index: t.label for t in trials}
        self.steps = {t.index: t.args.total_timesteps for t in trials}
        self.mode = progress_mode(enabled)
        self.overall = Progress(
            PROG, self.total, unit="trial", initial=kept, mode=self.mode, tenths=False, position=0
        )
        todo = self.total - kept
        if self.mode == "bar":
            self._postfix()
        elif todo:
            self.overall.line(
                f"{self.total} trials: {kept} finished before (kept), {todo} to run "
                f"({backend} backend, {workers} worker{'s' if workers != 1 else ''})"
            )
        else:
            self.overall.line(f"all {self.total} trials finished before (kept): nothing to run")

    @property
    def enabled(self) -> bool:
        """Whether anything shows."""
        return self.mode is not None

    def _left(self) -> int:
        return self.total - self.done - self.failed - len(self.running)

    def _counts(self) -> str:
        failed = f", {self.failed} failed" if self.failed else ""
        return (
            f"{self.done}/{self.total} done, {len(self.running)} running, "
            f"{self._left()} left{failed}"
        )

    def _postfix(self) -> None:
        failed = f", {self.failed} failed" if self.failed else ""
        self.overall.postfix(f"{len(self.running)} running, {self._left()} left{failed}")

    def update(self, index: int, steps: int) -> None:
        """A trial reported its steps (0: it started)."""
        if not self.enabled:
            return
        if index not in self.running:
            mode = None
            slot = 0
            if self.mode == "bar":
                mode = "bar"
                slot = min(set(range(1, len(self.running) + 2)) - set(self.slots.values()))
                self.slots[index] = slot
            self.running[index] = Progress(
                f"  {self.labels[index]}",
                self.steps[index],
                unit="step",
                mode=mode,
                position=slot,
                leave=False,
            )
            self._postfix()
        self.running[index].advance_to(steps)

    def finished(self, index: int, row: RunRow | None, error: str | None) -> None:
        """A trial finished (``row``, its first row) or failed (``error``)."""
        if not self.enabled:
            return
        trial_bar = self.running.pop(index, None)
        self.slots.pop(index, None)
        if trial_bar is not None:
            trial_bar.close()
        label = self.labels[index]
        if error is None:
            self.done += 1
        else:
            self.failed += 1
        if self.mode == "bar":
            if error is None:
                self.overall.update()
            else:
                self.overall.line(f"{label} FAILED: {error}")
            self._postfix()
            return
        if error is not None:
            self.overall.line(f"[{self._counts()}] {label}: FAILED: {error}")
            return
        if row is None:
            raise ValueError(f"trial {label} finished without a row")
        cycles = row.cycles_median
        cycles_text = f"{cycles:.0f}" if math.isfinite(cycles) else "-"
        self.overall.line(
            f"[{self._counts()}] {label}: success {100 * row.success_rate:.0f} %, "
            f"median cycles {cycles_text} (train {row.train_wall_s:.1f} s, "
            f"eval {row.eval_wall_s:.1f} s)"
        )

    def close(self) -> None:
        """Close every bar."""
        for trial_bar in self.running.values():
            trial_bar.close()
        self.running.clear()
        self.overall.close()
