"""``NLinkChainVectorEnv``: ``num_envs`` copies of ``NLinkChain-v0`` stepped in one batch.

``gymnasium.make_vec("NLinkChain-v0", num_envs=1024, n_links=10)`` returns this class (it is the
registered ``vector_entry_point``). Every sub-env follows the single environment's contract
(:class:`chain_env.envs.nlink_chain.NLinkChainEnv`): the same constructor kwargs and
validation, the same spaces, reward, termination, truncation, observation and info keys. The
whole batch is advanced by one compiled call (:func:`chain_env._fast.step_batch`, numba,
compiled on first use and cached); no Python loop runs over the sub-envs in :meth:`step`
(resets draw from each sub-env's own generator, so they loop over the sub-envs that reset).

Equivalence with the single env, bit for bit
    Sub-env ``k`` behaves exactly like a single env reset with seed ``seed + k`` and fed the
    same actions, by construction: the single env runs the same kernels
    (:mod:`chain_env._fast`) on a batch of one, and a sub-env's results depend only on its own
    state and action; the reward is :func:`chain_env.task.compute_reward`'s, bit for bit. So
    observations, rewards, flags and infos are identical, across episode boundaries.
    ``tests/test_vector.py`` checks it against ``N`` single envs and against Gymnasium's
    ``SyncVectorEnv`` of single envs in every autoreset mode.

Cost per sub-env step
    The kernels' stages are loops over the sub-envs (structure-of-arrays state), which LLVM
    vectorises. ``"joints"`` mode moves every joint: ``n`` vectorised ``sincos`` and the link
    directions as complex products, O(n). ``"cyclic"`` mode moves joint ``j`` only: one
    ``sincos`` and a rotation of the end point about ``p_j``, with the joint positions rebuilt
    once per pass, amortised O(1) (see :mod:`chain_env._fast`).

Autoreset (``autoreset_mode``, default ``NEXT_STEP`` as in ``CartPoleVectorEnv``)
    * ``NEXT_STEP``: the step after a sub-env terminated or truncated resets it (its action is
      ignored) and returns the reset observation and info, reward 0 and both flags ``False``.
    * ``SAME_STEP``: a sub-env that ends is reset in the same step; the returned observation and
      info are the reset ones, and ``info["final_obs"]`` (object array of observations) and
      ``info["final_info"]`` (dict of arrays) hold the last step's, with Gymnasium's masks
      ``info["_final_obs"]`` and ``info["_final_info"]`` (this is the layout of
      ``SyncVectorEnv(..., autoreset_mode=SAME_STEP)``). The SB3 adapter uses this mode.
    * ``DISABLED``: nothing resets by itself; call ``reset(options={"reset_mask": mask})``.
      Stepping a sub-env that has ended continues its episode (its cycle count keeps growing).

Info (a dict of arrays, Gymnasium's layout)
    ``error`` (float64), ``is_success`` (bool), ``cycles`` (int64), ``joint_updates`` (int64),
    ``end_point`` (float64 ``(num_envs, 2)``) and, in cyclic mode, ``next_joint`` (int64), each
    with a boolean mask ``_key`` (all ``True``; after a masked reset only the reset sub-envs').

Reset options (``reset(seed=..., options=...)``)
    ``target`` and ``q`` as in the single env, either one value for every sub-env (shape ``(2,)``
    and ``(n,)``) or one row per sub-env (``(num_envs, 2)``, ``(num_envs, n)``); plus
    ``reset_mask`` (bool ``(num_envs,)``) to reset only some sub-envs, as ``SyncVectorEnv`` does.
    With a mask, only the masked rows of per-env options and seeds are used.

``max_episode_steps`` (passed by ``make_vec`` when a spec sets it) truncates like Gymnasium's
``TimeLimit``: ``truncated`` becomes ``True`` once a sub-env has made that many steps, even in
the step that terminates it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium
import numpy as np
import numpy.typing as npt
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from chain_env import _fast, task
from chain_env.envs._settings import ChainSettings
from chain_env.kinematics import FloatArray, forward_kinematics, reach_limits, validate_angles

__all__ = ["PER_ENV_ATTRIBUTES", "NLinkChainVectorEnv", "TargetSampler"]

TargetSampler = Callable[[np.random.Generator, FloatArray, FloatArray], "npt.ArrayLike | None"]
"""``sampler(rng, end_point, link_lengths) -> target or None`` (see ``set_target_sampler``)."""

# Read-only properties that hold one value per sub-env (first axis ``num_envs``); the SB3
# adapter splits them by sub-env in ``get_attr``.
PER_ENV_ATTRIBUTES: tuple[str, ...] = (
    "q",
    "target",
    "end_point",
    "error",
    "cycles",
    "joint_updates",
    "next_joint",
)
_OPTION_KEYS = frozenset({"target", "q", "reset_mask"})
_INFO_KEYS = ("error", "is_success", "cycles", "joint_updates", "end_point", "next_joint")
_F32 = np.dtype(np.float32)
_F64 = np.dtype(np.float64)


def _check_positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


class NLinkChainVectorEnv(ChainSettings, VectorEnv):
    """``num_envs`` independent ``NLinkChain-v0`` chains stepped in one batched computation.

    See the module docstring for the equivalence with the single env, the autoreset modes, the
    info layout and the reset options.

    Example:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> import chain_env
        >>> envs = gym.make_vec("NLinkChain-v0", num_envs=4, n_links=5, action_mode="cyclic")
        >>> obs, info = envs.reset(seed=0)
        >>> obs.shape, info["cycles"].tolist()
        ((4, 25), [0, 0, 0, 0])
        >>> obs, reward, terminated, truncated, info = envs.step(np.ones((4, 1)))
        >>> info["cycles"].tolist(), info["next_joint"].tolist()
        ([1, 1, 1, 1], [3, 3, 3, 3])

    Args:
        num_envs: Number of sub-envs, >= 1.
        n_links: See the single env (all the keyword arguments up to ``render_mode`` are its
            own, validated by it, with the same defaults).
        link_lengths: As the single env.
        max_step_deg: As the single env.
        error_limit: As the single env.
        max_cycles: As the single env.
        target: As the single env.
        start: As the single env.
        action_mode: As the single env.
        schedule: As the single env.
        reward_type: As the single env.
        render_mode: ``None`` or ``"rgb_array"`` (:meth:`render` returns one frame per sub-env).
        max_episode_steps: ``None`` or an extra truncation limit (``TimeLimit`` semantics).
        autoreset_mode: An :class:`~gymnasium.vector.AutoresetMode` or its value
            (``"NextStep"``, ``"SameStep"``, ``"Disabled"``).

    Raises:
        ValueError: On any invalid argument (naming it).
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 - Gymnasium's convention (copied per instance)
        "render_modes": ["rgb_array"],
        "render_fps": 30,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        *,
        n_links: int = 10,
        link_lengths: npt.ArrayLike | None = None,
        max_step_deg: float = 10.0,
        error_limit: float = 0.01,
        max_cycles: int | None = None,
        target: str | npt.ArrayLike = "random",
        start: str = "straight",
        action_mode: str = "joints",
        schedule: str = "ccd",
        reward_type: str = "log",
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
    ) -> None:
        from chain_env.envs.nlink_chain import NLinkChainEnv

        self.num_envs = _check_positive_int("num_envs", num_envs)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(
                f"render_mode of the vector env must be None or 'rgb_array', got {render_mode!r}"
            )
        self.max_episode_steps = (
            None
            if max_episode_steps is None
            else _check_positive_int("max_episode_steps", max_episode_steps)
        )
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError as exc:
            raise ValueError(
                f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, "
                f"got {autoreset_mode!r}"
            ) from exc
        # The single env validates every shared kwarg and defines the spaces and the derived
        # settings; one prototype keeps the two from ever disagreeing on them.
        proto = NLinkChainEnv(
            n_links=n_links,
            link_lengths=link_lengths,
            max_step_deg=max_step_deg,
            error_limit=error_limit,
            max_cycles=max_cycles,
            target=target,
            start=start,
            action_mode=action_mode,
            schedule=schedule,
            reward_type=reward_type,
            render_mode=None,
        )
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self._n = proto.n_links
        self._lengths = np.ascontiguousarray(proto.link_lengths, dtype=np.float64)
        self._total = float(proto.total_length)
        self._max_step = float(proto.max_step)
        self._error_limit = float(proto.error_limit)
        # compute_reward's normaliser, computed the same way so rewards match it bit for bit.
        self._log_scale = math.log1p(2.0 * self._total / self._error_limit)
        self._max_cycles = int(proto.max_cycles)
        self._action_mode = proto.action_mode
        self._schedule = proto.schedule
        self._reward_type = proto.reward_type
        self._cyclic = self._action_mode == "cyclic"
        # The prototype has validated ``target``; this only resolves it (as the single env does).
        if isinstance(target, str):
            self._fixed_target = (
                None if target == "random" else task.paper_point(int(target[-1]), self._lengths)
            )
        else:
            self._fixed_target = task.check_reachable(target, self._lengths)
        self._random_start = start == "random"
        proto.close()

        self.single_observation_space = proto.observation_space
        self.single_action_space = proto.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

        n, m = self._n, self.num_envs
        self._time_limit = (
            np.iinfo(np.int64).max if self.max_episode_steps is None else self.max_episode_steps
        )
        # The kernels' state, one column per sub-env (chain_env._fast's layout).
        self._P = _fast.new_params(
            self._lengths, self._max_step, self._error_limit, self._cyclic, self._schedule == "iccd"
        )
        self._F = np.zeros((_fast.float_rows(n), m), dtype=np.float64)
        self._I = np.zeros((_fast.INT_ROWS, m), dtype=np.int64)
        self._I[_fast.NEXT] = n - 1
        self._W = np.zeros((_fast.scratch_rows(n), m), dtype=np.float64)
        self._bind_views()
        self._obs = np.zeros((m, self.single_observation_space.shape[0]), dtype=np.float32)
        self._pending = False  # NEXT_STEP: some sub-envs reset at the next step
        self._info_keys = _INFO_KEYS if self._cyclic else _INFO_KEYS[:-1]
        self._rngs: list[np.random.Generator | None] = [None] * m
        self._sampler: TargetSampler | None = None
        self._has_reset = False

    # --- read-only properties (the single env's, batched) ------------------------------------

    @property
    def q(self) -> FloatArray:
        """Joint angles (unwrapped) [rad], shape ``(num_envs, n)`` (a copy)."""
        return self._q.T.copy()

    @property
    def target(self) -> FloatArray:
        """Targets, shape ``(num_envs, 2)`` (a copy)."""
        return self._target.T.copy()

    @property
    def end_point(self) -> FloatArray:
        """End points ``p_n``, shape ``(num_envs, 2)`` (a copy)."""
        return self._end.T.copy()

    @property
    def error(self) -> FloatArray:
        """Errors ``|p_n - t|``, shape ``(num_envs,)`` (a copy)."""
        return self._error.copy()

    @property
    def cycles(self) -> npt.NDArray[np.int64]:
        """Steps since each sub-env's reset, shape ``(num_envs,)`` (a copy)."""
        return self._I[_fast.CYCLES].copy()

    @property
    def joint_updates(self) -> npt.NDArray[np.int64]:
        """Joint changes since each sub-env's reset, shape ``(num_envs,)`` (a copy)."""
        return self._I[_fast.UPDATES].copy()

    @property
    def next_joint(self) -> npt.NDArray[np.int64] | None:
        """The joint each sub-env's next step moves (cyclic mode), else ``None``."""
        return self._I[_fast.NEXT].copy() if self._cyclic else None

    # --- Gymnasium API -------------------------------------------------------------------------

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[npt.NDArray[np.float32], dict[str, Any]]:
        """Reset every sub-env (or those in ``options["reset_mask"]``).

        Args:
            seed: ``None`` (keep each sub-env's generator; a fresh random one at the first
                reset), an int ``s`` (sub-env ``k`` gets ``s + k``) or one int-or-``None`` per
                sub-env.
            options: ``target``, ``q`` and ``reset_mask`` (module docstring); any other key is
                refused.

        Returns:
            ``(observations, info)``.

        Raises:
            ValueError: On a bad seed, an unknown option key or an invalid option value.
        """
        seeds = self._parse_seeds(seed)
        opts = dict(options or {})
        unknown = set(opts) - _OPTION_KEYS
        if unknown:
            raise ValueError(
                f"unknown reset option(s) {sorted(unknown)}; allowed: {sorted(_OPTION_KEYS)}"
            )
        mask = self._parse_mask(opts.pop("reset_mask", None))
        rows = np.flatnonzero(mask)
        targets = self._parse_row_option(opts.get("target"), rows, 2, "target")
        angles = self._parse_row_option(opts.get("q"), rows, self._n, "q")
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and mask.all():
            super().reset(seed=int(seed))  # the vector env's own np_random, as VectorEnv does
        self._reset_rows(rows, seeds, targets, angles)  # clears their pending NEXT_STEP reset
        self._has_reset = True
        return self._obs.copy(), self._info(None if mask.all() else mask)

    def step(
        self, actions: npt.ArrayLike
    ) -> tuple[
        npt.NDArray[np.float32],
        npt.NDArray[np.float64],
        npt.NDArray[np.bool_],
        npt.NDArray[np.bool_],
        dict[str, Any],
    ]:
        """Step every sub-env with its row of ``actions`` (see the single env's ``step``).

        Args:
            actions: Shape ``(num_envs, n)`` in joints mode, ``(num_envs, 1)`` in cyclic mode;
                any real dtype (float64 is used as is, never cast to float32). Not modified.

        Returns:
            ``(observations, rewards, terminated, truncated, info)``.

        Raises:
            gymnasium.error.ResetNeeded: Before the first :meth:`reset`.
            ValueError: On a wrong shape, a non-real dtype or a NaN or inf (nothing changes).
        """
        self._require_reset()
        a = self._validate_actions(actions)
        m = self.num_envs
        # Sub-envs that ended at the last step (NEXT_STEP): the kernel skips them (their flags
        # come out False), then they are reset here.
        restart = np.flatnonzero(self._I[_fast.SKIP]) if self._pending else None
        keys = self._info_keys
        flags = np.empty((3 + len(keys), m), dtype=np.bool_)  # fresh outputs of the kernel
        values = np.empty(3 * m, dtype=np.float64)
        counters = np.empty((3, m), dtype=np.int64)
        bad = _fast.step_batch(
            self._F,
            self._I,
            self._P,
            self._W,
            a,
            self._obs,
            flags,
            values,
            counters,
            self._max_cycles,
            self._time_limit,
        )
        if bad >= 0:
            rows = np.flatnonzero(~np.isfinite(a).all(axis=1))[:10]
            raise ValueError(
                f"actions must be finite; sub-env(s) {rows.tolist()} got {a[rows].tolist()}"
            )
        terminated, truncated = flags[0], flags[1]
        info = {
            "error": values[:m],
            "is_success": flags[2],
            "cycles": counters[0],
            "joint_updates": counters[1],
            "end_point": values[m:].reshape(m, 2),
        }
        if self._cyclic:
            info["next_joint"] = counters[2]
        rewards = self._rewards(flags[2])
        if restart is not None and restart.size:
            self._reset_rows(restart, None, None, None)
            self._refresh_info(info, restart)
            rewards[restart] = 0.0
        self._pending = False
        done = terminated | truncated
        final: dict[str, Any] = {}
        if done.any():
            if self.autoreset_mode == AutoresetMode.SAME_STEP:
                ended = np.flatnonzero(done)
                final = self._final_entries(ended, info)
                self._reset_rows(ended, None, None, None)
                self._refresh_info(info, ended)
            elif self.autoreset_mode == AutoresetMode.NEXT_STEP:
                self._I[_fast.SKIP, done] = 1
                self._pending = True
        for k, key in enumerate(keys):
            info[f"_{key}"] = flags[3 + k]
        info.update(final)
        return self._obs.copy(), rewards, terminated, truncated, info

    def set_target_sampler(self, sampler: TargetSampler | None) -> None:
        """Draw each episode's target with ``sampler`` (a training aid, e.g. a curriculum).

        At every reset (explicit or automatic) of a sub-env whose target the reset options do
        not give, after the sub-env's own draws (target, then ``q``), the target becomes
        ``sampler(rng, end_point, link_lengths)``: ``rng`` is that sub-env's generator (so seeded
        resets stay reproducible), ``end_point`` the start configuration's ``p_n`` (shape
        ``(2,)``). A ``None`` result keeps the env's own target; any other must be reachable.
        This is the draw order of a wrapper that resets a single env, redraws the target from
        its ``np_random`` and resets again with both as options. ``None`` removes the sampler.

        Raises:
            ValueError: If ``sampler`` is neither callable nor ``None``.
        """
        if sampler is not None and not callable(sampler):
            raise ValueError(f"sampler must be callable or None, got {sampler!r}")
        self._sampler = sampler

    def render(self) -> tuple[npt.NDArray[np.uint8], ...] | None:
        """One ``rgb_array`` frame per sub-env (``None`` without a render mode)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called on a vector env created without render_mode")
            return None
        from chain_env.rendering import render_frame

        self._require_reset()
        reach = reach_limits(self._lengths)
        positions = forward_kinematics(self.q, self._lengths)
        targets = self.target
        return tuple(
            render_frame(positions[k], targets[k], self._error_limit, reach)
            for k in range(self.num_envs)
        )

    # --- internals -----------------------------------------------------------------------------

    def _bind_views(self) -> None:
        """Named ``(rows, num_envs)`` views of the kernels' state ``F``."""
        n = self._n
        self._q = self._F[:n]
        self._target = self._F[7 * n + _fast.TARGET : 7 * n + _fast.TARGET + 2]
        self._end = self._F[7 * n + _fast.END : 7 * n + _fast.END + 2]
        self._error = self._F[7 * n + _fast.ERROR]

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind_views()  # pickle copies views: bind them to the state again

    def _require_reset(self) -> None:
        if not self._has_reset:
            raise gymnasium.error.ResetNeeded("NLinkChainVectorEnv: call reset() before step()")

    def _parse_seeds(self, seed: Any) -> list[int | None]:
        def check(value: Any) -> int | None:
            if value is None:
                return None
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise ValueError(f"a seed must be None or an integer >= 0, got {value!r}")
            return int(value)

        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            check(seed)
            return [int(seed) + k for k in range(self.num_envs)]
        if isinstance(seed, (str, bytes)) or not isinstance(seed, Sequence):
            raise ValueError(f"seed must be None, an int or a sequence of them, got {seed!r}")
        if len(seed) != self.num_envs:
            raise ValueError(
                f"seed must have one entry per sub-env ({self.num_envs}), got {len(seed)}"
            )
        return [check(s) for s in seed]

    def _parse_mask(self, mask: Any) -> npt.NDArray[np.bool_]:
        if mask is None:
            return np.ones(self.num_envs, dtype=np.bool_)
        arr = np.asarray(mask)
        if arr.dtype != np.bool_ or arr.shape != (self.num_envs,):
            raise ValueError(
                f"reset_mask must be a bool array of shape ({self.num_envs},), got dtype "
                f"{arr.dtype} and shape {arr.shape}"
            )
        if not arr.any():
            raise ValueError("reset_mask must select at least one sub-env, got all False")
        return arr.copy()

    def _parse_row_option(
        self, value: Any, rows: npt.NDArray[np.int64], width: int, name: str
    ) -> FloatArray | None:
        """A ``target``/``q`` option as one validated row per reset sub-env (or ``None``)."""
        if value is None:
            return None
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"reset option {name!r} must be numbers, got {value!r}") from exc
        if arr.shape == (width,):
            arr = np.broadcast_to(arr, (self.num_envs, width))
        elif arr.shape != (self.num_envs, width):
            raise ValueError(
                f"reset option {name!r} must have shape ({width},) or ({self.num_envs}, {width}),"
                f" got shape {arr.shape}"
            )
        out = np.empty((rows.size, width), dtype=np.float64)
        for i, k in enumerate(rows):
            if name == "target":
                out[i] = task.check_reachable(arr[k], self._lengths, name=f"target of sub-env {k}")
            else:
                out[i] = validate_angles(arr[k], self._n, name=f"q of sub-env {k}")
        return out

    def _reset_rows(
        self,
        rows: npt.NDArray[np.int64],
        seeds: list[int | None] | None,
        targets: FloatArray | None,
        angles: FloatArray | None,
    ) -> None:
        """Reset sub-envs ``rows`` like ``NLinkChainEnv.reset`` (same RNG draws, same order)."""
        for i, k in enumerate(rows.tolist()):
            rng = self._rngs[k]
            seed = None if seeds is None else seeds[k]
            if seed is not None or rng is None:
                rng, _ = seeding.np_random(seed)
                self._rngs[k] = rng
            if targets is not None:
                target = targets[i]
            elif self._fixed_target is None:
                target = task.sample_targets(rng, self._lengths)
            else:
                target = self._fixed_target
            if angles is not None:
                q = angles[i]
            elif self._random_start:
                q = task.sample_angles(rng, self._n)
            else:
                q = np.zeros(self._n)
            if self._sampler is not None and targets is None:
                end = forward_kinematics(q, self._lengths)[-1]
                drawn = self._sampler(rng, end, self._lengths.copy())
                if drawn is not None:
                    target = task.check_reachable(drawn, self._lengths, name="sampled target")
            self._target[:, k] = target
            self._q[:, k] = q
        _fast.reset_rows(
            self._F,
            self._I,
            self._P,
            self._W,
            self._obs,
            np.ascontiguousarray(rows, dtype=np.int64),
        )

    def _validate_actions(self, actions: Any) -> npt.NDArray[np.floating]:
        """The actions as a C-contiguous float32 or float64 array (the kernel checks NaN/inf)."""
        shape = self.action_space.shape
        if type(actions) is np.ndarray:
            arr = actions
        else:
            try:
                arr = np.asarray(actions)
            except (TypeError, ValueError) as exc:
                raise ValueError(
                    f"actions must be an array of shape {shape}, got {actions!r}"
                ) from exc
        if arr.dtype.kind not in "iuf":
            raise ValueError(f"actions must be real numbers, got dtype {arr.dtype}")
        if arr.shape != shape:
            raise ValueError(f"actions must have shape {shape}, got shape {arr.shape}")
        if arr.dtype != _F32 and arr.dtype != _F64:  # integers, float16, byte-swapped
            return arr.astype(np.float64)
        # float32 stays float32 (read in float64 by the kernel); a strided view is copied.
        return arr if arr.flags.c_contiguous else arr.copy(order="C")

    def _rewards(self, reached: npt.NDArray[np.bool_]) -> FloatArray:
        """``task.compute_reward(error, L, eps, reward_type)`` bit for bit, in place.

        ``reached`` is ``error < eps`` (the terminated flags; rows that are reset right after
        get 0 anyway).
        """
        if self._reward_type == "log":
            rewards = np.divide(self._error, self._error_limit)
            np.log1p(rewards, out=rewards)
            # -log1p(x) / c == log1p(x) / -c exactly (IEEE negation and division).
            np.divide(rewards, -self._log_scale, out=rewards)
        elif self._reward_type == "dense":
            rewards = np.divide(self._error, -self._total)
        else:
            return np.where(reached, 0.0, -1.0)
        np.copyto(rewards, task.SUCCESS_BONUS, where=reached)
        return rewards

    def _info(self, mask: npt.NDArray[np.bool_] | None) -> dict[str, Any]:
        """Gymnasium's dict-of-arrays info from the state, masks ``_key`` (all or ``mask``)."""
        error = self._error.copy()
        values: dict[str, Any] = {
            "error": error,
            "is_success": error < self._error_limit,
            "cycles": self._I[_fast.CYCLES].copy(),
            "joint_updates": self._I[_fast.UPDATES].copy(),
            "end_point": self._end.T.copy(),
        }
        if self._cyclic:
            values["next_joint"] = self._I[_fast.NEXT].copy()
        # One fresh block for all the masks (each key gets its own row).
        present = np.empty((len(values), self.num_envs), dtype=np.bool_)
        present[:] = True if mask is None else mask
        info: dict[str, Any] = {}
        for k, (key, value) in enumerate(values.items()):
            info[key] = value
            info[f"_{key}"] = present[k]
        return info

    def _refresh_info(self, info: dict[str, Any], rows: npt.NDArray[np.int64]) -> None:
        """Overwrite the step's info values of sub-envs ``rows`` (just reset) from the state."""
        error = self._error[rows]
        info["error"][rows] = error
        info["is_success"][rows] = error < self._error_limit
        info["cycles"][rows] = self._I[_fast.CYCLES, rows]
        info["joint_updates"][rows] = self._I[_fast.UPDATES, rows]
        info["end_point"][rows] = self._end[:, rows].T
        if self._cyclic:
            info["next_joint"][rows] = self._I[_fast.NEXT, rows]

    def _final_entries(self, ended: npt.NDArray[np.int64], info: dict[str, Any]) -> dict[str, Any]:
        """``final_obs``/``final_info`` of the sub-envs ``ended`` (before they are reset)."""
        mask = np.zeros(self.num_envs, dtype=np.bool_)
        mask[ended] = True
        final_obs = np.full(self.num_envs, None, dtype=object)
        for k in ended.tolist():
            final_obs[k] = self._obs[k].copy()
        final_info: dict[str, Any] = {}
        for key in self._info_keys:
            # As SyncVectorEnv builds it: zeros where a sub-env did not end.
            value = info[key].copy()
            value[~mask] = 0
            final_info[key] = value
            final_info[f"_{key}"] = mask.copy()
        return {
            "final_obs": final_obs,
            "_final_obs": mask.copy(),
            "final_info": final_info,
            "_final_info": mask.copy(),
        }

    def __repr__(self) -> str:
        return (
            f"NLinkChainVectorEnv(num_envs={self.num_envs}, n_links={self._n}, "
            f"action_mode={self._action_mode!r}, schedule={self._schedule!r}, "
            f"autoreset_mode={self.autoreset_mode.value!r})"
        )
