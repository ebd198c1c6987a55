"""``NLinkChainVectorEnv``: ``num_envs`` copies of ``NLinkChain-v0`` stepped in one batch.

``gymnasium.make_vec("NLinkChain-v0", num_envs=1024, n_links=10)`` returns this class (it is the
registered ``vector_entry_point``). Every sub-env follows the single environment's contract
(:class:`chain_env.envs.nlink_chain.NLinkChainEnv`): the same constructor kwargs and
validation, the same spaces, reward, termination, truncation, observation and info keys. The
whole batch is advanced by one compiled loop (numba, compiled on first use and cached); no
Python loop runs over the sub-envs in :meth:`step` (resets draw from each sub-env's own
generator, so they loop over the sub-envs that reset).

Equivalence with the single env, bit for bit
    Sub-env ``k`` behaves exactly like a single env reset with seed ``seed + k`` and fed the
    same actions: the same float64 operations in the same order (forward kinematics as the
    sequential sums of :func:`chain_env.kinematics.forward_kinematics`, ``cos``/``sin``/
    ``hypot``/``tanh`` from the C library, the reward from :func:`chain_env.task.compute_reward`),
    so observations, rewards, flags and infos are identical, across episode boundaries.
    ``tests/test_vector.py`` checks it against ``N`` single envs and against Gymnasium's
    ``SyncVectorEnv`` of single envs in every autoreset mode.

Cost per sub-env step
    ``"joints"`` mode moves every joint, so it needs the full forward kinematics, O(n).
    ``"cyclic"`` mode moves joint ``j`` only: the angles and positions below ``j`` are kept from
    the previous step and only links ``j .. n-1`` are recomputed (the same sums, so nothing
    drifts from the single env). That is ``n - j`` links per step: ``(n + 1) / 2`` on average
    for CCD, ``(n + 2) / 3`` for iCCD.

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
from numba import njit

from chain_env import schedules, task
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


# --- compiled kernels -----------------------------------------------------------------------
#
# They mirror the single environment's float64 arithmetic operation for operation (see the
# module docstring); the equivalence tests are what ties the two together. numba's dispatch
# cost grows with every argument, so the per-env state is packed into three row-major arrays
# (one row per sub-env, which also keeps a sub-env's state in one cache line or two):
#
#   F (float64, (num_envs, 4n + 5)): q [0, n), theta = cumsum(q) [n, 2n), joint x [2n, 3n+1),
#       joint y [3n+1, 4n+2) (p_0 .. p_n), target x, y at 4n+2, 4n+3, error at 4n+4.
#   I (int64, (num_envs, 4)): cycles, phase (cycles mod the schedule period), joint updates,
#       next joint.
#   B (bool, (num_envs, 3)): skip this step (NEXT_STEP autoreset), terminated, truncated.
#
# fp = (max_step, L, FINE_SCALE * eps, eps), ip = (max_cycles, time limit).

_CYC, _PHASE, _UPD, _NEXT = 0, 1, 2, 3
_SKIP, _TERM, _TRUNC = 0, 1, 2


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _clip(value: float, low: float, high: float) -> float:  # pragma: no cover - compiled
    if value < low:
        return low
    if value > high:
        return high
    return value


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _store_observation(
    obs: np.ndarray,
    r: int,
    n: int,
    x: float,
    y: float,
    tx: float,
    ty: float,
    total: float,
    fine: float,
    next_joint: int,
    pivot_x: float,
    pivot_y: float,
) -> float:  # pragma: no cover - compiled
    """Rows ``2n ..`` of sub-env ``r``'s observation (end ``x, y``); returns the error.

    Only scalars and ``obs`` go in: inlined helpers that take the packed state arrays cost
    reference counting in the hot loop (measured: about 40 % of the step).
    """
    base = 2 * n
    dx = tx - x
    dy = ty - y
    obs[r, base] = _clip(x / total, -1.0, 1.0)
    obs[r, base + 1] = _clip(y / total, -1.0, 1.0)
    obs[r, base + 2] = _clip(tx / total, -1.0, 1.0)
    obs[r, base + 3] = _clip(ty / total, -1.0, 1.0)
    obs[r, base + 4] = _clip(dx / total, -2.0, 2.0)
    obs[r, base + 5] = _clip(dy / total, -2.0, 2.0)
    obs[r, base + 6] = math.tanh(dx / fine)
    obs[r, base + 7] = math.tanh(dy / fine)
    if next_joint >= 0:
        ux = x - pivot_x
        uy = y - pivot_y
        wx = tx - pivot_x
        wy = ty - pivot_y
        cross = ux * wy - uy * wx
        dot = ux * wx + uy * wy
        norm = math.hypot(cross, dot)
        if norm > 0.0:
            obs[r, 3 * n + 8] = dot / norm
            obs[r, 3 * n + 9] = cross / norm
        else:
            obs[r, 3 * n + 8] = 1.0
            obs[r, 3 * n + 9] = cross
    return math.hypot(dx, dy)


@njit(cache=True, nogil=True, error_model="numpy")
def _forward_rows(
    rows: np.ndarray,
    F: np.ndarray,
    I: np.ndarray,  # noqa: E741
    lengths: np.ndarray,
    cyclic: bool,
    fp: np.ndarray,
    obs: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Full forward kinematics and observation of the sub-envs ``rows`` (after a reset).

    The sums run in :func:`chain_env.kinematics.forward_kinematics`'s order (``theta_0 = q_0``,
    ``theta_i = theta_{i-1} + q_i``; ``p_1 = step_0``, ``p_{i+1} = p_i + step_i``), as in the
    single env, so that every later incremental step continues from bit-identical values.
    """
    n = lengths.shape[0]
    for k in range(rows.shape[0]):
        r = rows[k]
        F[r, 2 * n] = 0.0
        F[r, 3 * n + 1] = 0.0
        th = 0.0
        x = 0.0
        y = 0.0
        for i in range(n):
            qi = F[r, i]
            th = qi if i == 0 else th + qi
            F[r, n + i] = th
            sx = lengths[i] * math.cos(th)
            sy = lengths[i] * math.sin(th)
            if i == 0:
                x = sx
                y = sy
            else:
                x += sx
                y += sy
            F[r, 2 * n + i + 1] = x
            F[r, 3 * n + 2 + i] = y
            obs[r, i] = math.cos(qi)
            obs[r, n + i] = math.sin(qi)
        j = I[r, _NEXT] if cyclic else -1
        if cyclic:
            for i in range(n):
                obs[r, 2 * n + 8 + i] = 1.0 if i == j else 0.0
        pivot_x = F[r, 2 * n + j] if cyclic else 0.0
        pivot_y = F[r, 3 * n + 1 + j] if cyclic else 0.0
        F[r, 4 * n + 4] = _store_observation(
            obs, r, n, x, y, F[r, 4 * n + 2], F[r, 4 * n + 3], fp[1], fp[2], j, pivot_x, pivot_y
        )


