"""Choosing a run: on its validation-split numbers (``validation.csv``), never on the reported ones.

The evaluation protocol (``docs/semantics.md``, "Evaluation protocol"; :mod:`chain_env.splits`)
keeps what chooses apart from what is reported: a run's ``eval.csv`` (the test split by
default) is reported, its ``validation.csv`` (:data:`train.eval_table.VALIDATION_CSV`, written
by :func:`train.evaluate.evaluate_run` on the validation split's first ``validation_episodes``
episodes) is what choosing reads. Everything here reads ``validation.csv`` only, and refuses a
run without one (:class:`SelectionError`, naming the file and how to write it).

A run's goals at each chain length it was evaluated at, PPO against CCD on the same validation
episodes (issue 20's targets):

* ``success``: PPO's success rate at least CCD's;
* ``ratio``: PPO's paired median cycle ratio at most :data:`GOAL_RATIO`;
* ``tail``: PPO's 90th percentile of the cycles (unreached at the cap) at most CCD's.

:func:`choose_run` picks, among runs, the one meeting every goal at every length; where several
do (or none), the one meeting the most, then the lowest mean median ratio over its lengths,
then the first given. :func:`write_selection` writes ``selection.md``, a choice per group of
runs (``nlink-train sweep``: one per action mode and max step, :mod:`train.sweep.driver`);
:func:`train.shared.ship_run` records a shipped run's validation rows as its selection.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from baselines.evaluation.table import write_atomic
from chain_env.splits import VALIDATION
from train.eval_table import EVAL_TABLE, VALIDATION_CSV, EvalRow

__all__ = [
    "GOALS",
    "GOAL_RATIO",
    "SELECTION_MD",
    "Candidate",
    "Selection",
    "SelectionError",
    "choose_run",
    "goals_met",
    "read_validation",
    "selection_markdown",
    "write_selection",
]

GOAL_RATIO = 0.8
"""Largest paired median cycle ratio PPO / CCD that meets the ``ratio`` goal."""
GOALS: tuple[str, ...] = ("success", "ratio", "tail")
"""The goals at one chain length, in the order :attr:`Candidate.goals` gives them."""
SELECTION_MD = "selection.md"
_EVAL_MD = "eval.md"  # the evaluation's last file: without it validation.csv may be stale


class SelectionError(ValueError):
    """A run that cannot be chosen among: no ``validation.csv``, or one of other episodes."""


@dataclass(frozen=True)
class Candidate:
    """One run's validation numbers and goals.

    Attributes:
        run: The run directory.
        rows: Its ``validation.csv`` by chain length and policy.
        goals: Per chain length, whether each of :data:`GOALS` is met.
    """

    run: Path
    rows: dict[int, dict[str, EvalRow]]
    goals: dict[int, tuple[bool, ...]]

    @property
    def met(self) -> int:
        """Goals met over every chain length."""
        return sum(sum(flags) for flags in self.goals.values())

    @property
    def all_met(self) -> bool:
        """Whether every goal is met at every chain length."""
        return all(all(flags) for flags in self.goals.values())

    @property
    def mean_ratio(self) -> float:
        """PPO's median cycle ratio to CCD, averaged over the lengths (``inf`` if unknown)."""
        ratios = [table["PPO"].median_ratio for table in self.rows.values()]
        finite = [r for r in ratios if math.isfinite(r)]
        return sum(finite) / len(finite) if finite and len(finite) == len(ratios) else math.inf


@dataclass(frozen=True)
class Selection:
    """What :func:`choose_run` chose and among what."""

    chosen: Candidate
    candidates: tuple[Candidate, ...]


def read_validation(run_dir: str | Path) -> dict[int, dict[str, EvalRow]]:
    """A run's ``validation.csv`` by chain length and policy (PPO and CCD at every length).

    Raises:
        SelectionError: Naming the file: missing (or the evaluation not finished), unreadable,
            not of the validation split, or without PPO and CCD at a length.
    """
    directory = Path(run_dir)
    path = directory / VALIDATION_CSV
    how = "choosing reads validation-split numbers only; `nlink-train evaluate RUN_DIR` writes it"
    if not path.is_file() or not (directory / _EVAL_MD).is_file():
        what = "is missing" if not path.is_file() else f"has no {_EVAL_MD} beside it"
        raise SelectionError(f"{str(path)!r} {what}: {how}")
    try:
        rows, dropped = EVAL_TABLE.read(path)
    except (OSError, ValueError) as exc:
        raise SelectionError(f"{str(path)!r} cannot be read ({exc}): {how}") from None
    if dropped or not rows:
        raise SelectionError(f"{str(path)!r} holds {dropped} line(s) that do not parse: {how}")
    tables: dict[int, dict[str, EvalRow]] = {}
    for row in rows:
        if row.split != VALIDATION.name:
            raise SelectionError(
                f"{str(path)!r} holds episodes of the {row.split} split from seed "
                f"{row.first_seed}, not the validation split's: {how}"
            )
        tables.setdefault(row.n_links, {})[row.policy] = row
    for n, table in tables.items():
        lacking = [name for name in ("PPO", "CCD") if name not in table]
        if lacking:
            raise SelectionError(f"{str(path)!r} has no row of {', '.join(lacking)} at n {n}")
    return tables


