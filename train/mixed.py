"""Training the shared cyclic policy on a mix of chain lengths and max steps in one run.

``nlink-train ppo --features shared --action-mode cyclic --train-n-links 10 20 50 100
[--train-max-step-deg 1 10 100]`` trains one set of weights on sub-envs of different ``n``
(and max step) side by side. Their raw observations differ in size, so the agent does not see
them: :class:`MixedCyclicVecEnv` computes, group by group, the named joint's fixed-size
features (:func:`baselines.learned.cyclic_joint_features`, with each group's own max step)
and gives those to the agent; the agent's action is the gain ``g`` on CCD's step, sent to the
env as ``clip(c (1 + clip(g, -1, 1)), -1, 1)`` as :class:`train.shared.CCDGainVecEnv` does.

The policy is SB3's plain ``MlpPolicy`` on the features: its ``mlp_extractor.policy_net`` and
``action_net`` are the shipped ``trunk`` and ``head``, so :func:`export_mixed` writes them as
the shipped files (:func:`train.shared.export_run`), which
:func:`baselines.learned.load_learned` reads back at any ``n`` and at each max step trained
on, acting on raw observations exactly as in training (a test ties the two).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import numpy.typing as npt
import torch
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from baselines.learned import N_CYCLIC_FEATURES, cyclic_joint_features
from chain_env.constants import DEFAULT_ERROR_LIMIT
from train.config import DEFAULT_TRAIN_CYCLES_PER_LINK, Args
from train.sb3_vec import make_sb3_vec_env
from train.shared import export_run

__all__ = [
    "MixedCyclicVecEnv",
    "MixedGroup",
    "export_mixed",
    "is_mixed",
    "make_mixed_env",
    "mixed_groups",
]


@dataclass(frozen=True)
class MixedGroup:
    """Sub-envs of one chain length and max step inside a :class:`MixedCyclicVecEnv`.

    Attributes:
        n_links: Links of the group's chains.
        max_step_deg: Their max step [deg].
        num_envs: How many sub-envs the group has.
    """

    n_links: int
    max_step_deg: float
    num_envs: int


def mixed_groups(
    n_links: Sequence[int], max_step_deg: Sequence[float], num_envs: int
) -> list[MixedGroup]:
    """Every (n, max step) pair, the ``num_envs`` sub-envs shared out as evenly as possible.

    Pairs come ``n`` major, in the order given; the first ``num_envs % pairs`` get one more.

    Raises:
        ValueError: If ``num_envs`` is below the number of pairs (a group would be empty), or a
            sequence is empty.
    """
    pairs = [(int(n), float(s)) for n in n_links for s in max_step_deg]
    if not pairs:
        raise ValueError(
            f"a mix needs at least one n and one max step, got n_links {list(n_links)} and "
            f"max_step_deg {list(max_step_deg)}"
        )
    if num_envs < len(pairs):
        raise ValueError(
            f"num_envs {num_envs} is below the {len(pairs)} (n, max step) groups of the mix: "
            "each group needs a sub-env"
        )
    base, extra = divmod(num_envs, len(pairs))
    return [MixedGroup(n, s, base + (1 if k < extra else 0)) for k, (n, s) in enumerate(pairs)]


def _features(
    obs: npt.NDArray[np.float32], max_step: float, error_limit: float
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """CCD's (unclipped) action ``(k, 1)`` and the features ``(k, N_CYCLIC_FEATURES)``."""
    with torch.no_grad():
        ccd, features = cyclic_joint_features(torch.from_numpy(obs), max_step, error_limit)
    return ccd.numpy(), features.numpy()


