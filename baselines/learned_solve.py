"""The learned policy as a solver: ``solve("learned")``, ``solve_path`` and ``solve_batch``.

A learned solve is an episode of the policy in ``NLinkChain-v0`` (cyclic mode, the policy's
schedule), run by one compiled kernel (:func:`solve_learned_rows`) instead of Python: it starts
the episode with the env's own compiled reset (:func:`chain_env._reset.reset_rows`, from the
start ``q`` and the target), then each cycle computes the policy's action from the env's
observation row (:mod:`baselines.learned_forward`, the forward pass of
:meth:`baselines.learned.LearnedPolicy.predict`), rounds it to float32 as ``predict`` returns it,
and moves the chain with the env's own step (:func:`chain_env._moves.advance`). So each cycle is,
bit for bit, the step ``env.step(policy.predict(obs)[0])`` of an env given the same start and
target (``tests/baselines/test_learned_solve.py`` checks it row for row), at a fraction of the
cost. A thread runs :data:`LANES` episodes side by side, as a vector env runs its sub-envs, so
that the network's products vectorise over them; :func:`solve_batch` runs the rows on every
core. Of the features, the position of the named joint is kept from cycle to cycle for the
links that did not move (:func:`baselines.learned_forward.link_prefix`: the same bits as
recomputed), so a cycle costs O(1) in ``n`` but for the pass's rebuild.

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
from baselines.learned_forward import joint_features, link_prefix, network, network_scratch
from chain_env import _state
from chain_env._moves import advance
from chain_env._reset import reset_rows
from chain_env._state import ERROR, NEXT, SCRATCH_ACTIONS, SKIP, SKIPPED, TARGET, UPDATES
from chain_env.config import ChainConfig
from chain_env.kinematics import FloatArray
from chain_env.task import observation_size

__all__ = [
    "DEPENDENCIES",
    "DEPENDENCIES_SHA256",
    "LANES",
    "LearnedRows",
    "dependencies_digest",
    "policy_for",
    "solve_learned",
]

IntArray = npt.NDArray[np.int64]

LANES = 8
"""Episodes a thread runs side by side (the network's products vectorise over them)."""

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
DEPENDENCIES_SHA256 = "1da63a347b0f7636"


@numba.njit(cache=True, nogil=True)
def _start_lane(
    lane: int,
    row: int,
    starts: FloatArray,
    targets: FloatArray,
    params: FloatArray,
    state: FloatArray,
    counters: IntArray,
    scratch: FloatArray,
    obs: npt.NDArray[np.float32],
    column: IntArray,
) -> None:  # pragma: no cover - compiled
    """Start row ``row``'s episode in chain ``lane`` of the state (the env's reset)."""
    n = starts.shape[1]
    for i in range(n):
        state[i, lane] = starts[row, i]
    state[7 * n + TARGET, lane] = targets[row, 0]
    state[7 * n + TARGET + 1, lane] = targets[row, 1]
    column[0] = lane
    reset_rows(state, counters, params, scratch, obs, column)


@numba.njit(cache=True, nogil=True)
def _take_row(
    lane: int,
    upcoming: int,
    stride: int,
    starts: FloatArray,
    targets: FloatArray,
    params: FloatArray,
    error_limit: float,
    q: FloatArray,
    counts: IntArray,
    state: FloatArray,
    counters: IntArray,
    scratch: FloatArray,
    obs: npt.NDArray[np.float32],
    column: IntArray,
    lane_row: IntArray,
) -> int:  # pragma: no cover - compiled
    """Start rows from ``upcoming`` on in ``lane`` until one needs a cycle; the next row.

    A row whose start is within the limit is stored at once (0 cycles); ``lane_row[lane]``
    ends as the row started, or -1 (and the lane idle) when the thread's rows are done.
    """
    rows, n = starts.shape
    lane_row[lane] = -1
    counters[SKIP, lane] = SKIPPED
    while upcoming < rows:
        r = upcoming
        upcoming += stride
        _start_lane(lane, r, starts, targets, params, state, counters, scratch, obs, column)
        if not state[7 * n + ERROR, lane] < error_limit:
            lane_row[lane] = r
            break
        for i in range(n):
            q[r, i] = state[i, lane]
        counts[0, r] = counts[1, r] = counts[2, r] = 0
        counters[SKIP, lane] = SKIPPED
    return upcoming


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

    The rows run side by side, one per chain of the state (its columns: the lanes), each
    stepped by the env's stages as a vector env steps its sub-envs (a chain's bits do not
    depend on the others); a lane whose episode ends takes the thread's next row.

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
        cap: Cycle cap per row, >= 1.
        first: This thread's first row.
        stride: The threads' count.
        q: Output ``(N, n)``: the final angles, unwrapped.
        counts: Output ``(3, N)``: cycles, position updates, joint moves.
        state: The env's state of ``lanes`` chains (:func:`chain_env._state.new_state`).
        counters: Its counters.
        scratch: Its scratch.
        obs: Its observations ``(lanes, 3 n + 10)``.
    """
    n = starts.shape[1]
    lanes = state.shape[1]
    x, y = network_scratch(sizes, lanes)
    prefix = np.zeros((4, n + 1, lanes))
    current = np.ones(lanes, dtype=np.int64)  # prefix entries 0 .. current - 1 hold
    lane_row = np.full(lanes, -1, dtype=np.int64)
    cycles = np.zeros(lanes, dtype=np.int64)
    positions = np.zeros(lanes, dtype=np.int64)
    ccd = np.zeros(lanes)
    column = np.zeros(1, dtype=np.int64)
    error_row = 7 * n + ERROR
    upcoming = first
    live = 0
    for lane in range(lanes):  # each lane takes the next row that needs a cycle
        prefix[0, 0, lane] = 1.0
        upcoming = _take_row(lane, upcoming, stride, starts, targets, params, error_limit, q,
                             counts, state, counters, scratch, obs, column, lane_row)  # fmt: skip
        live += lane_row[lane] >= 0
    while live > 0:
        for lane in range(lanes):
            if lane_row[lane] < 0:
                continue
            row = obs[lane]
            joint = counters[NEXT, lane]
            if current[lane] <= joint:
                link_prefix(row, n, current[lane] - 1, joint, prefix, lane)
                current[lane] = joint + 1
            px = prefix[2, joint, lane] / n
            py = prefix[3, joint, lane] / n
            ccd[lane] = joint_features(row, n, joint, px, py, feature_step, feature_limit, x, lane)
            network(x, y, net, sizes, relu, lane, lane + 1)  # the live lanes only
        for lane in range(lanes):
            gain = min(max(x[lane, 0], -1.0), 1.0)
            # predict's action: clipped to [-1, 1] in float64, returned as float32.
            action = min(max(ccd[lane] * (1.0 + gain), -1.0), 1.0)
            scratch[SCRATCH_ACTIONS, lane] = np.float32(action)
            if lane_row[lane] >= 0:
                joint = counters[NEXT, lane]
                positions[lane] += n - joint
                cycles[lane] += 1
                # The links above the moved joint change: their prefix entries are redone.
                current[lane] = min(current[lane], joint + 1)
        advance(state, counters, params, scratch, obs, lanes)
        for lane in range(lanes):
            r = lane_row[lane]
            if r < 0 or (not state[error_row, lane] < error_limit and cycles[lane] < cap):
                continue
            for i in range(n):
                q[r, i] = state[i, lane]
            counts[0, r] = cycles[lane]
            counts[1, r] = positions[lane]
            counts[2, r] = counters[UPDATES, lane]
            upcoming = _take_row(
                lane, upcoming, stride, starts, targets, params, error_limit, q, counts, state,
                counters, scratch, obs, column, lane_row,
            )  # fmt: skip
            if lane_row[lane] < 0:
                live -= 1
            cycles[lane] = positions[lane] = 0
            current[lane] = 1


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
         np.int64(threads), q, counts, *_state.new_state(n, LANES),
         np.zeros((LANES, size), dtype=np.float32))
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
