"""``SubEnvResets``: the resets of the native vector env's sub-envs, and their arguments.

Mixed into :class:`~chain_env.envs.vector.NLinkChainVectorEnv`, whose ``reset`` parses its
arguments here (seeds, ``reset_mask``, per-sub-env ``target`` and ``q``) and whose ``reset``
and ``step`` reset sub-envs through :meth:`SubEnvResets._reset_rows`: the rows that draw
everything from a known generator in one compiled call (:func:`chain_env._step.draw_rows`),
the others in Python with :mod:`chain_env.task`'s samplers (given targets or angles, a target
sampler, a generator without ``BitGenerator.ctypes``), in the single env's draw order.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
from gymnasium.utils import seeding

from chain_env import _state, _step, task
from chain_env.arrays import real_array
from chain_env.kinematics import FloatArray, forward_kinematics, validate_angles

__all__ = ["SubEnvResets", "TargetSampler"]

TargetSampler = Callable[[np.random.Generator, FloatArray, FloatArray], "npt.ArrayLike | None"]
"""``sampler(rng, end_point, link_lengths) -> target or None`` (see ``set_target_sampler``)."""


class SubEnvResets:
    """Argument parsing and sub-env resets of a batched env (see the module docstring)."""

    num_envs: int
    _n: int
    _lengths: FloatArray
    _fixed_target: FloatArray | None
    _random_start: bool
    _rngs: list[np.random.Generator | None]
    _rng_addresses: npt.NDArray[np.int64]
    _sampler: TargetSampler | None
    _state: FloatArray
    _counters: npt.NDArray[np.int64]
    _params: FloatArray
    _scratch: FloatArray
    _obs: npt.NDArray[np.float32]
    _q: FloatArray
    _target: FloatArray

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
        arr = np.asarray(real_array(value, f"reset option {name!r}", "numbers"), dtype=np.float64)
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

    def _set_rng(self, k: int, rng: np.random.Generator) -> None:
        """Give sub-env ``k`` the generator ``rng``; holding it keeps its addresses valid."""
        self._rngs[k] = rng
        self._rng_addresses[:, k] = _state.generator_addresses(rng)

    def _reset_rows(
        self,
        rows: npt.NDArray[np.int64],
        seeds: list[int | None] | None,
        targets: FloatArray | None,
        angles: FloatArray | None,
    ) -> None:
        """Reset sub-envs ``rows`` like ``NLinkChainEnv.reset`` (same RNG draws, same order).

        The rows that draw everything from a known generator are drawn and started by the
        compiled :func:`chain_env._step.draw_rows`; given targets or angles, a target sampler or
        an unknown generator take the Python path (``task``'s samplers), row by row.
        """
        for k in rows.tolist():
            seed = None if seeds is None else seeds[k]
            if seed is not None or self._rngs[k] is None:
                self._set_rng(k, seeding.np_random(seed)[0])
        if targets is None and angles is None and self._sampler is None:
            known = self._rng_addresses[_state.RNG_NEXT_DOUBLE, rows] != 0
            _step.KERNELS.draw_rows(
                self._state,
                self._counters,
                self._params,
                self._scratch,
                self._obs,
                self._rng_addresses,
                np.ascontiguousarray(rows[known], dtype=np.int64),
            )
            rows = rows[~known]
            if rows.size == 0:
                return
        for i, k in enumerate(rows.tolist()):
            rng = self._rngs[k]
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
        _step.KERNELS.reset_rows(
            self._state,
            self._counters,
            self._params,
            self._scratch,
            self._obs,
            np.ascontiguousarray(rows, dtype=np.int64),
        )