class MixedCyclicVecEnv(VecEnv):
    """Groups of cyclic ``VecEnv`` of different ``n`` (and max step) as one ``VecEnv``.

    The observation is the named joint's features (``N_CYCLIC_FEATURES`` float32s, the same
    size at every ``n``), the action the gain on CCD's step (see the module docstring).
    Sub-env ``i`` of the whole is row ``i - offset`` of its group, groups in order. A finished
    sub-env's ``terminal_observation`` is given as features too (SB3 bootstraps truncated
    episodes from it). Seeds from :meth:`seed` go to each group at the next :meth:`reset`
    (sub-env ``i`` gets ``seed + i``); ``set_options`` is not supported.

    Args:
        groups: Cyclic SB3 ``VecEnv`` of one ``n`` each (unmonitored: monitor the whole).
        max_steps: Each group's max step [rad].
        error_limit: The envs' error limit.

    Raises:
        ValueError: If the lengths differ, a group is empty or not in cyclic mode.
    """

    def __init__(
        self,
        groups: Sequence[VecEnv],
        max_steps: Sequence[float],
        error_limit: float = DEFAULT_ERROR_LIMIT,
    ) -> None:
        if not groups or len(groups) != len(max_steps):
            raise ValueError(
                f"need one max step per group, got {len(groups)} groups and {len(max_steps)} "
                "max steps"
            )
        for venv in groups:
            if venv.action_space.shape != (1,):
                raise ValueError(f"every group must be in cyclic mode, got {venv.action_space}")
        self.groups = list(groups)
        self.max_steps = [float(s) for s in max_steps]
        self.error_limit = float(error_limit)
        sizes = [venv.num_envs for venv in self.groups]
        self.offsets = np.concatenate(([0], np.cumsum(sizes))).tolist()
        observation_space = gymnasium.spaces.Box(
            -np.inf, np.inf, (N_CYCLIC_FEATURES,), dtype=np.float32
        )
        action_space = gymnasium.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        super().__init__(sum(sizes), observation_space, action_space)
        self._ccd = [np.zeros((k, 1), dtype=np.float32) for k in sizes]
        self._actions: npt.NDArray[Any] | None = None

    def _slice(self, k: int) -> slice:
        return slice(self.offsets[k], self.offsets[k + 1])

    def _observe(self, k: int, obs: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        ccd, features = _features(obs, self.max_steps[k], self.error_limit)
        self._ccd[k] = ccd
        return features

    def reset(self) -> npt.NDArray[np.float32]:
        """Reset every group (with the pending seeds); the features of the first observations."""
        parts = []
        infos: list[dict[str, Any]] = []
        for k, venv in enumerate(self.groups):
            first = self._seeds[self.offsets[k]]
            if first is not None:
                venv.seed(first)
            parts.append(self._observe(k, venv.reset()))
            infos += list(venv.reset_infos)
        self.reset_infos = infos
        self._reset_seeds()
        self._reset_options()
        return np.concatenate(parts)

    def step_async(self, actions: npt.NDArray[Any]) -> None:
        """Store the gains of the next :meth:`step_wait`."""
        self._actions = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, 1)

    def step_wait(self) -> VecEnvStepReturn:
        """Send ``clip(c (1 + clip(g)), -1, 1)`` to each group and step them all."""
        if self._actions is None:
            raise RuntimeError("step_wait() called without a pending step_async()")
        gains, self._actions = np.clip(self._actions, -1.0, 1.0), None
        for k, venv in enumerate(self.groups):
            venv.step_async(np.clip(self._ccd[k] * (1.0 + gains[self._slice(k)]), -1.0, 1.0))
        parts, rewards, dones, infos = [], [], [], []
        for k, venv in enumerate(self.groups):
            obs, reward, done, info = venv.step_wait()
            parts.append(self._observe(k, obs))
            ended = np.flatnonzero(done)
            if ended.size:
                final = np.stack([info[i]["terminal_observation"] for i in ended])
                terminal = _features(final.astype(np.float32), self.max_steps[k], self.error_limit)
                for row, i in zip(terminal[1], ended.tolist(), strict=True):
                    info[i] = {**info[i], "terminal_observation": row}
            rewards.append(reward)
            dones.append(done)
            infos += list(info)
            self.reset_infos[self.offsets[k] : self.offsets[k + 1]] = list(venv.reset_infos)
        return (
            np.concatenate(parts),
            np.concatenate(rewards).astype(np.float32),
            np.concatenate(dones),
            infos,
        )

    def close(self) -> None:
        """Close every group."""
        for venv in self.groups:
            venv.close()

    def _rows(self, indices: VecEnvIndices) -> list[tuple[int, int]]:
        """``(group, row in group)`` of each index asked."""
        out = []
        for i in self._get_indices(indices):
            k = int(np.searchsorted(self.offsets, i, side="right")) - 1
            out.append((k, int(i) - self.offsets[k]))
        return out

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Each sub-env's value of ``attr_name`` (from its group)."""
        return [self.groups[k].get_attr(attr_name, [row])[0] for k, row in self._rows(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set ``attr_name`` in every group (the groups share no state; all indices only).

        Raises:
            ValueError: If ``indices`` does not name every sub-env.
        """
        idx = sorted({self.offsets[k] + row for k, row in self._rows(indices)})
        if idx != list(range(self.num_envs)):
            raise ValueError(
                f"set_attr({attr_name!r}) must apply to all {self.num_envs} sub-envs, got {idx}"
            )
        for venv in self.groups:
            venv.set_attr(attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Call the method in the groups of the indices asked; one result per index."""
        out = []
        for k, row in self._rows(indices):
            method = self.groups[k].env_method
            out.append(method(method_name, *method_args, indices=[row], **method_kwargs)[0])
        return out

    def env_is_wrapped(
        self, wrapper_class: type[gymnasium.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """Each sub-env's answer, from its group."""
        return [
            self.groups[k].env_is_wrapped(wrapper_class, [row])[0] for k, row in self._rows(indices)
        ]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """Every group's frames, in order."""
        return [frame for venv in self.groups for frame in venv.get_images()]


def is_mixed(args: Args) -> bool:
    """Whether a run trains on a mix (``train_n_links`` or ``train_max_step_deg`` given)."""
    return bool(args.train_n_links or args.train_max_step_deg)


def train_steps(args: Args) -> tuple[float, ...]:
    """The max steps [deg] a run trains at: ``train_max_step_deg``, else ``max_step_deg``."""
    return tuple(args.train_max_step_deg) or (args.max_step_deg,)


def make_mixed_env(args: Args) -> VecEnv:
    """The training ``VecEnv`` of a mixed run: :class:`MixedCyclicVecEnv`, monitored.

    One native vector env per (n, max step) of :func:`mixed_groups` over ``train_n_links``
    (else ``n_links``) and :func:`train_steps`; each has the run's training horizon per link
    (``max_cycles = per link * its n``), targets and starts. Group sub-env ``i`` of the whole
    is seeded ``seed + i``. With ``normalize_reward`` each group's rewards are scaled by its
    own running return statistics (a ``VecNormalize`` per group, observations untouched): the
    groups' returns differ by orders of magnitude (1 deg against 100 deg, n = 10 against 100),
    and one scale for all would let the longest episodes' advantages drown the others'.
    """
    sizes = tuple(args.train_n_links) or (args.n_links,)
    per_link = args.train_cycles_per_link or DEFAULT_TRAIN_CYCLES_PER_LINK[args.action_mode]
    venvs: list[VecEnv] = []
    max_steps: list[float] = []
    offset = 0
    for group in mixed_groups(sizes, train_steps(args), args.num_envs):
        kwargs = args.env_kwargs(per_link * group.n_links, args.target, args.start)
        kwargs.update(n_links=group.n_links, max_step_deg=group.max_step_deg)
        venv = make_sb3_vec_env(
            args.env_id,
            num_envs=group.num_envs,
            seed=args.seed + offset,
            monitor=False,
            **kwargs,
        )
        if args.normalize_reward:
            venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=args.gamma)
        venvs.append(venv)
        max_steps.append(math.radians(group.max_step_deg))
        offset += group.num_envs
    return VecMonitor(MixedCyclicVecEnv(venvs, max_steps), info_keywords=("is_success",))


def export_mixed(
    policy: Any, directory: str | Path, args: Args, provenance: dict[str, Any]
) -> Path:
    """Write a mixed run's actor as the shipped files, supporting every max step it trained at.

    ``policy`` is the run's ``MlpPolicy`` on the features; the actor's features take the max
    step :func:`baselines.learned.load_learned` is asked for.
    """
    return export_run(
        policy,
        directory,
        schedule=args.schedule,
        max_step_deg=tuple(sorted(train_steps(args))),
        provenance=provenance,
        error_limit=DEFAULT_ERROR_LIMIT,
    )
