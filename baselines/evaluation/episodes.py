"""Seeded episodes of ``NLinkChain-v0``: running a policy, the episode row, the summary.

The one home of the policy evaluation shared by ``nlink-eval policies``
(:mod:`baselines.evaluation.policy_eval`) and ``nlink-train`` (:mod:`train.evaluate`):

* :func:`run_episodes` runs a policy one episode at a time; it takes a policy object or a
  factory called with the env, as the baseline policies (``baselines.CCDPolicy``, ...) read the
  env's exact state;
* :func:`run_episodes_lockstep` runs the same episodes side by side with one batched
  ``predict`` per step, for network policies whose per-call cost dominates;
* both return one row per episode with the columns :data:`EPISODE_COLUMNS`, or hand each row to
  a ``sink`` as it is ready (in episode order, none kept), and both run on the one episode loop
  (:func:`baselines.evaluation.episode_loop.run_groups`), one group per episode or one group of
  at most :data:`LOCKSTEP_BATCH` episodes at a time;
* :func:`summarize` turns the rows of one policy into one row of :data:`SUMMARY_COLUMNS`
  (:func:`summarize_by_policy` for several): success count and rate, the median and 90th
  percentile of the cycles over the successful episodes, joint updates and final error as
  medians over all episodes; :class:`Tally` gathers the same from rows one at a time, keeping
  three numbers an episode (not the rows).

Episode ``e`` of a run with seed ``s`` is ``reset(seed=s + e)``, so two policies given the same
env settings and seed see the same targets.
"""

from __future__ import annotations

import dataclasses
import math
from array import array
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Protocol

import gymnasium
import numpy as np

import chain_env  # noqa: F401  (registers NLinkChain-v0)
from baselines.evaluation.csv_fields import Codec, codec_for
from baselines.evaluation.episode_loop import (
    EnvListStepper,
    EnvStepper,
    Group,
    StepHook,
    run_groups,
)
from baselines.evaluation.episode_split import split_label
from baselines.evaluation.paired import capped_cycles
from baselines.evaluation.table import Table
from chain_env.kinematics import validate_count

__all__ = [
    "EPISODES",
    "EPISODE_COLUMNS",
    "LOCKSTEP_BATCH",
    "MEASURED",
    "SUMMARY_COLUMNS",
    "EpisodeRow",
    "Observer",
    "Predictor",
    "RowSink",
    "Tally",
    "check_env_settings",
    "episode_record",
    "episode_row",
    "median",
    "percentile",
    "run_episodes",
    "run_episodes_lockstep",
    "summarize",
    "summarize_by_policy",
    "write_episodes",
]

ENV_ID = "NLinkChain-v0"

LOCKSTEP_BATCH = 256
"""Most episodes :func:`run_episodes_lockstep` runs side by side: it builds at most this many
envs and runs the episodes in batches of this many, one after the other (the memory of a run
is bounded whatever its number of episodes)."""

MEASURED: Codec = dataclasses.replace(codec_for(float), check=lambda value, column: None)
"""A float column that may hold ``nan`` (a median over no episode, a return not computed):
``repr`` text."""

RowSink = Callable[[dict[str, Any]], None]
"""Takes each episode row as it is ready (``sink=`` of the runners)."""


@dataclass(frozen=True)
class EpisodeRow:
    """One episode, as ``policies.csv`` (and the trainer's ``eval.csv``) holds it.

    The runners return rows as dicts of these keys (:data:`EPISODE_COLUMNS`);
    ``EpisodeRow(**row)`` is one for :data:`EPISODES`, the file's table. ``episode_return``
    is ``nan`` where the episode was solved as a batch (``nlink-train``'s CCD and iCCD rows,
    :mod:`train.evaluate`), which keeps no per-cycle error to sum the rewards of. ``split`` is
    the split of the run's whole seed range (``validation``, ``test`` or ``custom``,
    :func:`~baselines.evaluation.episode_split.split_label`).
    """

    policy: str
    episode: int
    seed: int
    split: str
    success: bool
    cycles: int
    joint_updates: int
    final_error: float
    episode_return: Annotated[float, MEASURED]
    time_s: float
    target_x: float
    target_y: float
    n_links: int
    max_step_deg: float
    action_mode: str
    schedule: str
    max_cycles: int


