"""``NLinkChainVectorEnv``: ``num_envs`` copies of ``NLinkChain-v0`` stepped in one batch.

``gymnasium.make_vec("NLinkChain-v0", num_envs=1024, n_links=10)`` returns this class (it is the
registered ``vector_entry_point``). Every sub-env follows the single environment's contract
(:class:`chain_env.envs.nlink_chain.NLinkChainEnv`): the same settings object and validation
(:class:`chain_env.config.ChainConfig`), the same spaces, reward, termination, truncation,
observation and info keys. The whole batch is advanced by one compiled call
(:func:`chain_env._step.step_batch`, numba, compiled on first use and cached), the resets of
the sub-envs that end included; no Python loop runs over the sub-envs in :meth:`step`.

Equivalence with the single env, bit for bit
    Sub-env ``k`` behaves exactly like a single env reset with seed ``seed + k`` and fed the
    same actions, by construction: the single env runs the same kernels
    (:mod:`chain_env._step`) on a batch of one, and a sub-env's results depend only on its own
    state and action; the reward is :func:`chain_env.reward.step_reward`, in the kernel. So
    observations, rewards, flags and infos are identical, across episode boundaries.
    ``tests/chain_env/test_vector.py`` and ``test_autoreset.py`` check it against ``N``
    single envs and against Gymnasium's ``SyncVectorEnv`` of single envs in every autoreset
    mode, over many episode boundaries.

Resets and the generators
    Sub-env ``k`` has its own ``np.random.Generator`` (``get_attr("np_random")``), seeded
    ``seed + k``. A reset draws the target, then ``q``, as the single env does; the compiled
    step draws them from that generator itself, through its bit generator's C
    ``next_double`` (the function ``Generator.uniform`` calls; see :mod:`chain_env._reset`),
    so the values are NumPy's bit for bit and the generator is left where NumPy's own draws
    leave it. This env holds the generators, which keeps their addresses valid; a copy
    (pickle, ``deepcopy``) takes its own. The compiled draws do not take a bit generator's
    lock: do not draw from a sub-env's generator in another thread while this env steps.
    Resets with options (``target``, ``q``), with a target sampler
    (:meth:`set_target_sampler`, a Python callback), or of a sub-env whose generator has no
    ``BitGenerator.ctypes`` run in Python (``chain_env.task``'s samplers), as before.

Cost per sub-env step
    The kernels' stages are loops over the sub-envs (structure-of-arrays state), which LLVM
    vectorises; cyclic mode keeps its links chain by chain instead (:mod:`chain_env._state`),
    since out-of-step episodes read and rewrite them chain by chain. ``"joints"`` mode moves
    every joint: ``n`` vectorised ``sincos`` and the link directions as complex products,
    O(n). ``"cyclic"`` mode moves joint ``j`` only: one
    ``sincos`` and a rotation of the end point about ``p_j``, with the joint positions rebuilt
    once per pass, amortised O(1) (see :mod:`chain_env._moves`); the reward's ``log1p`` is
    branch-free too (:mod:`chain_env._libm`). An automatic reset costs about one sub-env step
    in ``NEXT_STEP`` mode (its draws, and the rebuild of the chain in cyclic mode) and two to
    four in ``SAME_STEP`` mode (the final observation and info too, and ``final_obs`` needs
    one array object per episode that ends, about 80 ns each), plus, in ``SAME_STEP`` mode, a
    fixed cost in every step where some sub-env ends (the full-width final info arrays, their
    views and the object array: about 8 us at 1024 sub-envs, most of it Python's);
    ``benchmarks/bench_vector.py`` measures episodes of 20 and ``50 n`` steps.

Autoreset (``autoreset_mode``, default ``NEXT_STEP`` as in ``CartPoleVectorEnv``)
    * ``NEXT_STEP``: the step after a sub-env terminated or truncated resets it (its action is
      ignored) and returns the reset observation and info, reward 0 and both flags ``False``;
      the compiled step draws and starts it, then observes it with the others, unmoved.
    * ``SAME_STEP``: a sub-env that ends is reset in the same step; the returned observation and
      info are the reset ones, and ``info["final_obs"]`` (object array of observations) and
      ``info["final_info"]`` (dict of arrays) hold the last step's, with Gymnasium's masks
      ``info["_final_obs"]`` and ``info["_final_info"]`` (this is the layout of
      ``SyncVectorEnv(..., autoreset_mode=SAME_STEP)``). The SB3 adapter uses this mode. The
      compiled step copies out the final observations and infos before it resets, into
      arrays that this env hands out at once in Gymnasium's layout (``final_obs`` holds views
      of one fresh block); the steps where no sub-env ends allocate none of them.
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

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
import numpy.typing as npt
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from chain_env import _state, _step
from chain_env.arrays import real_array
from chain_env.config import ChainConfig
from chain_env.constants import MAX_ARRAY_BYTES, MAX_CYCLE_CAP, MAX_NUM_ENVS
from chain_env.envs._access import PER_ENV_ATTRIBUTES, SubEnvAccess
from chain_env.envs._settings import ChainSettings
from chain_env.envs._vector_resets import SubEnvResets, TargetSampler
from chain_env.kinematics import (
    FloatArray,
    forward_kinematics,
    reach_limits,
    validate_count,
)

__all__ = ["PER_ENV_ATTRIBUTES", "NLinkChainVectorEnv", "TargetSampler"]

_OPTION_KEYS = frozenset({"target", "q", "reset_mask"})
_INFO_KEYS = ("error", "is_success", "cycles", "joint_updates", "end_point", "next_joint")
_AUTORESET_CODES = {
    AutoresetMode.DISABLED: _step.DISABLED,
    AutoresetMode.NEXT_STEP: _step.NEXT_STEP,
    AutoresetMode.SAME_STEP: _step.SAME_STEP,
}
_FEW = 16  # final_obs: up to this many ended sub-envs, set one by one
_F32 = np.dtype(np.float32)
_F64 = np.dtype(np.float64)


class NLinkChainVectorEnv(ChainSettings, SubEnvAccess, SubEnvResets, VectorEnv):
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
        config: The settings of every sub-env, a :class:`~chain_env.config.ChainConfig`
            (``None``: the defaults), as in the single env.
        render_mode: ``None`` or ``"rgb_array"`` (:meth:`render` returns one frame per sub-env).
        max_episode_steps: ``None`` or an extra truncation limit (``TimeLimit`` semantics).
        autoreset_mode: An :class:`~gymnasium.vector.AutoresetMode` or its value
            (``"NextStep"``, ``"SameStep"``, ``"Disabled"``).
        **settings: :class:`~chain_env.config.ChainConfig` fields replacing those of
            ``config`` (the single env's keyword arguments, with the same defaults).

    Raises:
        ValueError: On any invalid argument (naming it), or sub-envs whose state would exceed
            :data:`~chain_env.constants.MAX_ARRAY_BYTES` (estimated from ``num_envs`` and
            ``n_links`` before anything is allocated: :func:`chain_env._state.vector_bytes`).
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 - Gymnasium's convention (copied per instance)
        "render_modes": ["rgb_array"],
        "render_fps": 30,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        config: ChainConfig | None = None,
        *,
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        **settings: Any,
    ) -> None:
        self.num_envs = validate_count("num_envs", num_envs, maximum=MAX_NUM_ENVS)
        config = ChainConfig.from_settings(config, **settings)
        needed = _state.vector_bytes(config.n_links, self.num_envs, config.cyclic)
        if needed > MAX_ARRAY_BYTES:
            raise ValueError(
                f"num_envs={self.num_envs} sub-envs of n_links={config.n_links} would take about "
                f"{needed:,} bytes, over the bound of {MAX_ARRAY_BYTES:,} "
                "(chain_env.constants.MAX_ARRAY_BYTES): use fewer sub-envs or links"
            )
        if render_mode not in (None, "rgb_array"):
            raise ValueError(
                f"render_mode of the vector env must be None or 'rgb_array', got {render_mode!r}"
            )
        self.max_episode_steps = (
            None
            if max_episode_steps is None
            else validate_count("max_episode_steps", max_episode_steps, maximum=MAX_CYCLE_CAP)
        )
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError as exc:
            raise ValueError(
                f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, "
                f"got {autoreset_mode!r}"
            ) from exc
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self._adopt(config)
        n = config.n_links

        self.single_action_space, self.single_observation_space = self._single_spaces()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

        m = self.num_envs
        self._time_limit = (
            np.iinfo(np.int64).max if self.max_episode_steps is None else self.max_episode_steps
        )
        # The kernels' state, one column per sub-env (chain_env._state's layout).
        self._params = _state.new_params(config)
        # (Padded columns: see _state.columns; the sub-envs are the first m.)
        self._state, self._counters, self._scratch = _state.new_state(n, _state.columns(m))
        self._counters[_state.NEXT] = n - 1
        self._bind_views()
        size = self.single_observation_space.shape[0]
        self._obs = np.zeros((m, size), dtype=np.float32)
        self._info_keys = _INFO_KEYS if self._cyclic else _INFO_KEYS[:-1]
        self._mask_keys = tuple(f"_{key}" for key in self._info_keys)
        self._autoreset = _AUTORESET_CODES[self.autoreset_mode]
        # Sub-env k's generator, and its addresses for the compiled resets (chain_env._state).
        self._rngs: list[np.random.Generator | None] = [None] * m
        self._rng_addresses = np.zeros((_state.RNG_ROWS, m), dtype=np.int64)
        self._sampler: TargetSampler | None = None
        # The compiled step's reused outputs: the rows that ended or are left to reset here, and
        # (SAME_STEP only) the final observations, copied out of it when a sub-env ends.
        self._rows_out = np.zeros((3, m), dtype=np.int64)
        self._same_step = self.autoreset_mode == AutoresetMode.SAME_STEP
        self._final_obs = np.zeros((m if self._same_step else 0, size), dtype=np.float32)
        # The final infos' arrays for the next step that ends a sub-env: fresh, handed out only
        # by that step (then replaced), so that the steps where nothing ends allocate none.
        # Placeholders in the other modes.
        self._spare_final = self._new_final_arrays()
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
        return self._counts[_state.CYCLES].copy()

    @property
    def joint_updates(self) -> npt.NDArray[np.int64]:
        """Joint changes since each sub-env's reset, shape ``(num_envs,)`` (a copy)."""
        return self._counts[_state.UPDATES].copy()

    @property
    def next_joint(self) -> npt.NDArray[np.int64] | None:
        """The joint each sub-env's next step moves (cyclic mode), else ``None``."""
        return self._counts[_state.NEXT].copy() if self._cyclic else None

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
        flags = np.empty((3 + len(self._info_keys), m), dtype=np.bool_)  # fresh outputs
        values = np.empty(4 * m, dtype=np.float64)
        counts = np.empty((3, m), dtype=np.int64)
        # SAME_STEP: the final infos, written if a sub-env ends (SyncVectorEnv's layout).
        final_values, final_counts, final_flags = self._spare_final
        # One compiled call steps every sub-env and resets those that end (autoreset_mode);
        # what it cannot draw (a target sampler, a sub-env without a known generator) it lists.
        bad, ended, left = _step.KERNELS.step_batch(
            self._state,
            self._counters,
            self._params,
            self._scratch,
            a,
            self._obs,
            flags,
            values,
            counts,
            self._rng_addresses,
            self._rows_out,
            self._final_obs,
            final_values,
            final_counts,
            final_flags,
            self._max_cycles,
            self._time_limit,
            self._autoreset,
            self._sampler is None,
        )
        if bad >= 0:
            rows = np.flatnonzero(~np.isfinite(a).all(axis=1))[:10]
            raise ValueError(
                f"actions must be finite; sub-env(s) {rows.tolist()} got {a[rows].tolist()}"
            )
        info = {
            "error": values[m : 2 * m],
            "is_success": flags[2],
            "cycles": counts[0],
            "joint_updates": counts[1],
            "end_point": values[2 * m :].reshape(m, 2),
        }
        if self._cyclic:
            info["next_joint"] = counts[2]
        final = None
        if ended and self._same_step:
            final = self._final_entries(ended, final_values, final_counts, final_flags)
            self._spare_final = self._new_final_arrays()  # those are handed out now
        if left:  # the resets the kernel left (rewards and flags stay the kernel's)
            rows = self._rows_out[1, :left].copy()
            self._reset_rows(rows, None, None, None)
            self._refresh_info(info, rows)
        for k, key in enumerate(self._mask_keys):
            info[key] = flags[3 + k]
        if final is not None:
            info.update(final)
        return self._obs.copy(), values[:m], flags[0], flags[1], info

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
        """Named ``(rows, num_envs)`` views of the kernels' state (the sub-envs' columns)."""
        n, m = self._n, self.num_envs
        self._q = self._state[:n, :m]
        self._target = self._state[7 * n + _state.TARGET : 7 * n + _state.TARGET + 2, :m]
        self._end = self._state[7 * n + _state.END : 7 * n + _state.END + 2, :m]
        self._error = self._state[7 * n + _state.ERROR, :m]
        self._counts = self._counters[:, :m]

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind_views()  # pickle copies views: bind them to the state again
        # The generators are new objects: the compiled resets need their addresses.
        for k, rng in enumerate(self._rngs):
            if rng is not None:
                self._set_rng(k, rng)

    def _require_reset(self) -> None:
        if not self._has_reset:
            raise gymnasium.error.ResetNeeded("NLinkChainVectorEnv: call reset() before step()")

    def _validate_actions(self, actions: Any) -> npt.NDArray[np.floating]:
        """The actions as a C-contiguous float32 or float64 array (the kernel checks NaN/inf)."""
        shape = self.action_space.shape
        arr = real_array(actions, "actions")
        if arr.shape != shape:
            raise ValueError(f"actions must have shape {shape}, got shape {arr.shape}")
        if arr.dtype != _F32 and arr.dtype != _F64:  # integers, float16, byte-swapped
            return arr.astype(np.float64)
        # float32 stays float32 (read in float64 by the kernel); a strided view is copied.
        return arr if arr.flags.c_contiguous else arr.copy(order="C")

    def _info(self, mask: npt.NDArray[np.bool_] | None) -> dict[str, Any]:
        """Gymnasium's dict-of-arrays info from the state, masks ``_key`` (all or ``mask``)."""
        error = self._error.copy()
        values: dict[str, Any] = {
            "error": error,
            "is_success": error < self._error_limit,
            "cycles": self._counts[_state.CYCLES].copy(),
            "joint_updates": self._counts[_state.UPDATES].copy(),
            "end_point": self._end.T.copy(),
        }
        if self._cyclic:
            values["next_joint"] = self._counts[_state.NEXT].copy()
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
        info["cycles"][rows] = self._counters[_state.CYCLES, rows]
        info["joint_updates"][rows] = self._counters[_state.UPDATES, rows]
        info["end_point"][rows] = self._end[:, rows].T
        if self._cyclic:
            info["next_joint"][rows] = self._counters[_state.NEXT, rows]

    def _new_final_arrays(
        self,
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.bool_]]:
        """Fresh arrays for the kernel's final infos (``SAME_STEP``), else empty placeholders."""
        m = self.num_envs if self._same_step else 0
        return (
            np.empty(3 * m, dtype=np.float64),
            np.empty((3, m), dtype=np.int64),
            np.empty((1 + len(self._info_keys) + 2 if m else 0, m), dtype=np.bool_),
        )

    def _final_entries(
        self,
        ended: int,
        values: npt.NDArray[np.float64],
        counts: npt.NDArray[np.int64],
        flags: npt.NDArray[np.bool_],
    ) -> dict[str, Any]:
        """``final_obs``/``final_info`` of the ``ended`` sub-envs that the kernel just reset.

        The kernel copied their last observations out (in the order of ``_rows_out[0]``) and
        wrote the full-width final infos ``values``, ``counts``, ``flags`` (zeros where a
        sub-env did not end, as ``SyncVectorEnv`` builds them): fresh arrays, handed out here
        in Gymnasium's layout. ``final_obs`` holds row views of one fresh block: creating them
        (about 80 ns each) is most of what an episode's end costs here.
        """
        m = self.num_envs
        block = self._final_obs[:ended].copy()
        if ended == m:  # every sub-env ended (they started together): no None to scatter over
            final_obs = np.fromiter(block, dtype=object, count=m)
        else:
            final_obs = np.empty(m, dtype=object)  # None where a sub-env did not end
            if ended <= _FEW:  # plain stores; fancy indexing costs about 1 us to set up
                for k, r in enumerate(self._rows_out[0, :ended].tolist()):
                    final_obs[r] = block[k]
            else:
                rows = self._rows_out[0, :ended]
                final_obs[rows] = np.fromiter(block, dtype=object, count=ended)
        # (Indexing, not unpacking: each row view costs about 60 ns, an unpacking more.)
        final_info: dict[str, Any] = {
            "error": values[:m],
            "is_success": flags[0],
            "cycles": counts[0],
            "joint_updates": counts[1],
            "end_point": values[m:].reshape(m, 2),
        }
        if self._cyclic:
            final_info["next_joint"] = counts[2]
        for k, key in enumerate(self._mask_keys):
            final_info[key] = flags[1 + k]
        return {
            "final_obs": final_obs,
            "_final_obs": flags[-2],
            "final_info": final_info,
            "_final_info": flags[-1],
        }

    def __repr__(self) -> str:
        return (
            f"NLinkChainVectorEnv(num_envs={self.num_envs}, n_links={self._n}, "
            f"action_mode={self.action_mode!r}, schedule={self.schedule!r}, "
            f"autoreset_mode={self.autoreset_mode.value!r})"
        )
