"""``NLinkChain-v0``: reach a point with a planar ``n``-link chain in bounded joint increments."""

from __future__ import annotations

import math
import warnings
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium.error import ResetNeeded

from chain_env import _state, _step, task
from chain_env.arrays import real_array, short_repr
from chain_env.config import ACTION_MODES, ChainConfig
from chain_env.envs._settings import ChainSettings
from chain_env.kinematics import FloatArray, forward_kinematics, reach_limits, validate_angles
from chain_env.rendering import HumanWindow, render_frame
from chain_env.schedules import joint_at

__all__ = ["ACTION_MODES", "NLinkChainEnv"]

RESET_OPTIONS: frozenset[str] = frozenset({"target", "q"})
_F32 = np.dtype(np.float32)
_F64 = np.dtype(np.float64)

ObsType = npt.NDArray[np.float32]
ActType = npt.NDArray[np.floating]


class NLinkChainEnv(ChainSettings, gym.Env[ObsType, ActType]):
    r"""Reach a target with the end point of a planar chain of ``n`` revolute joints.

    ## Description

    The inverse-kinematics problem of Trebuna and Bobovsky (2011), "Cyclic Calculation of
    Inverse Kinematics for n-link Serial Mechanism", as a reinforcement-learning task. A planar
    chain of ``n`` links (joint ``i`` at ``p_i``, link ``i`` of length ``l_i`` from ``p_i`` to
    ``p_{i+1}``, ``p_0`` the origin) must bring its end point ``p_n`` within ``error_limit`` of a
    target ``t``. Joint angles ``q_i`` are relative to the previous link; link ``i`` points along
    ``theta_i = q_0 + ... + q_i``. Each step changes joint angles by at most ``max_step``, the
    paper's max step (1, 10 or 100 degrees in its grid). The rules are those of the project's
    ``docs/semantics.md``.

    There are two action modes. In ``"joints"`` mode every joint may move at each step (like
    panda-gym's joint control). In ``"cyclic"`` mode one step is one of the paper's cycles: only
    the joint that the schedule names moves (``schedule="ccd"``: ``n-1, n-2, ..., 0`` and again;
    ``"iccd"``: passes over a growing window of the last joints), so that CCD, iCCD and a learned
    policy act under exactly the same per-cycle limits and their cycle counts compare.

    ## Action Space

    ``Box(-1, 1, (n,), float32)`` in ``"joints"`` mode, ``Box(-1, 1, (1,), float32)`` in
    ``"cyclic"`` mode. An action is scaled by ``max_step = radians(max_step_deg)``; components
    outside ``[-1, 1]`` act as the bound. Actions are used in float64 (a float64 array keeps
    its precision).

    | Mode   | Num      | Action                                   | Min | Max | Unit           |
    |--------|----------|------------------------------------------|-----|-----|----------------|
    | joints | 0 .. n-1 | change of ``q_i``                        | -1  | 1   | max_step [rad] |
    | cyclic | 0 .. 0   | change of ``q_j``, ``j`` the next joint  | -1  | 1   | max_step [rad] |

    ## Observation Space

    A bounded ``Box`` of float32, lengths normalised by the total length ``L = sum(l_i)`` so that
    one policy input scale fits every chain. ``j`` is the joint the next step moves and ``p_j``
    its position; the last two rows are ``(1, 0)`` where ``p_n = p_j`` or ``t = p_j``. The layout
    is :func:`chain_env.task.build_observation`'s: ``2n + 8`` entries, ``3n + 10`` in cyclic mode,
    named by :class:`chain_env.observation.ObservationLayout`.
    Unit ``L``: a length divided by ``L``; unit ``1``: dimensionless.

    | Index        | Observation                                   | Min | Max | Unit | Modes  |
    |--------------|-----------------------------------------------|-----|-----|------|--------|
    | 0 .. n-1     | ``cos q_i``                                   | -1  | 1   | 1    | both   |
    | n .. 2n-1    | ``sin q_i``                                   | -1  | 1   | 1    | both   |
    | 2n .. 2n+1   | end point ``p_n / L`` (x, y)                  | -1  | 1   | L    | both   |
    | 2n+2 .. 2n+3 | target ``t / L`` (x, y)                       | -1  | 1   | L    | both   |
    | 2n+4 .. 2n+5 | offset ``(t - p_n) / L`` (x, y)               | -2  | 2   | L    | both   |
    | 2n+6 .. 2n+7 | fine offset ``tanh((t - p_n) / (10 eps))``    | -1  | 1   | 1    | both   |
    | 2n+8 .. 3n+7 | one-hot of the next joint ``j``               | 0   | 1   | 1    | cyclic |
    | 3n+8 .. 3n+9 | cos, sin of the angle ``p_n - p_j -> t - p_j`` | -1  | 1   | 1    | cyclic |

    The fine offset resolves the last hundredths before the error limit, which ``/ L`` would
    flatten for long chains; the last two cyclic rows are the CCD update direction itself.

    ## Rewards

    With ``e = |p_n - t|`` after the step, ``eps = error_limit`` and ``L`` the total length
    (:func:`chain_env.task.compute_reward`):

    - ``"log"`` (default): ``1`` if ``e < eps``, else ``-log(1 + e / eps) / log(1 + 2 L / eps)``,
      in ``[-1, 0)``. Dense and scale-free: every halving of the error pays about the same, so
      the last few hundredths before the limit still carry signal, where ``-e / L`` is flat; the
      negative step reward and the success bonus both reward finishing in few cycles.
    - ``"dense"``: ``1`` if ``e < eps``, else ``-e / L``.
    - ``"sparse"``: ``0`` if ``e < eps``, else ``-1`` (for HER-style training).

    ## Starting State

    ``start="straight"``: ``q = 0``, the chain along ``+x`` with its end at ``(L, 0)`` (the
    paper's start). ``start="random"``: every ``q_i`` uniform in ``[-pi, pi)``. The target is
    the fixed ``target`` or, for ``"random"``, uniform in area over the reachable annulus
    ``max(0, 2 max(l) - L) <= |t| <= L``. At reset the RNG draws the target first (only if it is
    random and not given in ``options``), then ``q`` (only if the start is random and not given).
    ``reset(options={"target": (x, y), "q": angles})`` sets either one for that episode, so that
    every method can be run on identical episodes.

    ## Episode End

    - Termination: ``e < error_limit`` (strict), the target is reached.
    - Truncation: ``cycles >= max_cycles`` (default ``10000 n``, the paper's cycle cap) without
      termination. The environment truncates itself; the registration adds no ``TimeLimit``.

    Stepping after the end warns once per episode (the state simply continues); stepping before
    the first ``reset`` raises :class:`gymnasium.error.ResetNeeded`, wrapped or not.

    ## Info

    ``error`` (float, ``e``), ``is_success`` (bool, ``e < eps``), ``cycles`` (int, steps since
    reset), ``joint_updates`` (int, joints moved so far: ``n`` per full joints-mode step, 1 per
    non-zero cyclic step), ``end_point`` (new float64 array ``(2,)``) and, in cyclic mode,
    ``next_joint`` (int, the joint the next step moves). ``reset`` returns the same keys.

    ## Arguments

    | Parameter      | Type          | Default      | Description                             |
    |----------------|---------------|--------------|-----------------------------------------|
    | `config`       | ChainConfig   | `None`       | all the settings below as one object    |
    | `n_links`      | int           | `10`         | number of links (and joints), 1-100 000 |
    | `link_lengths` | float, seq    | `None`       | one or `n`, each 1e-9-1e9; `None`: 1    |
    | `max_step_deg` | float         | `10.0`       | max joint change per step [deg], <= 360 |
    | `error_limit`  | float         | `0.01`       | success radius ``eps``, >= 1e-12 L      |
    | `max_cycles`   | int or None   | `None`       | truncation, <= 1e12; `None`: `10000 n`  |
    | `target`       | str or (x, y) | `"random"`   | `"point1"` to `"point3"`, `"random"`    |
    | `start`        | str           | `"straight"` | `"straight"` (q = 0) or `"random"`      |
    | `action_mode`  | str           | `"joints"`   | `"joints"` or `"cyclic"`                |
    | `schedule`     | str           | `"ccd"`      | cyclic joint order, `"ccd"` or `"iccd"` |
    | `reward_type`  | str           | `"log"`      | `"log"`, `"dense"` or `"sparse"`        |
    | `render_mode`  | str or None   | `None`       | `"rgb_array"` or `"human"`              |

    ``target`` is one of the paper's points (for unit links ``(n/2, n/2)``, ``(0, n/2)``,
    ``(-n/2, n/2)``; ``n`` replaced by ``L`` otherwise), a fixed reachable ``(x, y)``, or
    ``"random"`` (a new one at every reset). ``"rgb_array"`` renders a headless uint8
    ``512 x 512 x 3`` frame, ``"human"`` shows it in a matplotlib window. ``max_step_deg`` above
    180, ``error_limit >= L`` and a ``schedule`` other than ``"ccd"`` in joints mode are legal but
    warn.

    The settings from ``n_links`` to ``reward_type`` are the fields of
    :class:`chain_env.config.ChainConfig`, which validates them; given beside ``config``, they
    replace its values. Every invalid argument raises ``ValueError`` naming the bad value.

    ## Version History

    - v0: initial version (0.1.0). Since 0.2.0, within v0: settings through
      :class:`~chain_env.config.ChainConfig` and bounded to what float64 / int64 carry
      (``docs/decisions.md``, "Numeric bounds"); the ``"log"`` reward's ``log1p`` is the
      project's own (``chain_env._libm``, within 1 ulp of the C library's; last-bit
      differences from 0.1.0); the suite ids of
      :mod:`chain_env.registration`; ``NLinkChainGoal-v0`` episodes of 50 steps by default.

    ## Example

    >>> import gymnasium as gym
    >>> import numpy as np
    >>> import chain_env
    >>> env = gym.make("NLinkChain-v0", n_links=3, target="point2", action_mode="cyclic")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, round(info["error"], 4), info["next_joint"]
    ((19,), 3.3541, 2)
    >>> obs, reward, terminated, truncated, info = env.step(np.array([1.0], dtype=np.float32))
    >>> round(info["error"], 4), info["cycles"], info["joint_updates"], info["next_joint"]
    (3.2662, 1, 1, 1)
    >>> env = gym.make("NLinkChain-v0", n_links=5)
    >>> obs, info = env.reset(seed=42)
    >>> env.unwrapped.target.round(4).tolist()
    [4.0783, -1.6481]
    """

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "render_fps": 30}  # noqa: RUF012

    def __init__(
        self,
        config: ChainConfig | None = None,
        *,
        render_mode: str | None = None,
        **settings: Any,
    ) -> None:
        """Build the environment from a :class:`~chain_env.config.ChainConfig` and/or settings.

        Args:
            config: The settings as one object; ``None`` for the defaults.
            render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
            **settings: :class:`~chain_env.config.ChainConfig` fields (the Arguments table),
                replacing those of ``config``.

        Raises:
            TypeError: On an unknown setting, in Python's words ("__init__() got an unexpected
                keyword argument 'frameskip'"; also a ValueError,
                :class:`~chain_env.config.UnknownSettingError`).
            ValueError: On an invalid value (named in the message).
        """
        config = ChainConfig.from_settings(config, **self._default_settings(config, settings))
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        self.render_mode = render_mode
        self._adopt(config)
        n = config.n_links
        self._action_shape = (1,) if self._cyclic else (n,)
        # Rows of the kernels' state (chain_env._state), which holds this env as its one column.
        self._end = slice(7 * n + _state.END, 7 * n + _state.END + 2)
        self._target_slice = slice(7 * n + _state.TARGET, 7 * n + _state.TARGET + 2)

        self.action_space, self.observation_space = self._single_spaces()

        self._params = _state.new_params(config)
        self._state, self._counters, self._scratch = _state.new_state(n, 1)
        self._obs = np.zeros((1, self._layout.size), dtype=np.float32)
        self._obs_row = self._obs[0]  # the kernels update it; step() returns a copy
        self._column0 = np.zeros(1, dtype=np.int64)  # reset_rows() of column 0: this env
        self._ready = False  # no step before the first reset
        self._ended = False  # the episode has terminated or been truncated
        self._warned_after_end = False
        self._cycles = 0
        self._joint_updates = 0
        self._next_joint = -1
        self._error = math.nan
        self._window: HumanWindow | None = None

    @staticmethod
    def _default_settings(config: ChainConfig | None, settings: dict[str, Any]) -> dict[str, Any]:
        """The settings to apply over ``config`` (a subclass may change a default here)."""
        return settings

    # ------------------------------------------------------------------ Gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsType, dict[str, Any]]:
        """Start an episode.

        Args:
            seed: Seeds the environment's RNG (``None`` continues it).
            options: ``{"target": (x, y)}`` and/or ``{"q": angles}`` to fix this episode's
                target (inside the reachable annulus) and start angles ``(n,)`` [rad].

        Returns:
            ``(observation, info)``.

        Raises:
            ValueError: On an unknown option key or an invalid target or ``q``; the env is then
                left as it was (options are checked before anything changes).
        """
        target_option, q_option = self._check_options(options)
        super().reset(seed=seed)
        n = self._n
        if target_option is not None:
            target = target_option
        elif self._fixed_target is None:
            target = task.sample_targets(self.np_random, self._lengths)
        else:
            target = self._fixed_target
        if q_option is not None:
            q = q_option
        elif self._random_start:
            q = task.sample_angles(self.np_random, n)
        else:
            q = np.zeros(n)
        state = self._state
        state[:n, 0] = q
        state[self._target_slice, 0] = target
        self._cycles = 0
        self._joint_updates = 0
        self._next_joint = joint_at(self._config.schedule, 0, n) if self._cyclic else -1
        _step.KERNELS.reset_rows(
            state, self._counters, self._params, self._scratch, self._obs, self._column0
        )
        self._error = float(state[7 * n + _state.ERROR, 0])
        obs = self._obs_row.copy()
        self._ready = True
        self._ended = False
        self._warned_after_end = False
        if self.render_mode == "human":
            self.render()
        return obs, self._info(self._error < self._error_limit)

    def step(self, action: ActType) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        """Move the joints by ``clip(action, -1, 1) * max_step`` and observe.

        Args:
            action: Shape ``(n,)`` (joints mode) or ``(1,)`` (cyclic mode), real numbers; a list
                of the right shape is accepted. Never modified.

        Returns:
            ``(observation, reward, terminated, truncated, info)``.

        Raises:
            ValueError: On a NaN or inf component, a wrong shape or a non-real dtype; the state
                is left untouched.
            gymnasium.error.ResetNeeded: Before the first :meth:`reset`.
        """
        if not self._ready:
            raise ResetNeeded("NLinkChainEnv: call reset() before step()")
        if self._ended and not self._warned_after_end:
            self._warned_after_end = True
            warnings.warn(
                "step() called after the episode ended (terminated or truncated); the chain "
                "keeps moving, but call reset() to start a new episode",
                stacklevel=2,
            )
        # Fast path: a float32/float64 ndarray goes straight to the kernel.
        if type(action) is not np.ndarray or (
            action.dtype is not _F32 and action.dtype is not _F64
        ):
            action = self._coerce_action(action)
        if action.shape != self._action_shape:
            raise ValueError(
                f"action must have shape {self._action_shape}, got shape {action.shape}"
            )
        updates, error, upcoming, reward = _step.KERNELS.step_single(
            self._state, self._counters, self._params, self._scratch, action, self._obs
        )
        if updates < 0:
            raise ValueError(f"action must be finite, got {np.asarray(action).tolist()}")
        obs = self._obs_row.copy()
        cycles = self._cycles + 1
        self._cycles = cycles
        self._joint_updates = updates
        if self._cyclic:
            self._next_joint = upcoming
        self._error = error
        terminated = error < self._error_limit
        truncated = not terminated and cycles >= self._max_cycles
        self._ended = terminated or truncated
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, self._info(terminated)

    def render(self) -> npt.NDArray[np.uint8] | None:
        """The current frame (``"rgb_array"``), or show it in the window (``"human"``).

        Returns:
            ``(512, 512, 3)`` uint8 in ``"rgb_array"`` mode, else ``None``.

        Raises:
            gymnasium.error.ResetNeeded: Before the first :meth:`reset`.
        """
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render mode; pass render_mode='rgb_array' or "
                "'human' to the constructor (or gymnasium.make)"
            )
            return None
        self._require_reset()
        frame = render_frame(
            forward_kinematics(self._state[: self._n, 0], self._lengths),
            self._state[self._target_slice, 0],
            self._error_limit,
            reach=reach_limits(self._lengths),
        )
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            self._window = HumanWindow(fps=self.metadata["render_fps"])
        self._window.show(frame)
        return None

    def close(self) -> None:
        """Close the render window, if any; safe to call more than once."""
        if self._window is not None:
            self._window.close()
            self._window = None

    def __getstate__(self) -> dict[str, Any]:
        # A matplotlib window cannot be pickled; a copy opens its own on its first frame.
        state = self.__dict__.copy()
        state["_window"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._obs_row = self._obs[0]  # pickle copies views: bind it to the kernels' array again

    # ------------------------------------------------------------------ read-only state

    @property
    def q(self) -> FloatArray:
        """Joint angles [rad], unwrapped, shape ``(n,)`` float64 (a copy)."""
        self._require_reset()
        return self._state[: self._n, 0].copy()

    @property
    def target(self) -> FloatArray:
        """This episode's target, shape ``(2,)`` (a copy)."""
        self._require_reset()
        return self._state[self._target_slice, 0].copy()

    @property
    def end_point(self) -> FloatArray:
        """End point ``p_n``, shape ``(2,)`` (a copy)."""
        self._require_reset()
        return self._state[self._end, 0].copy()

    @property
    def error(self) -> float:
        """``|p_n - t|`` now."""
        self._require_reset()
        return self._error

    @property
    def cycles(self) -> int:
        """Steps since the last reset."""
        self._require_reset()
        return self._cycles

    @property
    def joint_updates(self) -> int:
        """Joints moved (by a non-zero change) since the last reset."""
        self._require_reset()
        return self._joint_updates

    @property
    def next_joint(self) -> int | None:
        """The joint the next step moves in cyclic mode; ``None`` in joints mode."""
        self._require_reset()
        return self._next_joint if self._cyclic else None

    # ------------------------------------------------------------------ helpers

    def _require_reset(self) -> None:
        if not self._ready:
            raise ResetNeeded("NLinkChainEnv: call reset() first")

    def _check_options(self, options: Any) -> tuple[FloatArray | None, FloatArray | None]:
        """Validated ``(target, q)`` from the reset options (``None`` where not given)."""
        if options is None:
            return None, None
        if not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None, got {options!r}")
        unknown = set(options) - RESET_OPTIONS
        if unknown:
            raise ValueError(
                f"unknown reset option(s) {sorted(map(repr, unknown))}; allowed: "
                f"{sorted(RESET_OPTIONS)}"
            )
        target = None
        if "target" in options:
            target = task.check_reachable(options["target"], self._lengths, "options['target']")
        q = None
        if "q" in options:
            q = validate_angles(options["q"], self._n, "options['q']")
        return target, q

    def _coerce_action(self, action: Any) -> npt.NDArray[np.float64] | npt.NDArray[np.float32]:
        """The slow path of :meth:`step`: any real array or nested list, else ValueError."""
        if not isinstance(action, (np.ndarray, list, tuple)):
            raise ValueError(
                f"action must be an array of shape {self._action_shape}, got "
                f"{short_repr(action)} of type {type(action).__name__}"
            )
        # The rule of every numeric input: masked entries, complex, strings, ... refused.
        array = np.asarray(real_array(action, "action"))  # a subclass as a plain view
        if array.dtype == _F32 or array.dtype == _F64:
            return array  # a list that numpy read as float64, or a subclass
        return array.astype(np.float64)  # integers, float16, byte-swapped floats

    def _info(self, reached: bool) -> dict[str, Any]:
        info: dict[str, Any] = {
            "error": self._error,
            "is_success": reached,
            "cycles": self._cycles,
            "joint_updates": self._joint_updates,
            "end_point": self._state[self._end, 0].copy(),
        }
        if self._cyclic:
            info["next_joint"] = self._next_joint
        return info