EPISODES: Table[EpisodeRow] = Table(EpisodeRow, kind="episodes file", key=lambda row: row.episode)
"""The table of a file of episode rows (:class:`baselines.evaluation.table.Table`)."""

EPISODE_COLUMNS: tuple[str, ...] = EPISODES.columns
"""The keys of an episode row, in the order of the CSV files that hold them."""


def episode_row(row: Mapping[str, Any]) -> EpisodeRow:
    """The :class:`EpisodeRow` of a runner's row (a dict of :data:`EPISODE_COLUMNS`)."""
    return EpisodeRow(**{k: row[k] for k in EPISODE_COLUMNS})


def write_episodes(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Write episode rows (dicts of :data:`EPISODE_COLUMNS`) to ``path`` whole, atomically."""
    EPISODES.write(path, [episode_row(row) for row in rows])


SUMMARY_COLUMNS: tuple[str, ...] = (
    "policy",
    "action_mode",
    "schedule",
    "episodes",
    "successes",
    "success_rate",
    "cycles_median",
    "cycles_p90",
    "joint_updates_median",
    "final_error_median",
    "max_cycles",
)
"""The keys of a summary row (:func:`summarize`)."""


class Predictor(Protocol):
    """Anything with SB3's ``predict`` (a trained model or a baseline policy)."""

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = False,
    ) -> tuple[Any, Any]:
        """Return ``(action, next_state)``."""
        ...


class Observer(Protocol):
    """What :func:`run_episodes` calls after each reset and step (``observer=``)."""

    def __call__(
        self, episode: int, step: int, env: Any, info: Mapping[str, Any], done: bool
    ) -> None:
        """See the ``observer`` argument of :func:`run_episodes`."""
        ...


def _env_kwargs(env_kwargs: Mapping[str, Any], max_cycles: int | None) -> dict[str, Any]:
    if "max_cycles" in env_kwargs:
        raise ValueError("pass the cap as max_cycles, not in env_kwargs")
    kwargs = dict(env_kwargs)
    if max_cycles is not None:
        kwargs["max_cycles"] = max_cycles
    return kwargs


def check_env_settings(env_kwargs: Mapping[str, Any], max_cycles: int | None) -> None:
    """Build (and close) the env of these settings, so that bad ones raise before any episode.

    Raises:
        ValueError: The env's own refusal, naming the setting, or ``max_cycles`` in
            ``env_kwargs``.
    """
    gymnasium.make(ENV_ID, **_env_kwargs(env_kwargs, max_cycles)).close()


def _make_agent(policy: Any, env: Any) -> Any:
    # A class (CCDPolicy) or any other callable without ``predict`` is a factory taking the
    # env, since the baseline policies read the env's exact state; anything else is used as is.
    if isinstance(policy, type) or (callable(policy) and not hasattr(policy, "predict")):
        return policy(env)
    if not hasattr(policy, "predict"):
        raise ValueError(
            f"policy must have a predict method or build one from the env, got {policy!r}"
        )
    return policy


def episode_record(
    name: str,
    episode: int,
    seed: int,
    info: Mapping[str, Any],
    episode_return: float,
    time_s: float,
    base: Any,
    target: Any = None,
    split: str = "custom",
) -> dict[str, Any]:
    """The row of one finished episode (:data:`EPISODE_COLUMNS`).

    Args:
        name: The ``policy`` column.
        episode: The episode's index.
        seed: Its reset seed.
        info: The env's ``info`` at the episode's end (or the same keys from a solve):
            ``is_success``, ``cycles``, ``joint_updates``, ``error``.
        episode_return: The sum of its rewards (``nan`` where not computed).
        time_s: Its wall time.
        base: The bare env of its settings (``n_links``, ``config``, ``action_mode``,
            ``schedule``, ``max_cycles``).
        target: The episode's target; default ``base.target`` (the env holding the episode).
        split: The split of the run's seed range (:func:`split_label`).
    """
    target = base.target if target is None else target
    return {
        "policy": name,
        "episode": episode,
        "seed": seed,
        "split": split,
        "success": bool(info["is_success"]),
        "cycles": int(info["cycles"]),
        "joint_updates": int(info["joint_updates"]),
        "final_error": float(info["error"]),
        "episode_return": float(episode_return),
        "time_s": float(time_s),
        "target_x": float(target[0]),
        "target_y": float(target[1]),
        "n_links": int(base.n_links),
        "max_step_deg": base.config.max_step_deg,
        "action_mode": str(base.action_mode),
        "schedule": str(base.schedule),
        "max_cycles": int(base.max_cycles),
    }


