"""An SB3 ``VecEnv`` over the native vector env, so SB3 trains on one batched computation.

SB3 2.x refuses Gymnasium ``VectorEnv`` objects; :class:`SB3VecEnv` gives it the batched
:class:`~chain_env.envs.vector.NLinkChainVectorEnv` with SB3's own semantics, those of its
``DummyVecEnv`` of single envs (``tests/train/test_sb3_vec.py`` checks the two step for step):

* ``reset()`` returns the observations only; the reset infos go to ``reset_infos``. Seeds from
  :meth:`seed` (sub-env ``k`` gets ``seed + k``) and options from :meth:`set_options` (one dict,
  or one per sub-env) apply to the next ``reset()`` only, not to automatic resets.
* ``step`` resets a finished sub-env in the same step (the vector env runs in
  ``AutoresetMode.SAME_STEP``): its observation is the new episode's first one, its info the
  last step's info plus ``terminal_observation``; every info has ``TimeLimit.truncated``
  (truncated and not terminated), so SB3 bootstraps truncated episodes. ``is_success`` is in
  every info, so SB3 logs ``rollout/success_rate`` once the env is monitored
  (:class:`~stable_baselines3.common.vec_env.VecMonitor`, which :func:`make_sb3_vec_env`
  adds); rewards are a float32 array, dones a bool array.
* ``get_attr`` returns per-sub-env values for the vector env's batched state
  (:data:`~chain_env.envs.vector.PER_ENV_ATTRIBUTES`: ``q``, ``target``, ``error``, ...) and the
  shared value otherwise (``n_links``, ``max_step``, ...). The sub-envs share one batched state,
  so ``set_attr`` and ``env_method`` act on the vector env as a whole: ``set_attr`` needs every
  index, ``env_method`` calls the method once and returns its result for each index asked.
  ``env_is_wrapped`` is ``False`` (no sub-env is a wrapped ``gymnasium.Env``).

SB3 wants a list of ``num_envs`` info dicts per step; building them is the adapter's main cost
beyond the batched step (about a microsecond per sub-env).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium
import numpy as np
import numpy.typing as npt
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from chain_env.envs.vector import PER_ENV_ATTRIBUTES, NLinkChainVectorEnv
from chain_env.kinematics import validate_count
from chain_env.registration import SUITE_IDS
from train.config import MAX_NUM_ENVS, MAX_SEED
from train.curriculum import DistanceCurriculum, check_radius_fraction

__all__ = ["SB3VecEnv", "make_sb3_vec_env"]

# The ids whose env the native vector env batches: the configurable one and the suite (the goal
# ids have dict observations).
_ENV_IDS = ("NLinkChain-v0", *SUITE_IDS)


class SB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` view of an :class:`NLinkChainVectorEnv` (see the module docstring).

    Args:
        vec_env: The native vector env, created with ``autoreset_mode=AutoresetMode.SAME_STEP``
            (``make_sb3_vec_env`` does it).

    Raises:
        ValueError: If ``vec_env`` is not an ``NLinkChainVectorEnv`` in same-step mode.
    """

    def __init__(self, vec_env: NLinkChainVectorEnv) -> None:
        if not isinstance(vec_env, NLinkChainVectorEnv):
            raise ValueError(f"vec_env must be an NLinkChainVectorEnv, got {type(vec_env)!r}")
        if vec_env.autoreset_mode != AutoresetMode.SAME_STEP:
            raise ValueError(
                "vec_env must autoreset in the same step (SB3 semantics): create it with "
                f"autoreset_mode=AutoresetMode.SAME_STEP, got {vec_env.autoreset_mode!r}"
            )
        self.venv = vec_env
        self.extensions: dict[str, Any] = {}
        super().__init__(
            vec_env.num_envs, vec_env.single_observation_space, vec_env.single_action_space
        )
        self._actions: npt.NDArray[Any] | None = None
        self._cyclic = vec_env.action_mode == "cyclic"

    # --- the VecEnv API ---------------------------------------------------------------------

    def reset(self) -> npt.NDArray[np.float32]:
        """Reset every sub-env with the pending seeds and options (then forget them)."""
        seeds = list(self._seeds)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        obs = np.empty(0, dtype=np.float32)  # replaced: there is always at least one group
        for mask, options in self._option_groups(self._options):
            if mask is not None:
                options = {**options, "reset_mask": mask}
            obs, info = self.venv.reset(seed=seeds, options=options or None)
            rows = list(range(self.num_envs)) if mask is None else np.flatnonzero(mask).tolist()
            for k, entry in zip(rows, self._info_dicts(info, rows, None), strict=True):
                infos[k] = entry
        self.reset_infos = infos
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: npt.NDArray[Any]) -> None:
        """Store the actions of the next :meth:`step_wait`."""
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Step every sub-env; finished ones are reset in the same step (SB3 semantics)."""
        if self._actions is None:
            raise RuntimeError("step_wait() called without a pending step_async()")
        actions, self._actions = self._actions, None
        obs, rewards, terminated, truncated, info = self.venv.step(actions)
        dones = terminated | truncated
        timeouts = (truncated & ~terminated).tolist()
        infos = self._info_dicts(info, None, timeouts)
        if dones.any():
            ended = np.flatnonzero(dones).tolist()
            final = self._info_dicts(info["final_info"], ended, [timeouts[k] for k in ended])
            for k, entry in zip(ended, final, strict=True):
                # The new episode's first info (as DummyVecEnv's reset_infos: no timeout key).
                first = infos[k]
                del first["TimeLimit.truncated"]
                self.reset_infos[k] = first
                entry["terminal_observation"] = info["final_obs"][k]
                infos[k] = entry
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        """Close the vector env."""
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Per-sub-env values of a batched attribute, else the shared value for each index.

        Raises:
            AttributeError: If neither the adapter's extensions nor the vector env have it.
        """
        idx = list(self._get_indices(indices))
        if attr_name in self.extensions:
            return [self.extensions[attr_name]] * len(idx)
        value = getattr(self.venv, attr_name)
        if attr_name in PER_ENV_ATTRIBUTES:
            return [None if value is None else value[k] for k in idx]
        return [value] * len(idx)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the vector env (all sub-envs share it).

        Raises:
            ValueError: If ``indices`` does not name every sub-env.
            AttributeError: If the attribute is read-only.
        """
        idx = sorted(set(self._get_indices(indices)))
        if idx != list(range(self.num_envs)):
            raise ValueError(
                f"the sub-envs share one batched state: set_attr({attr_name!r}) must apply to "
                f"all {self.num_envs} of them, got indices {idx}"
            )
        setattr(self.venv, attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Call a method of an extension (the curriculum) or of the vector env, once.

        Returns:
            The result, once per index asked.
        """
        idx = list(self._get_indices(indices))
        for extension in self.extensions.values():
            method = getattr(extension, method_name, None)
            if callable(method):
                return [method(*method_args, **method_kwargs)] * len(idx)
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result] * len(idx)

    def env_is_wrapped(
        self, wrapper_class: type[gymnasium.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """``False`` for each index: the sub-envs are rows of one batch, not wrapped envs."""
        return [False] * len(list(self._get_indices(indices)))

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One ``rgb_array`` frame per sub-env (``render_mode="rgb_array"`` only)."""
        frames = self.venv.render()
        return [None] * self.num_envs if frames is None else list(frames)

    # --- internals -------------------------------------------------------------------------------

    def _info_dicts(
        self, info: dict[str, Any], rows: list[int] | None, timeouts: list[bool] | None
    ) -> list[dict[str, Any]]:
        """The single env's info dicts of ``rows`` (``None``: all) from the dict of arrays.

        With ``timeouts`` (one per row), each dict also gets ``TimeLimit.truncated``. This is
        the adapter's main cost per sub-env (a dict literal per sub-env is the fastest way to
        build them, about 0.2 us each).
        """

        def column(key: str) -> list[Any]:
            values = info[key] if rows is None else info[key][rows]
            return list(values) if key == "end_point" else values.tolist()

        dicts = [
            {"error": e, "is_success": s, "cycles": c, "joint_updates": u, "end_point": p}
            for e, s, c, u, p in zip(
                column("error"),
                column("is_success"),
                column("cycles"),
                column("joint_updates"),
                column("end_point"),
                strict=True,
            )
        ]
        if self._cyclic:
            for entry, joint in zip(dicts, column("next_joint"), strict=True):
                entry["next_joint"] = joint
        if timeouts is not None:
            for entry, timeout in zip(dicts, timeouts, strict=True):
                entry["TimeLimit.truncated"] = timeout
        return dicts

    def _option_groups(
        self, options: list[dict[str, Any]]
    ) -> list[tuple[npt.NDArray[np.bool_] | None, dict[str, Any]]]:
        """Per-sub-env option dicts as vector-env resets: ``(mask or None, options)`` each.

        Sub-envs with the same option keys reset together, with one row per sub-env in each
        option (the vector env reads only the masked rows).
        """
        keys = [frozenset(o) for o in options]
        if all(k == keys[0] for k in keys):
            return [(None, self._stack(options, range(self.num_envs), keys[0]))]
        groups = []
        for key_set in dict.fromkeys(keys):
            mask = np.array([k == key_set for k in keys], dtype=np.bool_)
            groups.append((mask, self._stack(options, np.flatnonzero(mask), key_set)))
        return groups

    def _stack(
        self, options: list[dict[str, Any]], rows: Iterable[int], keys: frozenset[str]
    ) -> dict[str, Any]:
        out: dict[str, Any] = {}
        rows = list(rows)
        for key in keys:
            if key == "target":
                width = 2
            elif key == "q":
                width = self.venv.n_links
            else:
                raise ValueError(f"unknown reset option {key!r}; allowed: ['q', 'target']")
            full = np.zeros((self.num_envs, width), dtype=np.float64)
            for k in rows:
                value = np.asarray(options[k][key], dtype=np.float64)
                if value.shape != (width,):
                    raise ValueError(
                        f"reset option {key!r} of sub-env {k} must have shape ({width},), got "
                        f"shape {value.shape}"
                    )
                full[k] = value
            out[key] = full
        return out


def make_sb3_vec_env(
    env_id: str = "NLinkChain-v0",
    num_envs: int = 8,
    seed: int | None = None,
    curriculum: float | None = None,
    monitor: bool = True,
    **env_kwargs: Any,
) -> VecEnv:
    """The native vector env as an SB3 ``VecEnv``, seeded like SB3's ``make_vec_env``.

    Args:
        env_id: ``"NLinkChain-v0"`` or a suite id (``"NLinkChain-n10-joints-v0"``, ...,
            :data:`chain_env.SUITE_IDS`), whose registered settings and horizon
            (``gymnasium.spec(env_id)``'s ``kwargs`` and ``max_episode_steps``) the sub-envs
            take, so that they run the episodes of ``gymnasium.make(env_id)``.
        num_envs: Number of sub-envs, 1 to ``2**16``.
        seed: Sub-env ``k`` gets ``seed + k`` at the first reset; the action space is seeded
            with ``seed``. ``None``: random; else 0 to ``2**32 - 1`` (as ``nlink-train``).
        curriculum: ``None``, or the initial radius fraction of a
            :class:`train.curriculum.DistanceCurriculum` (raised through
            ``env_method("set_radius_fraction", f)``).
        monitor: Wrap in ``VecMonitor`` (episode returns and lengths, ``is_success`` kept in
            the episode info), which SB3 needs to log ``rollout/ep_rew_mean`` and
            ``rollout/success_rate``.
        **env_kwargs: The single env's keyword arguments; with a suite id, those it leaves
            open (``reward_type``, ``start``, ...) or its own values.

    Returns:
        ``VecMonitor(SB3VecEnv(...))``, or the bare adapter with ``monitor=False``.

    Raises:
        ValueError: Naming the bad argument: an ``env_id`` other than ``"NLinkChain-v0"`` or
            a suite id (``"chain_env:"`` prefix allowed), a setting in ``env_kwargs`` that
            differs from the suite id's (both named), ``num_envs`` not an integer in
            ``[1, MAX_NUM_ENVS]`` (:data:`train.config.MAX_NUM_ENVS`), ``seed`` not ``None`` or
            an integer in ``[0, MAX_SEED]``, ``curriculum`` not ``None`` or a finite number
            > 0, ``monitor`` not a bool, ``autoreset_mode`` among ``env_kwargs``, or a bad
            setting of the env (:class:`chain_env.ChainConfig`'s message).
    """
    if not (isinstance(env_id, str) and env_id.removeprefix("chain_env:") in _ENV_IDS):
        raise ValueError(f"env_id must be one of {_ENV_IDS}, got {env_id!r}")
    validate_count("num_envs", num_envs, 1, MAX_NUM_ENVS)
    if seed is not None:
        seed = validate_count("seed", seed, 0, MAX_SEED)
    if curriculum is not None:
        try:
            curriculum = check_radius_fraction(curriculum)
        except ValueError as exc:
            raise ValueError(f"curriculum (the initial radius fraction): {exc}") from exc
    if not isinstance(monitor, (bool, np.bool_)):
        raise ValueError(f"monitor must be a bool, got {monitor!r}")
    if "autoreset_mode" in env_kwargs:
        raise ValueError("autoreset_mode is fixed to SAME_STEP by the SB3 adapter")
    env_kwargs = {
        **_registered_settings(env_id.removeprefix("chain_env:"), env_kwargs),
        **env_kwargs,
    }
    vec = NLinkChainVectorEnv(int(num_envs), autoreset_mode=AutoresetMode.SAME_STEP, **env_kwargs)
    adapter = SB3VecEnv(vec)
    if curriculum is not None:
        sampler = DistanceCurriculum(curriculum)
        vec.set_target_sampler(sampler)
        adapter.extensions["curriculum"] = sampler
    if seed is not None:
        adapter.seed(seed)
        adapter.action_space.seed(seed)
    if monitor:
        return VecMonitor(adapter, info_keywords=("is_success",))
    return adapter


def _registered_settings(env_id: str, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The settings ``gymnasium.make(env_id)`` builds its env with, horizon included.

    The spec's ``max_episode_steps`` (the suite's ``TimeLimit``) becomes ``max_cycles``, the
    env's own truncation, where it comes first.

    Raises:
        ValueError: If ``env_kwargs`` gives one of them another value (both named).
    """
    spec = gymnasium.spec(env_id)
    settings = dict(spec.kwargs)
    if spec.max_episode_steps is not None:
        cap = settings.get("max_cycles")
        settings["max_cycles"] = (
            spec.max_episode_steps if cap is None else min(cap, spec.max_episode_steps)
        )
    for name, registered in settings.items():
        if name in env_kwargs and not _same_setting(env_kwargs[name], registered):
            raise ValueError(
                f"{name}={env_kwargs[name]!r} conflicts with {env_id}, registered with "
                f"{name}={registered!r}: leave it out, or take NLinkChain-v0 for other settings"
            )
    return settings


def _same_setting(given: object, registered: object) -> bool:
    """Whether ``given`` is ``registered`` (a number or a string), whatever its type."""
    if isinstance(given, (bool, np.bool_)) or not isinstance(given, (str, int, float, np.generic)):
        return False
    try:
        return bool(given == registered)
    except (TypeError, ValueError):
        return False