def goals_met(
    success: float, ccd_success: float, median_ratio: float, p90: float, ccd_p90: float
) -> tuple[bool, ...]:
    """Each of :data:`GOALS` at one chain length, from a policy's and CCD's paired numbers."""
    return (
        success >= ccd_success,
        median_ratio <= GOAL_RATIO,  # nan (no pairing) meets nothing
        p90 <= ccd_p90,
    )


def _goals(table: dict[str, EvalRow]) -> tuple[bool, ...]:
    ppo, ccd = table["PPO"], table["CCD"]
    return goals_met(
        ppo.success_rate, ccd.success_rate, ppo.median_ratio,
        ppo.cycles_p90_capped, ccd.cycles_p90_capped,
    )  # fmt: skip


def choose_run(run_dirs: Sequence[str | Path]) -> Selection:
    """The run to keep among ``run_dirs``, on their ``validation.csv`` (module docstring).

    Raises:
        SelectionError: If ``run_dirs`` is empty or a run has no usable ``validation.csv``
            (every run is read before any is chosen).
    """
    if not run_dirs:
        raise SelectionError("choosing a run needs at least one run directory")
    candidates = []
    for run_dir in run_dirs:
        rows = read_validation(run_dir)
        goals = {n: _goals(table) for n, table in sorted(rows.items())}
        candidates.append(Candidate(Path(run_dir), rows, goals))
    # max() keeps the first of equals: the order given breaks the last tie.
    chosen = max(candidates, key=lambda c: (c.all_met, c.met, -c.mean_ratio))
    return Selection(chosen, tuple(candidates))


def selection_markdown(selection: Selection, title: str = "") -> str:
    """A Markdown section: the chosen run and every candidate's goals per length."""
    lines = [
        f"## {title or 'Choice on the validation split'}",
        "",
        f"Chosen: `{selection.chosen.run.name}` ({selection.chosen.run}), from its "
        f"{VALIDATION_CSV} (the validation split's episodes, never the reported split's). "
        f"Goals at each n, PPO against CCD on the same episodes: success at least CCD's; "
        f"median cycle ratio at most {GOAL_RATIO:g}; 90th percentile of the cycles "
        "(unreached at the cap) at most CCD's.",
        "",
        "| run | n | success PPO / CCD | median ratio | p90 (all) PPO / CCD | goals met |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for candidate in selection.candidates:
        mark = " (chosen)" if candidate is selection.chosen else ""
        for n, table in candidate.rows.items():
            ppo, ccd = table["PPO"], table["CCD"]
            met = ", ".join(g for g, ok in zip(GOALS, candidate.goals[n], strict=True) if ok)
            lines.append(
                f"| {candidate.run.name}{mark} | {n} | {100 * ppo.success_rate:.0f} % / "
                f"{100 * ccd.success_rate:.0f} % | {ppo.median_ratio:.3g} "
                f"| {ppo.cycles_p90_capped:.0f} / {ccd.cycles_p90_capped:.0f} | {met or '-'} |"
            )
    return "\n".join(lines) + "\n"


def write_selection(path: str | Path, groups: Sequence[tuple[str, Sequence[str | Path]]]) -> Path:
    """Write ``selection.md``: :func:`choose_run` of each ``(title, run directories)`` group.

    A group whose runs cannot be chosen among (a run without ``validation.csv``) gets the
    refusal's message instead of a choice; the file is written whole (atomically).

    Returns:
        ``path``.
    """
    parts = [
        "# NLinkChain sweep: the runs chosen on the validation split",
        "",
        "Each choice reads the runs' validation.csv only; every reported number (eval.csv, "
        "runs.csv, the leaderboard) is of the held-out split (docs/semantics.md, 'Evaluation "
        "protocol').",
        "",
    ]
    for title, run_dirs in groups:
        try:
            parts.append(selection_markdown(choose_run(run_dirs), title))
        except SelectionError as exc:
            parts.append(f"## {title}\n\nNo choice: {exc}\n")
    target = Path(path)
    write_atomic(target, "\n".join(parts))
    return target