def _watch(observer: Observer, envs: Sequence[Any], first: int) -> StepHook:
    """The loop's observer of a group whose episode ``k`` is ``first + k``, in ``envs[k]``."""

    def observe(k: int, step: int, info: Mapping[str, Any], done: bool) -> None:
        observer(first + k, step, envs[k], info, done)

    return observe


def run_episodes(
    policy: Predictor | Callable[[Any], Predictor],
    env_kwargs: Mapping[str, Any],
    episodes: int,
    seed: int,
    max_cycles: int | None,
    *,
    name: str | None = None,
    observer: Observer | None = None,
    sink: RowSink | None = None,
) -> list[dict[str, Any]]:
    """Run ``policy`` on ``episodes`` seeded episodes of ``NLinkChain-v0``, one at a time.

    Episode ``e`` starts with ``reset(seed=seed + e)`` (random targets unless ``env_kwargs``
    fixes one), so every policy given the same ``env_kwargs`` and ``seed`` sees the same
    episodes. It runs until the env terminates (reached) or truncates at ``max_cycles`` env
    steps (cycles in cyclic mode; steps moving every joint in joints mode). An episode whose
    reset is already within the error limit (``info["is_success"]``) takes no step: 0 cycles,
    reached, as :func:`baselines.solve` counts it.

    Args:
        policy: An object with SB3's ``predict(obs, state, episode_start, deterministic)``, or a
            factory called once with the env (e.g. the class ``CCDPolicy``).
        env_kwargs: Keyword arguments of ``gymnasium.make("NLinkChain-v0", ...)``, without
            ``max_cycles``.
        episodes: Number of episodes, >= 1.
        seed: Seed of the first episode, >= 0.
        max_cycles: The cap in env steps; ``None`` for the env's default ``10000 n``.
        name: The ``policy`` column; default the class name of the policy.
        observer: Called as ``observer(episode, step, env, info, done)`` after each reset
            (``step`` 0) and after each step (``step`` env steps so far), ``done`` on the last
            call of the episode; e.g. to render frames (:mod:`baselines.evaluation.animate`, with
            ``render_mode="rgb_array"`` in ``env_kwargs``). It must not step the env.
        sink: Called with each row as its episode ends, in episode order; the rows are then
            not kept (the list returned is empty).

    Returns:
        One row per episode (:data:`EPISODE_COLUMNS`); ``time_s`` is the wall time of the
        episode's steps (predict, env step and observer). Empty with a ``sink``.

    Raises:
        ValueError: On ``episodes < 1``, a bad ``seed``, ``max_cycles`` in ``env_kwargs`` or a
            bad ``policy``.
    """
    episodes = validate_count("episodes", episodes)
    seed = validate_count("seed", seed, minimum=0)
    env = gymnasium.make(ENV_ID, **_env_kwargs(env_kwargs, max_cycles))
    try:
        agent = _make_agent(policy, env)
        label = name or type(agent).__name__
        base = env.unwrapped
        rows: list[dict[str, Any]] = []
        emit = rows.append if sink is None else sink
        split = split_label(seed, episodes)
        for episode in range(episodes):

            def on_end(
                k: int, info: Mapping[str, Any], total: float, elapsed: float, e: int = episode
            ) -> None:
                emit(episode_record(label, e, seed + e, info, total, elapsed, base, split=split))

            watch = None if observer is None else _watch(observer, [env], episode)
            stepper = EnvStepper(env, agent, seed + episode)
            run_groups([Group(stepper, on_end, watch, f"of {label}")], base.max_cycles)
        return rows
    finally:
        env.close()


