"""The learned policy on the paper's points and paths: ``nlink-eval paper --learned``.

The shipped size-generalising policy (:func:`baselines.learned.load_learned`), or another
exported policy directory, is evaluated where the paper evaluates CCD and iCCD: every size ``n``
of the grid and every max step of the grid that the policy supports, paper points 1-3 and paper
paths 1-3, from the straight chain, under the grid's error limit, cap (``10000 n`` cycles per
solve or waypoint; a cycle is one env step in cyclic mode, as for CCD) and waypoint spacing. A
step or size the policy does not support is not evaluated and is listed as such
(:class:`LearnedSuite`); a policy that fits no cell of the grid, or whose files are missing or
malformed, is refused before any work (:func:`load_suite`).

**The solver.** Each row is one :func:`baselines.solve.solve` (a point) or
:func:`baselines.solve.solve_path` (a path) of method ``"learned"`` (the policy's env episodes
in one compiled kernel, :mod:`baselines.learned_solve`, bit for bit the env's), so its counts
follow the solve's semantics (``docs/semantics.md``) and its ``time_s`` is the solve's own wall
time, comparable with CCD's in ``results.csv``. :func:`run_learned` runs the rows on
``threads`` threads (the kernel releases the GIL), the costliest first (paths before points,
larger ``n`` first), so that a long path does not start last.

**learned.csv.** One :class:`LearnedRow` per ``(policy, task, index, step, n)``, in the
conventions of ``results.csv`` (:class:`baselines.evaluation.results_csv.ResultRow`: ``task``,
``index``, ``waypoints``, ``joint_updates`` = cycles, the joints that moved in ``extra``),
appended and flushed as each solve ends, so an interrupted run loses only the solves in
progress. The policy's identity is :func:`policy_identity`, a digest of its two files (so a row
of other weights is never taken for this policy's); its JSON ``provenance`` is copied into every
row (at most :data:`baselines.learned_settings.MAX_PROVENANCE_BYTES`, as the loader refuses a
larger one). :func:`prepare_learned` applies ``results.csv``'s resume rules: with ``resume``
every row that parses, is possible and ran under the grid's settings and with the policy's
provenance is kept, and only the missing solves run; rows of other policies or outside the grid
are kept as they are. A ``learned.csv`` of the format before the paths (a ``point`` column, rows
of lockstep episodes) is replaced, its rows run again, with a note.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import hashlib
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from baselines.evaluation.csv_fields import (
    NON_NEGATIVE,
    POSITIVE,
    STEP,
    Bounds,
    Choice,
)
from baselines.evaluation.grid import Grid
from baselines.evaluation.lock import refuse_symlink_loop
from baselines.evaluation.table import Table

__all__ = [
    "LEARNED",
    "LEARNED_COLUMNS",
    "LEARNED_METHOD",
    "LEARNED_NAME",
    "LEARNED_RULES",
    "LEARNED_TASKS",
    "OLD_LEARNED_COLUMNS",
    "LearnedKey",
    "LearnedRow",
    "LearnedSuite",
    "load_suite",
    "policy_identity",
    "prepare_learned",
    "read_learned",
    "run_learned",
    "scan_learned",
    "solve_learned_key",
    "stale_reason",
    "warm_up",
    "write_learned",
]

LEARNED_NAME = "learned.csv"
LEARNED_METHOD = "learned"
"""The ``method`` column of every row (the report's label of the policy)."""
LEARNED_TASKS: tuple[str, ...] = ("point", "path")

LearnedKey = tuple[str, str, int, float, int]
"""``(policy, task, index, max_step_deg, n_links)``: one row of ``learned.csv``."""

OLD_LEARNED_COLUMNS: tuple[str, ...] = (
    "method", "policy", "n_links", "max_step_deg", "point", "reached", "cycles", "final_error",
    "time_s", "joint_updates", "schedule", "error_limit", "max_cycles", "provenance",
)  # fmt: skip
"""The header of ``learned.csv`` before the paths (points in lockstep): replaced, not resumed."""


def _key(policy: str, task: str, index: int, step: float, n_links: int) -> LearnedKey:
    return (str(policy), str(task), int(index), float(step), int(n_links))


# ---------------------------------------------------------------------------------------------
# The schema
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LearnedRow:
    """One solve of the learned policy on a paper point or path, as ``learned.csv`` holds it.

    The counts are those of :class:`baselines.result.SolveResult`, as in ``results.csv``.

    Attributes:
        method: :data:`LEARNED_METHOD`.
        policy: The policy's identity (:func:`policy_identity`).
        task: ``"point"`` or ``"path"``.
        index: The paper point or path, 1-3.
        max_step_deg: The max step [deg].
        n_links: Number of unit links.
        reached: The solve reached its target (every waypoint of a path) within the cap.
        cycles: Env steps (cycles: one joint update each, in cyclic mode), summed over waypoints.
        final_error: ``|p_n - t|`` at the end.
        time_s: Wall time of the compiled solve [s] (comparable with ``results.csv``'s).
        joint_updates: The solve's ``joint_updates``: its cycles (as CCD's).
        position_updates: The paper's cost model, ``sum (n - i)`` over the updated joints ``i``.
        waypoints: Targets solved in sequence (1 for a point).
        waypoints_reached: How many of them were reached.
        schedule: The cyclic schedule the policy acted in (its settings').
        error_limit: The error limit of the solve.
        max_cycles: The cap per solve (per waypoint).
        extra: ``{"joint_moves": cycles whose joint moved}`` (the env's ``joint_updates``).
        provenance: The policy's JSON ``provenance`` (how it was made).
    """

    method: Annotated[str, Choice((LEARNED_METHOD,))]
    policy: str
    task: Annotated[str, Choice(LEARNED_TASKS)]
    index: Annotated[int, Bounds(1, 3)]
    max_step_deg: Annotated[float, STEP, POSITIVE]
    n_links: Annotated[int, Bounds(1)]
    reached: bool
    cycles: Annotated[int, NON_NEGATIVE]
    final_error: Annotated[float, NON_NEGATIVE]
    time_s: Annotated[float, NON_NEGATIVE]
    joint_updates: Annotated[int, NON_NEGATIVE]
    position_updates: Annotated[int, NON_NEGATIVE]
    waypoints: Annotated[int, Bounds(1)]
    waypoints_reached: Annotated[int, NON_NEGATIVE]
    schedule: Annotated[str, Choice(("ccd", "iccd"))]
    error_limit: Annotated[float, POSITIVE]
    max_cycles: Annotated[int, NON_NEGATIVE]
    extra: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    provenance: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def key(self) -> LearnedKey:
        """``(policy, task, index, max_step_deg, n_links)``."""
        return _key(self.policy, self.task, self.index, self.max_step_deg, self.n_links)

    def to_csv(self) -> dict[str, str]:
        """The row as CSV strings keyed by :data:`LEARNED_COLUMNS`."""
        return LEARNED.to_csv(self)

    def violations(self) -> list[str]:
        """The schema's rules this row breaks (none for a row a solve gave).

        Each field's type rule and :class:`~baselines.evaluation.csv_fields.Bounds` first, then
        every rule of :data:`LEARNED_RULES` that fails, by its description.
        """
        return LEARNED.violations(self)

    @classmethod
    def from_csv(cls, record: Mapping[str, str | None], *, validate: bool = True) -> LearnedRow:
        """Parse one CSV record (as :class:`csv.DictReader` gives it).

        Raises:
            ValueError: On a missing column or a value that does not parse, naming it, or (with
                ``validate``) a value the schema rules out, naming the rule.
        """
        return LEARNED.from_csv(record, validate)  # type: ignore[arg-type]


def _solved_waypoints(row: LearnedRow) -> int:
    # A path stops at its first waypoint not reached: that one was solved too.
    return row.waypoints if row.reached else min(row.waypoints, row.waypoints_reached + 1)


def _moves_fit(row: LearnedRow) -> bool:
    moves = row.extra.get("joint_moves", 0)
    return isinstance(moves, int) and not isinstance(moves, bool) and 0 <= moves <= row.cycles


LEARNED_RULES: tuple[tuple[str, Callable[[LearnedRow], bool]], ...] = (
    (
        "reached must be final_error < error_limit",
        lambda r: r.reached == (r.final_error < r.error_limit),
    ),
    ("waypoints_reached must be <= waypoints", lambda r: r.waypoints_reached <= r.waypoints),
    (
        "reached must be waypoints_reached == waypoints",
        lambda r: r.reached == (r.waypoints_reached == r.waypoints),
    ),
    ("a point row must have 1 waypoint", lambda r: r.task == "path" or r.waypoints == 1),
    ("joint_updates must equal cycles", lambda r: r.joint_updates == r.cycles),
    (
        "position_updates must lie in [cycles, n_links cycles]",
        lambda r: r.cycles <= r.position_updates <= r.n_links * r.cycles,
    ),
    (
        "cycles must be <= max_cycles per waypoint solved",
        lambda r: r.cycles <= r.max_cycles * _solved_waypoints(r),
    ),
    ("a row not reached must have run its cap", lambda r: r.reached or r.cycles >= r.max_cycles),
    ("extra's joint_moves must be an integer in [0, cycles]", _moves_fit),
)
"""The rules between fields of :class:`LearnedRow`: ``(description, holds(row))`` (those of
``results.csv``'s CCD rows, :data:`baselines.evaluation.results_csv.ROW_RULES`)."""

LEARNED: Table[LearnedRow] = Table(LearnedRow, kind="learned-policy file", rules=LEARNED_RULES)
"""The table of the file (:class:`baselines.evaluation.table.Table`)."""

LEARNED_COLUMNS: tuple[str, ...] = LEARNED.columns
"""The columns: the fields of :class:`LearnedRow`, in order."""


# The file's reading and writing are its table's (:class:`~baselines.evaluation.table.Table`).
scan_learned = LEARNED.scan
"""Read ``learned.csv`` line by line: ``(line number, row)`` kept, the lines dropped."""
read_learned = LEARNED.read
"""The complete, possible rows of ``learned.csv`` and the number of lines dropped."""
write_learned = LEARNED.write
"""Write ``learned.csv`` whole (header and rows), atomically."""


# ---------------------------------------------------------------------------------------------
# The policy and what of the grid it covers
# ---------------------------------------------------------------------------------------------


def policy_identity(directory: str | Path) -> str:
    """The identity of the policy in ``directory``: ``"sha256:"`` and 16 hex digits.

    A digest of its settings file then its weights file (:data:`baselines.learned.SETTINGS_FILE`,
    :data:`~baselines.learned.WEIGHTS_FILE`): the same files give the same identity wherever
    they lie, and other weights or settings another.

    Raises:
        ValueError: If a file is missing or cannot be read.
    """
    from baselines.learned import SETTINGS_FILE, WEIGHTS_FILE

    digest = hashlib.sha256()
    for name in (SETTINGS_FILE, WEIGHTS_FILE):
        path = Path(directory) / name
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise ValueError(f"cannot read the learned policy file {str(path)!r}: {exc}") from None
        digest.update(name.encode("utf-8") + b"\0" + len(data).to_bytes(8, "little") + data)
    return "sha256:" + digest.hexdigest()[:16]


@dataclass(frozen=True)
class LearnedSuite:
    """A loaded policy and the part of a grid it is evaluated on (:func:`load_suite`).

    Attributes:
        directory: Where its files lie.
        identity: :func:`policy_identity` of its files.
        settings: Its :class:`~baselines.learned.LearnedSettings`.
        policies: One :class:`~baselines.learned.LearnedPolicy` per max step of the grid it
            supports, in the grid's order.
        n_values: The sizes of the grid it supports, in the grid's order.
        indices: The paper points of the grid.
        unsupported_steps: The grid's max steps it does not support (not evaluated).
        unsupported_n: The grid's sizes it does not support (not evaluated).
    """

    directory: Path
    identity: str
    settings: Any
    policies: Mapping[float, Any]
    n_values: tuple[int, ...]
    indices: tuple[int, ...]
    unsupported_steps: tuple[float, ...] = ()
    unsupported_n: tuple[int, ...] = ()

    @property
    def steps(self) -> tuple[float, ...]:
        """The max steps evaluated, in the grid's order."""
        return tuple(self.policies)

    @property
    def provenance(self) -> dict[str, Any]:
        """The policy's JSON ``provenance`` (a copy)."""
        return dict(self.settings.provenance)

    def keys(self) -> list[LearnedKey]:
        """Every solve of the evaluation, in order: by task, index, step, then size (the grid's)."""
        return [
            _key(self.identity, task, index, step, n)
            for task in LEARNED_TASKS
            for index in self.indices
            for step in self.steps
            for n in self.n_values
        ]

    def not_evaluated(self) -> list[str]:
        """What of the grid is not evaluated, one phrase each (empty when all is)."""
        settings = self.settings
        phrases = []
        if self.unsupported_steps:
            shown = ", ".join(f"{s:g}°" for s in self.unsupported_steps)
            supported = ", ".join(f"{s:g}°" for s in settings.max_step_deg)
            phrases.append(f"max step {shown} (the policy supports {supported})")
        if self.unsupported_n:
            shown = ", ".join(str(n) for n in self.unsupported_n)
            phrases.append(
                f"n = {shown} (the policy supports n = {settings.min_links}..{settings.max_links})"
            )
        return phrases


def load_suite(grid: Grid, directory: str | Path | None = None) -> LearnedSuite:
    """Load the learned policy for every max step of ``grid`` it supports.

    Args:
        grid: The paper's grid (its sizes, steps, points and error limit).
        directory: The exported policy's directory; ``None`` for the shipped one
            (:data:`baselines.learned.LEARNED_DIR`).

    Returns:
        The :class:`LearnedSuite`: a policy per supported step, the supported sizes and what is
        not evaluated.

    Raises:
        ValueError: If torch is missing, a file is missing or malformed, the policy supports
            none of the grid's steps or sizes, or its error limit is not the grid's
            (:class:`~baselines.learned.UnsupportedSettingsError` for the last three); before
            anything is evaluated.
    """
    from baselines.learned import LEARNED_DIR, UnsupportedSettingsError, load_learned

    folder = LEARNED_DIR if directory is None else Path(directory)
    refuse_symlink_loop(folder, "learned policy directory")
    if not folder.is_dir():
        what = "is not a directory" if folder.exists() else "does not exist"
        raise ValueError(f"learned policy directory {str(folder)!r} {what}")
    policies: dict[float, Any] = {}
    unsupported: list[float] = []
    refusal = ""
    for step in map(float, grid.steps):
        try:
            policies[step] = load_learned(step, folder)
        except UnsupportedSettingsError as exc:
            unsupported.append(step)
            refusal = str(exc)
        except ImportError as exc:  # torch is an optional dependency (the train extra)
            raise ValueError(
                f"--learned needs torch to read the policy's weights ({exc}); install the "
                "train extra: pip install 'nlink-chain[train]'"
            ) from None
    steps_text = ", ".join(f"{s:g}" for s in grid.steps)
    if not policies:
        raise UnsupportedSettingsError(
            f"the learned policy in {str(folder)!r} supports none of the grid's max steps "
            f"({steps_text} deg): {refusal}"
        )
    settings = next(iter(policies.values())).settings
    if not math.isclose(settings.error_limit, grid.error_limit):
        raise UnsupportedSettingsError(
            f"the learned policy in {str(folder)!r} is scaled for error_limit "
            f"{settings.error_limit!r}, the grid's is {grid.error_limit!r}"
        )
    n_values: list[int] = []
    unsupported_n: list[int] = []
    for n in grid.n_values:
        try:
            settings.check(int(n), next(iter(policies)))
            n_values.append(int(n))
        except UnsupportedSettingsError:
            unsupported_n.append(int(n))
    if not n_values:
        shown = ", ".join(str(n) for n in grid.n_values)
        raise UnsupportedSettingsError(
            f"the learned policy in {str(folder)!r} supports n_links "
            f"{settings.min_links}..{settings.max_links}, none of the grid's ({shown})"
        )
    return LearnedSuite(
        directory=folder,
        identity=policy_identity(folder),
        settings=settings,
        policies=policies,
        n_values=tuple(n_values),
        indices=tuple(int(i) for i in grid.indices),
        unsupported_steps=tuple(unsupported),
        unsupported_n=tuple(unsupported_n),
    )


# ---------------------------------------------------------------------------------------------
# learned.csv: fresh or resumed
# ---------------------------------------------------------------------------------------------


def stale_reason(row: LearnedRow, grid: Grid, suite: LearnedSuite) -> str | None:
    """Why a row of one of ``suite``'s solves did not run under the settings, if it did not.

    Its error limit and cap must be the grid's, its schedule and provenance the policy's.
    """
    expected: dict[str, Any] = {
        "error_limit": grid.error_limit,
        "max_cycles": grid.cap(row.n_links),
        "schedule": suite.settings.schedule,
    }
    for name, value in expected.items():
        if getattr(row, name) != value:
            return f"{name} {getattr(row, name)!r}, the grid's is {value!r}"
    # The identity is a digest of the policy's files, provenance included, so a row of this
    # identity whose provenance differs was edited after it was written.
    if dict(row.provenance) != suite.provenance:
        return "provenance that is not the policy's"
    return None


def prepare_learned(
    path: str | Path, resume: bool, grid: Grid, suite: LearnedSuite
) -> tuple[dict[LearnedKey, LearnedRow], list[str]]:
    """Start ``learned.csv``: fresh (replacing any old file) or resumed.

    With ``resume`` the rows of an existing file are kept when they parse and are possible
    (the first of duplicate keys) and, for one of ``suite``'s solves, ran under the grid's
    settings (:func:`stale_reason`); every other line is dropped, so that its episode runs
    again. Rows of other policies or cells are kept. The file is rewritten with the kept rows.

    Returns:
        The kept rows by key, and one note per line dropped (``"line 7: ..."``).

    Raises:
        ValueError: If ``path`` is a directory, or (with ``resume``) an existing file is not
            one that ``nlink-eval`` wrote.
    """
    ours = set(suite.keys())

    def stale(row: LearnedRow) -> str | None:
        return stale_reason(row, grid, suite) if row.key in ours else None

    older = resume and _older_format(Path(path))
    resumed = LEARNED.resume(path, resume and not older, stale=stale)
    resumed.sort_notes()
    notes = list(resumed.notes)
    if older:
        notes.insert(
            0,
            "line 1: a learned.csv of the format before the paths (lockstep episodes of the "
            "points): replaced, every solve run again",
        )
    return resumed.rows, notes  # type: ignore[return-value]


def _older_format(path: Path) -> bool:
    """Whether ``path`` is a ``learned.csv`` with :data:`OLD_LEARNED_COLUMNS`' header."""
    import csv

    try:
        with path.open(newline="", encoding="utf-8") as handle:
            header = next(csv.reader(handle), None)
    except (OSError, UnicodeDecodeError, csv.Error):
        return False
    return header is not None and tuple(header) == OLD_LEARNED_COLUMNS


# ---------------------------------------------------------------------------------------------
# The solves: each a compiled learned solve, on threads
# ---------------------------------------------------------------------------------------------


def solve_learned_key(suite: LearnedSuite, grid: Grid, key: LearnedKey) -> LearnedRow:
    """The solve that ``key = (policy, task, index, step, n)`` names, as its row.

    A point is :func:`baselines.solve.solve`, a path :func:`baselines.solve.solve_path`, both
    of method ``"learned"`` with the suite's policy for the step, under ``grid``'s error limit,
    cap and waypoint spacing.

    Raises:
        ValueError: If the key is not one of the suite's (its policy, step, size or task).
    """
    policy, task, index, step, n = key
    if policy != suite.identity or step not in suite.policies or n not in suite.n_values:
        raise ValueError(f"{key} is not a solve of the suite ({suite.identity})")
    # Imported here: the report and the CLI code do not depend on the solvers.
    from baselines.solve import solve, solve_path

    settings = {
        "error_limit": grid.error_limit,
        "max_cycles": grid.cap(n),
        "policy": suite.policies[step],
    }
    if task == "path":
        result = solve_path("learned", n, index, step, spacing=grid.path_spacing, **settings)
    elif task == "point":
        result = solve("learned", n, index, step, **settings)
    else:
        raise ValueError(f"task must be 'point' or 'path', got {task!r}")
    values = {
        name: LEARNED.coerce(name, getattr(result, name))
        for name in (
            "reached", "cycles", "final_error", "time_s", "joint_updates", "position_updates",
            "waypoints", "waypoints_reached", "error_limit", "max_cycles", "extra",
        )
    }  # fmt: skip
    return LearnedRow(
        method=LEARNED_METHOD,
        policy=suite.identity,
        task=task,
        index=index,
        max_step_deg=step,
        n_links=n,
        schedule=str(suite.settings.schedule),
        provenance=suite.provenance,
        **values,
    )


def _cost_order(key: LearnedKey) -> tuple[int, int, int]:
    # The costliest first: paths (hundreds of waypoints at n = 100) before points, larger n
    # first, path 3 (the longest) first, so that the threads end together.
    _, task, index, _, n = key
    return (task != "path", -n, -index)


def run_learned(
    suite: LearnedSuite,
    grid: Grid,
    keys: Iterable[LearnedKey],
    sink: Callable[[LearnedRow], None],
    threads: int = 1,
) -> None:
    """Solve ``keys`` on ``threads`` threads, handing each row to ``sink`` as it ends.

    ``sink`` runs in this thread, in the order the solves end. The compiled kernel releases the
    GIL, so the threads solve side by side; the policy's compiled code is loaded once, here,
    before the threads start (:func:`warm_up`).

    Raises:
        Whatever a solve or ``sink`` raised (the solves not started are cancelled, those
        running end first), and ``KeyboardInterrupt`` likewise.
    """
    todo = sorted(keys, key=_cost_order)
    if not todo:
        return
    warm_up(suite, grid)
    if threads <= 1 or len(todo) == 1:
        for key in todo:
            sink(solve_learned_key(suite, grid, key))
        return
    pool = concurrent.futures.ThreadPoolExecutor(
        min(threads, len(todo)), thread_name_prefix="nlink-learned"
    )
    try:
        futures = [pool.submit(solve_learned_key, suite, grid, key) for key in todo]
        for done in concurrent.futures.as_completed(futures):
            sink(done.result())
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


_warm: set[str] = set()


def warm_up(suite: LearnedSuite, grid: Grid) -> None:
    """Load (or compile) the learned kernel once per process, outside the timed solves."""
    if suite.identity in _warm:
        return
    from baselines.solve import solve

    step = suite.steps[0]
    solve("learned", suite.n_values[0], 1, step, max_cycles=1, policy=suite.policies[step])
    _warm.add(suite.identity)