@njit(cache=True, nogil=True, error_model="numpy")
def _step_joints(
    actions: np.ndarray,
    F: np.ndarray,
    I: np.ndarray,  # noqa: E741
    B: np.ndarray,
    lengths: np.ndarray,
    fp: np.ndarray,
    ip: np.ndarray,
    obs: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """One joints-mode step of every sub-env not skipped: ``q_i += clip(a_i, -1, 1) max_step``.

    Then the full forward pass of :func:`_forward_rows` (the same sums) and the single env's
    termination and truncation rules.
    """
    n_envs, n = actions.shape
    max_step = fp[0]
    for r in range(n_envs):
        if B[r, _SKIP]:
            continue
        moved = 0
        th = 0.0
        x = 0.0
        y = 0.0
        for i in range(n):
            delta = _clip(actions[r, i], -1.0, 1.0) * max_step
            if delta != 0.0:
                F[r, i] += delta
                moved += 1
            qi = F[r, i]
            obs[r, i] = math.cos(qi)
            obs[r, n + i] = math.sin(qi)
            th = qi if i == 0 else th + qi
            sx = lengths[i] * math.cos(th)
            sy = lengths[i] * math.sin(th)
            if i == 0:
                x = sx
                y = sy
            else:
                x += sx
                y += sy
        # Joints mode needs no inner joint position, only the end point (and theta is unused).
        F[r, 3 * n] = x
        F[r, 4 * n + 1] = y
        I[r, _UPD] += moved
        c = I[r, _CYC] + 1
        I[r, _CYC] = c
        e = _store_observation(
            obs, r, n, x, y, F[r, 4 * n + 2], F[r, 4 * n + 3], fp[1], fp[2], -1, 0.0, 0.0
        )
        F[r, 4 * n + 4] = e
        done = e < fp[3]
        B[r, _TERM] = done
        B[r, _TRUNC] = (not done and c >= ip[0]) or c >= ip[1]


@njit(cache=True, nogil=True, error_model="numpy")
def _step_cyclic(
    actions: np.ndarray,
    F: np.ndarray,
    I: np.ndarray,  # noqa: E741
    B: np.ndarray,
    lengths: np.ndarray,
    table: np.ndarray,
    fp: np.ndarray,
    ip: np.ndarray,
    obs: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """One cyclic-mode step of every sub-env not skipped: only the scheduled joint moves.

    Angles and positions below the moved joint ``j`` do not change, so only links ``j .. n-1``
    are recomputed, from the stored ``theta_{j-1}`` and ``p_j`` with :func:`_forward_rows`'s
    sums: bit-identical to a full forward pass, without its cost for the links below ``j``.
    """
    n_envs = actions.shape[0]
    n = lengths.shape[0]
    period = table.shape[0]
    hot = 2 * n + 8
    max_step = fp[0]
    for r in range(n_envs):
        if B[r, _SKIP]:
            continue
        j = I[r, _NEXT]
        delta = _clip(actions[r, 0], -1.0, 1.0) * max_step
        if delta != 0.0:
            F[r, j] += delta
            I[r, _UPD] += 1
            qj = F[r, j]
            obs[r, j] = math.cos(qj)
            obs[r, n + j] = math.sin(qj)
            th = qj if j == 0 else F[r, n + j - 1] + qj
            x = F[r, 2 * n + j]
            y = F[r, 3 * n + 1 + j]
            for i in range(j, n):
                if i > j:
                    th = th + F[r, i]
                F[r, n + i] = th
                sx = lengths[i] * math.cos(th)
                sy = lengths[i] * math.sin(th)
                if i == 0:
                    x = sx
                    y = sy
                else:
                    x += sx
                    y += sy
                F[r, 2 * n + i + 1] = x
                F[r, 3 * n + 2 + i] = y
        # A wrapping phase counter instead of ``cycles % period``: an integer division per
        # step costs as much as the rest of the bookkeeping together.
        p = I[r, _PHASE] + 1
        if p == period:
            p = 0
        I[r, _PHASE] = p
        nj = table[p]
        I[r, _NEXT] = nj
        obs[r, hot + j] = 0.0
        obs[r, hot + nj] = 1.0
        c = I[r, _CYC] + 1
        I[r, _CYC] = c
        e = _store_observation(
            obs,
            r,
            n,
            F[r, 3 * n],
            F[r, 4 * n + 1],
            F[r, 4 * n + 2],
            F[r, 4 * n + 3],
            fp[1],
            fp[2],
            nj,
            F[r, 2 * n + nj],
            F[r, 3 * n + 1 + nj],
        )
        F[r, 4 * n + 4] = e
        done = e < fp[3]
        B[r, _TERM] = done
        B[r, _TRUNC] = (not done and c >= ip[0]) or c >= ip[1]


def _check_positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


class NLinkChainVectorEnv(VectorEnv):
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
        self._eps = float(proto.error_limit)
        self._fine = task.FINE_SCALE * self._eps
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
        period = n if self._schedule == "ccd" else n * (n + 1) // 2
        self._table = np.ascontiguousarray(
            schedules.joint_sequence(self._schedule, n, period), dtype=np.int64
        )
        self._time_limit = (
            np.iinfo(np.int64).max if self.max_episode_steps is None else self.max_episode_steps
        )
        self._fp = np.array([self._max_step, self._total, self._fine, self._eps], dtype=np.float64)
        self._ip = np.array([self._max_cycles, self._time_limit], dtype=np.int64)
        self._F = np.zeros((m, 4 * n + 5), dtype=np.float64)
        self._I = np.zeros((m, 4), dtype=np.int64)
        self._I[:, _NEXT] = self._table[0]
        self._B = np.zeros((m, 3), dtype=np.bool_)
        # Named views into the packed state (see the kernels' comment).
        self._q = self._F[:, :n]
        self._target = self._F[:, 4 * n + 2 : 4 * n + 4]
        self._error = self._F[:, 4 * n + 4]
        self._end_x = self._F[:, 3 * n]
        self._end_y = self._F[:, 4 * n + 1]
        self._obs = np.zeros((m, self.single_observation_space.shape[0]), dtype=np.float32)
        self._all_true = np.ones(m, dtype=np.bool_)
        self._rngs: list[np.random.Generator | None] = [None] * m
        self._sampler: TargetSampler | None = None
        self._has_reset = False

    # --- read-only properties (the single env's, batched) ------------------------------------

    @property
    def n_links(self) -> int:
        """Number of links (and joints) ``n``."""
        return self._n

    @property
    def link_lengths(self) -> FloatArray:
        """Link lengths, shape ``(n,)`` (a copy)."""
        return self._lengths.copy()

    @property
    def total_length(self) -> float:
        """Sum of the link lengths ``L``."""
        return self._total

    @property
    def max_step(self) -> float:
        """Largest joint change per step [rad]."""
        return self._max_step

    @property
    def error_limit(self) -> float:
        """Success threshold on the error (strict)."""
        return self._eps

    @property
    def max_cycles(self) -> int:
        """Steps after which an unfinished episode is truncated."""
        return self._max_cycles

    @property
    def action_mode(self) -> str:
        """``"joints"`` or ``"cyclic"``."""
        return self._action_mode

    @property
    def schedule(self) -> str:
        """Joint schedule of cyclic mode, ``"ccd"`` or ``"iccd"``."""
        return self._schedule

    @property
    def reward_type(self) -> str:
        """Reward function (:func:`chain_env.task.compute_reward`)."""
        return self._reward_type

    @property
    def q(self) -> FloatArray:
        """Joint angles (unwrapped) [rad], shape ``(num_envs, n)`` (a copy)."""
        return self._q.copy()

    @property
    def target(self) -> FloatArray:
        """Targets, shape ``(num_envs, 2)`` (a copy)."""
        return self._target.copy()

    @property
    def end_point(self) -> FloatArray:
        """End points ``p_n``, shape ``(num_envs, 2)`` (a copy)."""
        return np.stack((self._end_x, self._end_y), axis=-1)

    @property
    def error(self) -> FloatArray:
        """Errors ``|p_n - t|``, shape ``(num_envs,)`` (a copy)."""
        return self._error.copy()

    @property
    def cycles(self) -> npt.NDArray[np.int64]:
        """Steps since each sub-env's reset, shape ``(num_envs,)`` (a copy)."""
        return self._I[:, _CYC].copy()

    @property
    def joint_updates(self) -> npt.NDArray[np.int64]:
        """Joint changes since each sub-env's reset, shape ``(num_envs,)`` (a copy)."""
        return self._I[:, _UPD].copy()

    @property
    def next_joint(self) -> npt.NDArray[np.int64] | None:
        """The joint each sub-env's next step moves (cyclic mode), else ``None``."""
        return self._I[:, _NEXT].copy() if self._cyclic else None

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
        self._reset_rows(rows, seeds, targets, angles)
        self._B[rows] = False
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
        next_step = self.autoreset_mode == AutoresetMode.NEXT_STEP
        flags = self._B
        restart = np.flatnonzero(flags[:, _SKIP]) if next_step else None
        if self._cyclic:
            _step_cyclic(
                a,
                self._F,
                self._I,
                flags,
                self._lengths,
                self._table,
                self._fp,
                self._ip,
                self._obs,
            )
        else:
            _step_joints(a, self._F, self._I, flags, self._lengths, self._fp, self._ip, self._obs)
        rewards = task.compute_reward(self._error, self._total, self._eps, self._reward_type)
        terminated = flags[:, _TERM].copy()
        truncated = flags[:, _TRUNC].copy()
        done = terminated | truncated
        if restart is not None and restart.size:
            self._reset_rows(restart, None, None, None)
            rewards[restart] = 0.0
            terminated[restart] = False
            truncated[restart] = False
            done[restart] = False
        final: dict[str, Any] = {}
        if self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            ended = np.flatnonzero(done)
            final = self._final_entries(ended)
            self._reset_rows(ended, None, None, None)
        if next_step:
            flags[:, _SKIP] = done
        info = self._info(None)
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
        positions = forward_kinematics(self._q, self._lengths)
        return tuple(
            render_frame(positions[k], self._target[k], self._eps, reach)
            for k in range(self.num_envs)
        )

    # --- internals -----------------------------------------------------------------------------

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
                self._target[k] = targets[i]
            elif self._fixed_target is None:
                self._target[k] = task.sample_targets(rng, self._lengths)
            else:
                self._target[k] = self._fixed_target
            if angles is not None:
                self._q[k] = angles[i]
            elif self._random_start:
                self._q[k] = task.sample_angles(rng, self._n)
            else:
                self._q[k] = 0.0
            if self._sampler is not None and targets is None:
                end = forward_kinematics(self._q[k], self._lengths)[-1]
                drawn = self._sampler(rng, end, self._lengths.copy())
                if drawn is not None:
                    self._target[k] = task.check_reachable(
                        drawn, self._lengths, name="sampled target"
                    )
        self._I[rows] = 0
        self._I[rows, _NEXT] = self._table[0]
        _forward_rows(
            np.ascontiguousarray(rows, dtype=np.int64),
            self._F,
            self._I,
            self._lengths,
            self._cyclic,
            self._fp,
            self._obs,
        )

    def _validate_actions(self, actions: Any) -> FloatArray:
        shape = self.action_space.shape
        try:
            arr = np.asarray(actions)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"actions must be an array of shape {shape}, got {actions!r}") from exc
        if arr.dtype.kind not in "iuf":
            raise ValueError(f"actions must be real numbers, got dtype {arr.dtype}")
        if arr.shape != shape:
            raise ValueError(f"actions must have shape {shape}, got shape {arr.shape}")
        a = np.ascontiguousarray(arr, dtype=np.float64)
        finite = np.isfinite(a)
        if not finite.all():
            bad = np.flatnonzero(~finite.all(axis=1))
            raise ValueError(
                f"actions must be finite; sub-env(s) {bad.tolist()[:10]} got {a[bad[:10]].tolist()}"
            )
        return a

    def _info(self, mask: npt.NDArray[np.bool_] | None) -> dict[str, Any]:
        """Gymnasium's dict-of-arrays info, masks ``_key`` (all ``True`` or ``mask``)."""
        error = self._error.copy()
        values: dict[str, Any] = {
            "error": error,
            "is_success": error < self._eps,
            "cycles": self._I[:, _CYC].copy(),
            "joint_updates": self._I[:, _UPD].copy(),
            "end_point": np.stack((self._end_x, self._end_y), axis=-1),
        }
        if self._cyclic:
            values["next_joint"] = self._I[:, _NEXT].copy()
        present = self._all_true if mask is None else mask
        info: dict[str, Any] = {}
        for key, value in values.items():
            info[key] = value
            info[f"_{key}"] = present.copy()
        return info

    def _final_entries(self, ended: npt.NDArray[np.int64]) -> dict[str, Any]:
        """``final_obs``/``final_info`` of the sub-envs ``ended`` (before they are reset)."""
        mask = np.zeros(self.num_envs, dtype=np.bool_)
        mask[ended] = True
        final_obs = np.full(self.num_envs, None, dtype=object)
        for k in ended.tolist():
            final_obs[k] = self._obs[k].copy()
        final_info = self._info(mask)
        # As SyncVectorEnv builds it: zeros where a sub-env did not end.
        for key in _INFO_KEYS:
            if key in final_info:
                final_info[key][~mask] = 0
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