class _InOrder:
    """Hands rows finished in any order to ``emit`` in episode order, from ``first`` on."""

    def __init__(self, emit: RowSink, first: int) -> None:
        self.emit = emit
        self.next = first
        self.waiting: dict[int, dict[str, Any]] = {}

    def add(self, episode: int, row: dict[str, Any]) -> None:
        self.waiting[episode] = row
        while self.next in self.waiting:
            self.emit(self.waiting.pop(self.next))
            self.next += 1

    def drain(self) -> None:
        """Hand on the rows still waiting for an earlier episode (an interrupted batch's)."""
        for episode in sorted(self.waiting):
            self.emit(self.waiting.pop(episode))


def run_episodes_lockstep(
    policy: Predictor,
    env_kwargs: Mapping[str, Any],
    episodes: int,
    seed: int,
    max_cycles: int | None,
    *,
    name: str = "PPO",
    observer: Observer | None = None,
    sink: RowSink | None = None,
) -> list[dict[str, Any]]:
    """:func:`run_episodes` with the episodes run side by side, one batched ``predict`` a step.

    Same episodes, same stop rule and the same rows, but one ``policy.predict`` on the batch of
    unfinished episodes per step instead of one per episode and step: a network's per-call cost
    dominates an evaluation whose failed episodes run to the ``10000 n`` cap. ``policy`` must
    act on a batch of observations row by row (no state, no factory). A batched forward pass
    may round differently from a one-row pass (``~1e-7`` in the action), so individual
    trajectories can differ from :func:`run_episodes` in the last digits; a row-wise policy
    gives identical rows. ``time_s`` is the episode's share of the lockstep wall time.

    The episodes run in batches of at most :data:`LOCKSTEP_BATCH`, one batch after the other,
    in at most that many envs (built once, each reset anew for its next episode), so that the
    memory does not grow with ``episodes``.

    Each episode is reset through the env's wrapper stack (its checks included) and then
    stepped as the bare env (``env.unwrapped.step``), which truncates itself at the cap: the
    wrappers of ``NLinkChain-v0`` (order enforcing, the passive checker) only check, so the
    rows are those of the wrapped env, at a lower cost per step.

    Args:
        policy: An object with SB3's ``predict`` that takes a batch ``(k, obs_size)`` and
            returns ``(k, action_size)`` actions.
        env_kwargs: Keyword arguments of ``gymnasium.make("NLinkChain-v0", ...)``, without
            ``max_cycles``.
        episodes: Number of episodes, >= 1.
        seed: Seed of the first episode, >= 0.
        max_cycles: The cap in env steps; ``None`` for the env's default ``10000 n``.
        name: The ``policy`` column.
        observer: Called as in :func:`run_episodes` (``observer(episode, step, env, info,
            done)`` after each reset and step, ``env`` the episode's wrapped env), but the
            episodes of a batch interleave: after the resets of every episode of the batch, then
            step by step over the unfinished ones in episode order. It must not step the env.
        sink: Called with each row in episode order, as soon as its episode and every earlier
            one have ended; the rows are then not kept (the list returned is empty). On Ctrl-C
            (``KeyboardInterrupt``) the rows of the batch's finished episodes still waiting for
            an earlier one are handed on too, in episode order, before it propagates.

    Returns:
        One row per episode (:data:`EPISODE_COLUMNS`), in episode order; empty with a ``sink``.

    Raises:
        ValueError: On ``episodes < 1``, a bad ``seed`` or ``max_cycles`` in ``env_kwargs``.
    """
    episodes = validate_count("episodes", episodes)
    seed = validate_count("seed", seed, minimum=0)
    kwargs = _env_kwargs(env_kwargs, max_cycles)
    envs = [gymnasium.make(ENV_ID, **kwargs) for _ in range(min(episodes, LOCKSTEP_BATCH))]
    split = split_label(seed, episodes)
    try:
        bases = [env.unwrapped for env in envs]
        rows: list[dict[str, Any]] = []
        for first in range(0, episodes, len(envs)):
            batch = envs[: min(len(envs), episodes - first)]
            order = _InOrder(rows.append if sink is None else sink, first)

            def on_end(
                k: int,
                info: Mapping[str, Any],
                total: float,
                elapsed: float,
                first: int = first,
                order: _InOrder = order,
            ) -> None:
                e = first + k
                record = episode_record(
                    name, e, seed + e, info, total, elapsed, bases[k], split=split
                )
                order.add(e, record)

            watch = None if observer is None else _watch(observer, batch, first)
            stepper = EnvListStepper(batch, policy, seed + first)
            try:
                run_groups([Group(stepper, on_end, watch, f"of {name}")], bases[0].max_cycles)
            except KeyboardInterrupt:
                order.drain()  # finished episodes are kept, even out of order
                raise
        return rows
    finally:
        for env in envs:
            env.close()


