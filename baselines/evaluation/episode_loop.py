"""The one episode loop: groups of episodes stepped side by side, each group by its adapter.

Every policy evaluation of the harness runs its episodes through :func:`run_groups`:
``nlink-eval policies`` and ``nlink-train``'s evaluation of a PPO model (one by one and in
lockstep, through :mod:`baselines.evaluation.episodes`). (A learned policy of the shipped
format runs as a solver instead: :mod:`baselines.learned_solve`.)

A :class:`Group` is episodes that one policy acts on together; its :class:`Stepper` (the
adapter) says how their envs are reset and stepped, so that each path steps exactly as it did on
its own:

* :class:`EnvStepper`: one episode of one wrapped env, ``predict`` on its observation with the
  policy's state and ``episode_start`` (the baseline policies read the env's exact state);
* :class:`EnvListStepper`: one wrapped env per episode, reset through the wrappers and stepped
  as the bare env, one batched ``predict`` over the unfinished episodes;

The loop: each group is reset in turn, and an episode already within the error limit ends at
once (0 cycles, reached, as :func:`baselines.solve` counts it); then each loop turn is one env
step of every unfinished episode, group after group, until none is left. An episode ends when
its env terminates or truncates (the env truncates itself at its cap; the turn count is a
guard). Each episode's ``time_s`` is its share of the wall time of its group's steps (predict,
env step and observer), and its end is handed to its group's ``on_end`` as it happens.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

__all__ = [
    "EnvListStepper",
    "EnvStepper",
    "Group",
    "Stepper",
    "run_groups",
]

Live = npt.NDArray[np.intp]
"""The unfinished episodes of a group: their indices in the group, in order."""


class Stepper(Protocol):
    """How the envs of one group of episodes are reset and stepped (the loop's adapter)."""

    @property
    def size(self) -> int:
        """The number of episodes of the group."""
        ...

    def start(self) -> Sequence[Mapping[str, Any]]:
        """Reset every episode; the reset info of each, in order."""
        ...

    def advance(
        self, live: Live
    ) -> tuple[Sequence[float] | None, npt.NDArray[np.bool_], Sequence[Mapping[str, Any]]]:
        """One ``predict`` and one env step of the episodes ``live``.

        Returns:
            Their rewards (``None`` where the group keeps no return), whether each ended
            (terminated or truncated) and the info of each, all in the order of ``live``.
        """
        ...

    def retire(self, keep: Live) -> None:
        """Keep only the positions ``keep`` of the last ``live`` (after resets, of every one)."""
        ...


EndHook = Callable[[int, Mapping[str, Any], float, float], None]
"""``on_end(k, info, episode_return, time_s)``: episode ``k`` of a group ended with ``info``."""

StepHook = Callable[[int, int, Mapping[str, Any], bool], None]
"""``observer(k, step, info, done)``: after episode ``k``'s reset (``step`` 0) and each step."""


@dataclass(frozen=True)
class Group:
    """Episodes that one policy acts on together.

    Attributes:
        stepper: How their envs are reset and stepped.
        on_end: Called as each episode ends (:data:`EndHook`).
        observer: Called after each reset and step (:data:`StepHook`), ``done`` on the last call
            of the episode; ``None`` for none.
        label: What the guard's error names (``"at n = 6, 10°"``).
    """

    stepper: Stepper
    on_end: EndHook
    observer: StepHook | None = None
    label: str = ""


def run_groups(groups: Sequence[Group], cap: int) -> None:
    """Run every episode of ``groups`` to its end, in lockstep (see the module docstring).

    Args:
        groups: The groups, reset and stepped in this order.
        cap: The most env steps of an episode (every env truncates itself there).

    Raises:
        RuntimeError: If an episode has not ended after ``cap`` steps (an env that does not
            truncate itself).
    """
    lives: list[Live] = []
    returns: list[npt.NDArray[np.float64]] = []
    elapsed: list[npt.NDArray[np.float64]] = []
    for group in groups:
        infos = group.stepper.start()
        size = group.stepper.size
        reached = np.array([bool(infos[k]["is_success"]) for k in range(size)], dtype=bool)
        if group.observer is not None:
            for k in range(size):
                group.observer(k, 0, infos[k], bool(reached[k]))
        for k in np.flatnonzero(reached):
            group.on_end(int(k), infos[k], 0.0, 0.0)  # a start on the target: 0 cycles
        live = np.flatnonzero(~reached)
        if live.size < size:
            group.stepper.retire(live)  # positions among all the episodes: their indices
        lives.append(live)
        returns.append(np.zeros(size))
        elapsed.append(np.zeros(size))
    steps = 0
    while steps < cap and any(live.size for live in lives):
        steps += 1
        for i, group in enumerate(groups):
            live = lives[i]
            if live.size == 0:
                continue
            tic = time.perf_counter()
            rewards, ended, infos = group.stepper.advance(live)
            if group.observer is not None:
                for j, k in enumerate(live):
                    group.observer(int(k), steps, infos[j], bool(ended[j]))
            elapsed[i][live] += (time.perf_counter() - tic) / live.size
            if rewards is not None:
                returns[i][live] += rewards
            if ended.any():
                for j in np.flatnonzero(ended):
                    k = int(live[j])
                    group.on_end(k, infos[j], float(returns[i][k]), float(elapsed[i][k]))
                keep = np.flatnonzero(~ended)
                lives[i] = live[keep]
                group.stepper.retire(keep)
    for group, live in zip(groups, lives, strict=True):
        if live.size:
            raise RuntimeError(f"episodes {group.label} did not end within the cap {cap}")


# ---------------------------------------------------------------------------------------------
# The adapters
# ---------------------------------------------------------------------------------------------


class EnvStepper:
    """One episode of a wrapped env: ``reset(seed=seed)``, stepped through the wrappers.

    ``agent.predict`` gets the one observation with the agent's state and ``episode_start``
    (true on the first step), as SB3's evaluation calls a recurrent policy.
    """

    size = 1

    def __init__(self, env: Any, agent: Any, seed: int) -> None:
        self.env = env
        self.agent = agent
        self.seed = seed
        self._obs: Any = None
        self._state: Any = None
        self._episode_start = np.ones((1,), dtype=bool)

    def start(self) -> Sequence[Mapping[str, Any]]:
        """Reset the env with the episode's seed."""
        self._obs, info = self.env.reset(seed=self.seed)
        return [info]

    def advance(
        self, live: Live
    ) -> tuple[Sequence[float] | None, npt.NDArray[np.bool_], Sequence[Mapping[str, Any]]]:
        """One ``predict`` and one step (``live`` is the one episode)."""
        action, self._state = self.agent.predict(
            self._obs, state=self._state, episode_start=self._episode_start, deterministic=True
        )
        self._episode_start = np.zeros((1,), dtype=bool)
        self._obs, reward, terminated, truncated, info = self.env.step(action)
        return [float(reward)], np.array([terminated or truncated]), [info]

    def retire(self, keep: Live) -> None:
        """Nothing to drop: the episode is the group."""


class EnvListStepper:
    """One wrapped env per episode, episode ``k`` reset with ``seed + k``, stepped bare.

    Each episode is reset through the env's wrapper stack (its checks included) and then
    stepped as the bare env (``env.unwrapped.step``), which truncates itself at the cap: the
    wrappers of ``NLinkChain-v0`` (order enforcing, the passive checker) only check, so the
    episodes are those of the wrapped env, at a lower cost per step. ``policy.predict`` gets
    the batch of the unfinished episodes' observations, compacted on the steps where some end
    rather than indexed on every step.
    """

    def __init__(self, envs: Sequence[Any], policy: Any, seed: int) -> None:
        self.envs = list(envs)
        self.policy = policy
        self.seed = seed
        self._obs: npt.NDArray[Any] = np.empty((0, 0))
        self._steppers: list[Callable[[Any], tuple[Any, ...]]] = []

    @property
    def size(self) -> int:
        """One episode per env."""
        return len(self.envs)

    def start(self) -> Sequence[Mapping[str, Any]]:
        """Reset every env with its episode's seed, through its wrappers."""
        first = [env.reset(seed=self.seed + k) for k, env in enumerate(self.envs)]
        self._obs = np.stack([obs for obs, _ in first])
        self._steppers = [env.unwrapped.step for env in self.envs]
        return [info for _, info in first]

    def advance(
        self, live: Live
    ) -> tuple[Sequence[float] | None, npt.NDArray[np.bool_], Sequence[Mapping[str, Any]]]:
        """One batched ``predict``, then each live env's bare step."""
        actions, _ = self.policy.predict(self._obs, deterministic=True)
        rewards: list[float] = []
        infos: list[Mapping[str, Any]] = []
        ended = np.zeros(len(self._steppers), dtype=bool)
        for j, step in enumerate(self._steppers):
            obs, reward, terminated, truncated, info = step(actions[j])
            self._obs[j] = obs
            rewards.append(reward)
            infos.append(info)
            ended[j] = terminated or truncated
        return rewards, ended, infos

    def retire(self, keep: Live) -> None:
        """Compact the batch to the episodes kept."""
        self._obs = self._obs[keep]
        self._steppers = [self._steppers[j] for j in keep]
