"""The learned policy as a solver: ``solve("learned")``, ``solve_path`` and ``solve_batch``.

A learned solve is an episode of the policy in ``NLinkChain-v0`` (cyclic mode, the policy's
schedule), run by one compiled kernel (:func:`solve_learned_rows`) instead of Python: it starts
the episode with the env's own compiled reset (:func:`chain_env._reset.reset_rows`, from the
start ``q`` and the target), then each cycle computes the policy's action from the env's
observation row (:func:`baselines.learned_forward.forward_row`, the forward pass of
:meth:`baselines.learned.LearnedPolicy.predict`), rounds it to float32 as ``predict`` returns it,
and moves the chain with the env's own step (:func:`chain_env._moves.advance`). So each cycle is,
bit for bit, the step ``env.step(policy.predict(obs)[0])`` of an env given the same start and
target (``tests/baselines/test_learned_solve.py`` checks it row for row), at a fraction of the
cost, and :func:`solve_batch` runs the rows on every core.

The solve's semantics are :func:`baselines.solve.solve`'s (``docs/semantics.md``): the error is
checked before the first cycle (a start within the limit takes 0 cycles, where an env episode
would take one step), a cycle is one env step, the cap is ``10000 n`` cycles, and
``final_error`` is recomputed from the returned ``q``. ``joint_updates`` counts the cycles,
``position_updates`` the paper's cost model ``sum (n - j)``, and ``extra["joint_moves"]`` the
cycles whose joint moved (the env's ``joint_updates``), as for CCD.

The policy is the shipped one for the max step (:func:`baselines.learned.load_learned`), or
one given as a :class:`~baselines.learned.LearnedPolicy` or an exported directory; a step it
does not support is refused naming the steps it does, and so are settings its features are not
made for (other than unit links, another error limit than its own).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import NamedTuple

import numba
import numpy as np
import numpy.typing as npt

from baselines.cores import run_threads
from baselines.kernels import end_errors
from baselines.learned import LearnedPolicy, UnsupportedSettingsError, load_learned
from baselines.learned_forward import forward_row
from chain_env import _state
from chain_env._moves import advance
from chain_env._reset import reset_rows
from chain_env._state import ERROR, NEXT, SCRATCH_ACTIONS, TARGET, UPDATES
from chain_env.config import ChainConfig
from chain_env.kinematics import FloatArray
from chain_env.task import observation_size

__all__ = [
    "DEPENDENCIES",
    "DEPENDENCIES_SHA256",
    "LearnedRows",
    "dependencies_digest",
    "policy_for",
    "solve_learned",
]

IntArray = npt.NDArray[np.int64]

# numba keys the cached machine code of solve_learned_rows by this file's text alone, not by
# the functions it compiles in (the env's stages, the forward pass): the digest of their files
# keeps the key honest (tests/baselines/test_learned_solve.py fails until it is updated).
DEPENDENCIES = (
    "chain_env/_libm.py",
    "chain_env/_moves.py",
    "chain_env/_observe.py",
    "chain_env/_reset.py",
    "chain_env/_state.py",
    "chain_env/observation.py",
    "baselines/learned_forward.py",
)
DEPENDENCIES_SHA256 = "56f24b37163f327c"


@numba.njit(cache=True, nogil=True)
def solve_learned_rows(
    starts: FloatArray,
    targets: FloatArray,
    params: FloatArray,
    net: FloatArray,
    sizes: IntArray,
    relu: bool,
    feature_step: float,
    feature_limit: float,
    error_limit: float,
    cap: int,
    first: int,
    stride: int,
    q: FloatArray,
    counts: IntArray,
    state: FloatArray,
    counters: IntArray,
    scratch: FloatArray,
    obs: npt.NDArray[np.float32],
) -> None:  # pragma: no cover - compiled
    """The policy's episodes of rows ``first, first + stride, ...`` (one thread's share).

    Args:
        starts: Start angles ``(N, n)``.
        targets: Targets ``(N, 2)``.
        params: The env's constants (:func:`chain_env._state.new_params`), cyclic mode.
        net: The flat network (:mod:`baselines.learned_forward`).
        sizes: Its layer widths.
        relu: ReLU hidden layers (else tanh).
        feature_step: The max step the features are scaled by [rad] (``predict``'s).
        feature_limit: The error limit the features are scaled by (the policy's).
        error_limit: Reached means error ``< error_limit``.
        cap: Cycle cap per row.
        first: This thread's first row.
        stride: The threads' count.
        q: Output ``(N, n)``: the final angles, unwrapped.
        counts: Output ``(3, N)``: cycles, position updates, joint moves.
        state: The env's state of one chain (:func:`chain_env._state.new_state`), scratch.
        counters: Its counters, scratch.
        scratch: Its scratch.
        obs: Its observation ``(1, 3 n + 10)``, scratch.
    """
    rows, n = starts.shape
    column = np.zeros(1, dtype=np.int64)
    width = 0
    for k in range(sizes.shape[0]):
        width = max(width, sizes[k])
    x = np.empty(width)
    y = np.empty(width)
    error_row = 7 * n + ERROR
    for r in range(first, rows, stride):
        for i in range(n):
            state[i, 0] = starts[r, i]
        state[7 * n + TARGET, 0] = targets[r, 0]
        state[7 * n + TARGET + 1, 0] = targets[r, 1]
        reset_rows(state, counters, params, scratch, obs, column)
        cycles = 0
        positions = 0
        while not state[error_row, 0] < error_limit and cycles < cap:
            joint = counters[NEXT, 0]
            mean = forward_row(obs[0], net, sizes, relu, feature_step, feature_limit, n, x, y)
            # predict's action: clipped to [-1, 1] in float64, returned as float32.
            scratch[SCRATCH_ACTIONS, 0] = np.float32(min(max(mean, -1.0), 1.0))
            advance(state, counters, params, scratch, obs, 1)
            cycles += 1
            positions += n - joint
        for i in range(n):
            q[r, i] = state[i, 0]
        counts[0, r] = cycles
        counts[1, r] = positions
        counts[2, r] = counters[UPDATES, 0]


class LearnedRows(NamedTuple):
    """The raw outcome of :func:`solve_learned` (rows in the order of the targets)."""

    q: FloatArray
    """Final angles ``(N, n)``, wrapped into ``(-pi, pi]``."""
    final_error: FloatArray
    """``|p_n(q) - t|`` of each row, from the returned ``q``."""
    cycles: IntArray
    position_updates: IntArray
    joint_moves: IntArray
    time_s: float
    """Wall time of the compiled call (not the policy's loading or the input checks)."""


# Loaded policies: (directory or None, max step) -> (the files' stamps, the policy).
_POLICIES: dict[tuple[str | None, float], tuple[tuple[int, ...], LearnedPolicy]] = {}


def _stamps(folder: Path) -> tuple[int, ...]:
    from baselines.learned import SETTINGS_FILE, WEIGHTS_FILE

    stamps = []
    for name in (SETTINGS_FILE, WEIGHTS_FILE):
        try:
            info = (folder / name).stat()
        except OSError:
            return ()
        stamps.extend((info.st_mtime_ns, info.st_size))
    return tuple(stamps)


def policy_for(
    policy: LearnedPolicy | str | Path | None, n_links: int, max_step_deg: float
) -> LearnedPolicy:
    """The policy a learned solve uses, checked for ``n_links`` and ``max_step_deg``.

    Args:
        policy: ``None`` (the shipped policy for ``max_step_deg``), an exported policy
            directory (:func:`baselines.learned.save_learned`), or a loaded policy.
        n_links: The chain's links.
        max_step_deg: The solve's max step [deg].

    Raises:
        UnsupportedSettingsError: A ``ValueError`` naming the setting the policy does not
            support and what it supports (e.g. the max steps it acts at).
        ValueError: If the policy's files are missing or malformed.
        TypeError: If ``policy`` is none of the above.
    """
    if isinstance(policy, LearnedPolicy):
        policy.check(n_links, max_step_deg)
        return policy
    if policy is not None and not isinstance(policy, (str, Path)):
        raise TypeError(
            "policy must be None, a LearnedPolicy or a policy directory, "
            f"got {type(policy).__name__}"
        )
    from baselines.learned import LEARNED_DIR

    folder = LEARNED_DIR if policy is None else Path(policy)
    key = (None if policy is None else str(folder.resolve()), float(max_step_deg))
    stamps = _stamps(folder)
    found = _POLICIES.get(key)
    if found is None or found[0] != stamps or not stamps:
        found = (stamps, load_learned(max_step_deg, folder))
        _POLICIES[key] = found
    loaded = found[1]
    loaded.check(n_links, max_step_deg)
    return loaded


def _check_chain(policy: LearnedPolicy, lengths: FloatArray, error_limit: float) -> None:
    """Refuse a chain the policy's features are not scaled for."""
    if not np.all(lengths == 1.0):
        raise UnsupportedSettingsError(
            "the learned policy's features assume unit links (link_lengths None or 1), got "
            f"lengths {np.unique(lengths)[:4].tolist()}"
        )
    if not math.isclose(error_limit, policy.settings.error_limit):
        raise UnsupportedSettingsError(
            f"the learned policy is scaled for error_limit {policy.settings.error_limit!r}, "
            f"got {error_limit!r}"
        )


def solve_learned(
    policy: LearnedPolicy,
    lengths: FloatArray,
    starts: FloatArray,
    targets: FloatArray,
    error_limit: float,
    cap: int,
    threads: int = 1,
) -> LearnedRows:
    """The policy's episodes from ``starts`` ``(N, n)`` to ``targets`` ``(N, 2)``, validated.

    Raises:
        UnsupportedSettingsError: If the chain is not one the policy is made for
            (:func:`policy_for` checks ``n`` and the max step).
    """
    _check_chain(policy, lengths, error_limit)
    rows, n = starts.shape
    config = ChainConfig(
        n_links=n,
        max_step_deg=policy.max_step_deg,
        error_limit=error_limit,
        action_mode="cyclic",
        schedule=policy.settings.schedule,
    )
    params = _state.new_params(config)
    net, sizes, relu = policy.network
    q = np.empty((rows, n))
    counts = np.zeros((3, rows), dtype=np.int64)
    threads = max(1, min(threads, rows))
    step = math.radians(policy.max_step_deg)
    size = observation_size(n, cyclic=True)
    calls = [
        (np.ascontiguousarray(starts), np.ascontiguousarray(targets), params, net, sizes, relu,
         step, policy.settings.error_limit, error_limit, np.int64(cap), np.int64(s),
         np.int64(threads), q, counts, *_state.new_state(n, 1),
         np.zeros((1, size), dtype=np.float32))
        for s in range(threads)
    ]  # fmt: skip
    _ensure_compiled()
    clock = time.perf_counter()
    run_threads(solve_learned_rows, calls)
    elapsed = time.perf_counter() - clock
    final_error = end_errors(q, lengths, targets)  # wraps q in place, as solve's
    return LearnedRows(q, final_error, counts[0], counts[1], counts[2], elapsed)


_compiled = False


def _ensure_compiled() -> None:
    # Compile (or load from numba's cache) outside the timed region, once per process: a
    # one-link chain, a one-layer network, one cycle.
    global _compiled
    if not _compiled:
        params = _state.new_params(ChainConfig(n_links=1, action_mode="cyclic"))
        solve_learned_rows(
            np.zeros((1, 1)), np.array([[0.5, 0.5]]), params, np.zeros(12),
            np.array([11, 1], dtype=np.int64), False, 0.1, 0.01, 0.01, np.int64(1), np.int64(0),
            np.int64(1), np.empty((1, 1)), np.zeros((3, 1), dtype=np.int64),
            *_state.new_state(1, 1), np.zeros((1, observation_size(1, cyclic=True)), np.float32),
        )  # fmt: skip
        _compiled = True


def dependencies_digest(root: Path | None = None) -> str:
    """The first 16 hex digits of the SHA-256 of the :data:`DEPENDENCIES` files, in order."""
    import hashlib

    base = Path(__file__).resolve().parent.parent if root is None else root
    digest = hashlib.sha256()
    for name in DEPENDENCIES:
        digest.update((base / name).read_bytes())
    return digest.hexdigest()[:16]