def median(values: Sequence[float]) -> float:
    """The median of ``values`` (``numpy.median``); NaN if empty."""
    if len(values) == 0:
        return math.nan
    return float(np.median(np.asarray(values, dtype=np.float64)))


def percentile(values: Sequence[float], q: float) -> float:
    """The ``q``-th percentile of ``values`` (numpy's linear interpolation); NaN if empty."""
    if len(values) == 0:
        return math.nan
    return float(np.percentile(np.asarray(values, dtype=np.float64), q))


class Tally:
    """One policy's summary (:data:`SUMMARY_COLUMNS`) gathered from its rows one at a time.

    Four numbers of an episode are kept (its cycles if it succeeded, its cycles with an
    unreached episode at the cap, its joint updates, its final error), in compact arrays: a
    run's rows can be streamed to disk and summarised without holding them. :func:`summarize`
    is a tally of a list of rows; :attr:`capped` (in the order the rows came) is what
    :mod:`baselines.evaluation.paired` pairs with CCD's.
    """

    def __init__(self) -> None:
        self.first: dict[str, Any] | None = None
        self.episodes = 0
        self._cycles = array("d")
        self.capped = array("d")
        """Cycles of every episode so far, an unreached one at its cap, in the rows' order."""
        self._updates = array("d")
        self._errors = array("d")

    def add(self, row: Mapping[str, Any]) -> None:
        """Count one episode row.

        Raises:
            ValueError: If it is another policy's than the rows before it.
        """
        if self.first is None:
            self.first = {k: row[k] for k in ("policy", "action_mode", "schedule", "max_cycles")}
        elif row["policy"] != self.first["policy"]:
            raise ValueError(
                f"a tally takes the rows of one policy, got {row['policy']!r} after "
                f"{self.first['policy']!r}"
            )
        self.episodes += 1
        if row["success"]:
            self._cycles.append(float(row["cycles"]))
        self.capped.append(float(capped_cycles(row["cycles"], row["success"], row["max_cycles"])))
        self._updates.append(float(row["joint_updates"]))
        self._errors.append(float(row["final_error"]))

    def summary(self) -> dict[str, Any]:
        """The summary row (see :func:`summarize`).

        Raises:
            ValueError: If no row was added.
        """
        if self.first is None:
            raise ValueError("summarize needs at least one episode row")
        first = self.first
        return {
            "policy": first["policy"],
            "action_mode": first["action_mode"],
            "schedule": first["schedule"],
            "episodes": self.episodes,
            "successes": len(self._cycles),
            "success_rate": len(self._cycles) / self.episodes,
            "cycles_median": median(self._cycles),
            "cycles_p90": percentile(self._cycles, 90),
            "joint_updates_median": median(self._updates),
            "final_error_median": median(self._errors),
            "max_cycles": int(first["max_cycles"]),
        }


def summarize(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """One summary row (:data:`SUMMARY_COLUMNS`) from the episode rows of one policy.

    The cycle median and 90th percentile are over the successful episodes only (NaN without
    one); joint updates and final error are medians over all episodes. ``action_mode``,
    ``schedule`` and ``max_cycles`` are those of the first row.

    Raises:
        ValueError: If ``rows`` is empty or mixes policies.
    """
    if not rows:
        raise ValueError("summarize needs at least one episode row")
    names = {r["policy"] for r in rows}
    if len(names) != 1:
        raise ValueError(f"summarize takes the rows of one policy, got {sorted(names)}")
    tally = Tally()
    for row in rows:
        tally.add(row)
    return tally.summary()


def summarize_by_policy(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """:func:`summarize` of each policy in ``rows``, in the order the policies first appear."""
    names = list(dict.fromkeys(r["policy"] for r in rows))
    return [summarize([r for r in rows if r["policy"] == name]) for name in names]
