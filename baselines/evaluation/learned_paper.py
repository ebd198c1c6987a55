"""The learned policy on the paper's points: ``nlink-eval paper --learned`` and ``learned.csv``.

The shipped size-generalising policy (:func:`baselines.learned.load_learned`), or another
exported policy directory, is evaluated where the paper evaluates CCD and iCCD on its points:
every size ``n`` of the grid and every max step of the grid that the policy supports, paper
points 1-3, from the straight chain, under the grid's error limit and cap (``10000 n`` cycles;
a cycle is one env step in cyclic mode, as for CCD). A step or size the policy does not support
is not evaluated and is listed as such (:class:`LearnedSuite`); a policy that fits no cell of
the grid, or whose files are missing or malformed, is refused before any work
(:func:`load_suite`).

**Lockstep.** One unit of work is one size ``n`` (:func:`evaluate_unit`): its episodes (every
point and every supported step) run side by side in one ``NLinkChain-v0`` vector env per step
(:class:`chain_env.envs.vector.NLinkChainVectorEnv`, autoreset off; sub-env ``k`` is, bit for
bit, a single env given the same actions), with one batched ``predict`` per step and env step
over the unfinished episodes (the one episode loop,
:func:`baselines.evaluation.episode_loop.run_groups`, a group per step). An episode that fails
runs to the cap (``10^6`` cycles at ``n = 100``), so the others of its ``n`` share those steps
instead of waiting for it. A row's ``time_s`` is its share of the lockstep wall time (predict
and env step), as in :func:`baselines.evaluation.episodes.run_episodes_lockstep`.

**learned.csv.** One :class:`LearnedRow` per ``(policy, n, step, point)``, appended and flushed
as each episode ends, so an interrupted run loses only the episodes in progress. The policy's
identity is :func:`policy_identity`, a digest of its two files (so a row of other weights is
never taken for this policy's); its JSON ``provenance`` is copied into every row (at most
:data:`baselines.learned_settings.MAX_PROVENANCE_BYTES`, as the loader refuses a larger one).
:func:`prepare_learned` applies ``results.csv``'s resume rules: with ``resume`` every row that
parses, is possible and ran under the grid's settings and with the policy's provenance is kept,
and only the missing episodes run; rows of other policies or outside the grid are kept as they
are.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np

from baselines.evaluation.csv_fields import (
    NON_NEGATIVE,
    POSITIVE,
    STEP,
    Bounds,
    Choice,
)
from baselines.evaluation.episode_loop import EndHook, Group, VectorStepper, run_groups
from baselines.evaluation.grid import Grid
from baselines.evaluation.lock import refuse_symlink_loop
from baselines.evaluation.table import Table

__all__ = [
    "LEARNED",
    "LEARNED_COLUMNS",
    "LEARNED_METHOD",
    "LEARNED_NAME",
    "LEARNED_RULES",
    "PATHS_NOTE",
    "LearnedKey",
    "LearnedRow",
    "LearnedSuite",
    "evaluate_unit",
    "load_suite",
    "policy_identity",
    "prepare_learned",
    "read_learned",
    "scan_learned",
    "stale_reason",
    "write_learned",
]

LEARNED_NAME = "learned.csv"
LEARNED_METHOD = "learned"
"""The ``method`` column of every row (the report's label of the policy)."""

PATHS_NOTE = (
    "The paper's paths are not evaluated for the learned policy: a CCD-like policy needs about "
    "2 million env steps on paths 1-3 at 10° over n = 10..100 (CCD's cycles there; 586 000 on "
    "path 3 at n = 100 alone), about 40 s of Python lockstep at some 20 µs a step, against "
    "well under a second for the points, and a waypoint it fails runs to the cap (10^6 cycles "
    "at n = 100)."
)
"""Why ``--learned`` covers the points only (the report says so)."""

LearnedKey = tuple[str, int, float, int]
"""``(policy, n_links, max_step_deg, point)``: one row of ``learned.csv``."""


def _key(policy: str, n_links: int, step: float, point: int) -> LearnedKey:
    return (str(policy), int(n_links), float(step), int(point))


# ---------------------------------------------------------------------------------------------
# The schema
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LearnedRow:
    """One episode of the learned policy on a paper point, as ``learned.csv`` holds it.

    Attributes:
        method: :data:`LEARNED_METHOD`.
        policy: The policy's identity (:func:`policy_identity`).
        n_links: Number of unit links.
        max_step_deg: The max step [deg].
        point: The paper point, 1-3.
        reached: The episode ended with error < ``error_limit`` within the cap.
        cycles: Env steps (cycles: one joint update each, in cyclic mode).
        final_error: ``|p_n - t|`` at the end.
        time_s: The episode's share of the lockstep wall time [s].
        joint_updates: The env's ``joint_updates`` (cycles that moved the joint).
        schedule: The cyclic schedule the policy acted in (its settings').
        error_limit: The error limit of the episode.
        max_cycles: The cap of the episode.
        provenance: The policy's JSON ``provenance`` (how it was made).
    """

    method: Annotated[str, Choice((LEARNED_METHOD,))]
    policy: str
    n_links: Annotated[int, Bounds(1)]
    max_step_deg: Annotated[float, STEP, POSITIVE]
    point: Annotated[int, Bounds(1, 3)]
    reached: bool
    cycles: Annotated[int, NON_NEGATIVE]
    final_error: Annotated[float, NON_NEGATIVE]
    time_s: Annotated[float, NON_NEGATIVE]
    joint_updates: Annotated[int, NON_NEGATIVE]
    schedule: Annotated[str, Choice(("ccd", "iccd"))]
    error_limit: Annotated[float, POSITIVE]
    max_cycles: Annotated[int, NON_NEGATIVE]
    provenance: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def key(self) -> LearnedKey:
        """``(policy, n_links, max_step_deg, point)``."""
        return _key(self.policy, self.n_links, self.max_step_deg, self.point)

    def to_csv(self) -> dict[str, str]:
        """The row as CSV strings keyed by :data:`LEARNED_COLUMNS`."""
        return LEARNED.to_csv(self)

    def violations(self) -> list[str]:
        """The schema's rules this row breaks (none for a row an episode gave).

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


LEARNED_RULES: tuple[tuple[str, Callable[[LearnedRow], bool]], ...] = (
    (
        "reached must be final_error < error_limit",
        lambda r: r.reached == (r.final_error < r.error_limit),
    ),
    ("cycles must be <= max_cycles", lambda r: r.cycles <= r.max_cycles),
    ("a row not reached must have run its cap", lambda r: r.reached or r.cycles == r.max_cycles),
    ("joint_updates must be <= cycles", lambda r: r.joint_updates <= r.cycles),
)
"""The rules between fields of :class:`LearnedRow`: ``(description, holds(row))``."""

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
        """Every episode of the evaluation, in order: by size, then step, then point."""
        return [key for n in self.n_values for key in self.unit_keys(n)]

    def unit_keys(self, n_links: int) -> list[LearnedKey]:
        """The episodes of one unit (size ``n_links``), in order."""
        return [
            _key(self.identity, n_links, step, point)
            for step in self.steps
            for point in self.indices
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
    """Why a row of one of ``suite``'s episodes did not run under the settings, if it did not.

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
    (the first of duplicate keys) and, for one of ``suite``'s episodes, ran under the grid's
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

    resumed = LEARNED.resume(path, resume, stale=stale)
    resumed.sort_notes()
    return resumed.rows, resumed.notes  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------------
# One unit: every supported step and point at one n, in lockstep
# ---------------------------------------------------------------------------------------------


def _vector_env(
    suite: LearnedSuite, grid: Grid, n: int, step: float, points: Sequence[int]
) -> VectorStepper:
    """The episodes of one max step at one size: one vector env, one policy."""
    import gymnasium

    import chain_env  # noqa: F401  (registers NLinkChain-v0)
    from chain_env.task import paper_point

    env = gymnasium.make_vec(
        "NLinkChain-v0",
        num_envs=len(points),
        n_links=n,
        max_step_deg=step,
        error_limit=grid.error_limit,
        max_cycles=grid.cap(n),
        action_mode="cyclic",
        schedule=suite.settings.schedule,
        start="straight",
        autoreset_mode="Disabled",
    )
    targets = np.stack([paper_point(p, np.ones(n)) for p in points])
    return VectorStepper(
        env, suite.policies[float(step)], {"seed": 0, "options": {"target": targets}}
    )


_warm = False


def _warm_up(suite: LearnedSuite, grid: Grid) -> None:
    # The first predict and vector-env step of a process compile (or load) their numba code;
    # a throwaway episode step keeps that out of the first timed rows.
    global _warm
    if _warm:
        return
    stepper = _vector_env(suite, grid, suite.n_values[0], suite.steps[0], suite.indices[:1])
    try:
        stepper.start()
        stepper.advance(np.arange(stepper.size))
    finally:
        stepper.close()
    _warm = True


def evaluate_unit(
    suite: LearnedSuite,
    grid: Grid,
    n_links: int,
    todo: Mapping[float, Sequence[int]],
    sink: Callable[[LearnedRow], None],
) -> None:
    """Run the episodes ``todo`` (step -> points) of size ``n_links`` in lockstep.

    Every step's episodes run in one vector env, all steps in one loop
    (:func:`baselines.evaluation.episode_loop.run_groups`, a group per step); each loop turn
    makes one batched ``predict`` and one env step per step with episodes left, over those
    episodes (the others get action 0 and are ignored). ``sink`` receives each episode's row
    as it ends (reached, or the cap); a start already within the error limit ends at once, with
    0 cycles.

    Args:
        suite: The loaded policy (:func:`load_suite`).
        grid: The grid (error limit, cap).
        n_links: The size.
        todo: The points to run at each max step (of ``suite.steps``).
        sink: Called with each finished :class:`LearnedRow`.

    Raises:
        ValueError: If a step of ``todo`` is not one the suite evaluates.
    """
    n = int(n_links)
    unknown = [s for s in todo if float(s) not in suite.policies]
    if unknown:
        raise ValueError(f"max steps {unknown} are not evaluated by the suite ({suite.steps})")
    provenance = suite.provenance
    schedule = str(suite.settings.schedule)
    cap = grid.cap(n)

    def emitter(step: float, points: tuple[int, ...]) -> EndHook:
        def emit(k: int, info: Mapping[str, Any], _return: float, time_s: float) -> None:
            sink(
                LearnedRow(
                    method=LEARNED_METHOD,
                    policy=suite.identity,
                    n_links=n,
                    max_step_deg=step,
                    point=points[k],
                    reached=bool(info["is_success"]),
                    cycles=int(info["cycles"]),
                    final_error=float(info["error"]),
                    time_s=time_s,
                    joint_updates=int(info["joint_updates"]),
                    schedule=schedule,
                    error_limit=grid.error_limit,
                    max_cycles=cap,
                    provenance=provenance,
                )
            )

        return emit

    _warm_up(suite, grid)
    steppers: list[VectorStepper] = []
    groups: list[Group] = []
    try:
        for step, points in todo.items():
            if not points:
                continue
            steppers.append(_vector_env(suite, grid, n, float(step), points))
            emit = emitter(float(step), tuple(int(p) for p in points))
            groups.append(Group(steppers[-1], emit, label=f"at n = {n}, {float(step):g}°"))
        run_groups(groups, cap)
    finally:
        for stepper in steppers:
            stepper.close()
