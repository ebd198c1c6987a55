"""Compile every kernel of the environments into numba's cache: ``python -m chain_env.warmup``.

:func:`warm` calls each entry kernel (:class:`chain_env._switch.KernelSet`) compiled, in the
argument types the environments pass (the single env in joints mode and in cyclic mode,
both schedules, float32 and float64 actions, resets drawn and with options; the native
vector env in every autoreset mode, stepped and reset; the goal env's batched reward), then
writes the marker that tells a later process the cache is warm
(:func:`chain_env._switch.is_warm`). All of it under the cache directory's compile lock, so
that two compilers never race.

``make install`` runs it (through ``python -m baselines.evaluation.precompile``); after a
``pip install`` the one-liner is ``python -m chain_env.warmup``. Without it the first process
that steps an env starts it in the background (``--background``: lower priority, and nothing
to do if another process has filled the cache meanwhile) and runs interpreted until it has
finished (:mod:`chain_env._switch`).

    python -m chain_env.warmup [--background]
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from filelock import Timeout

from chain_env._switch import SWITCH, compile_lock, is_warm, marker_key, write_marker
from chain_env._twins import reachable
from chain_env.envs.goal import NLinkChainGoalEnv
from chain_env.envs.nlink_chain import NLinkChainEnv
from chain_env.envs.vector import NLinkChainVectorEnv

__all__ = ["main", "warm"]

_MODES = (("joints", "ccd"), ("cyclic", "ccd"), ("cyclic", "iccd"))
_N = 4  # the kernels' types do not depend on n: the smallest chain that runs every stage


def _exercise() -> None:
    """Call every entry kernel in every argument type an environment gives it."""
    for mode, schedule in _MODES:
        kwargs = {"n_links": _N, "action_mode": mode, "schedule": schedule, "max_cycles": 2}
        env = NLinkChainEnv(**kwargs)
        env.reset(seed=0)
        env.reset(options={"q": np.zeros(_N), "target": (1.0, 1.0)})
        for dtype in (np.float32, np.float64):
            env.step(np.zeros(env.action_space.shape, dtype=dtype))
        for autoreset in gym.vector.AutoresetMode:
            vector = NLinkChainVectorEnv(2, autoreset_mode=autoreset, **kwargs)
            vector.reset(seed=0)
            vector.reset(options={"q": np.zeros(_N)})
            for _ in range(3):  # past max_cycles: the autoresets run
                for dtype in (np.float32, np.float64):
                    vector.step(np.ones(vector.action_space.shape, dtype=dtype))
            vector.close()
    goal = NLinkChainGoalEnv(n_links=_N)
    goal.reset(seed=0)
    goal.step(goal.action_space.sample())


def _forget() -> None:
    """Empty numba's index of every env kernel, so that each compiles from today's sources.

    numba keys a kernel's cache by its own file only: after an edit of ``_moves.py`` it would
    still load the ``step_single`` that was linked with the old moves. The marker covers every
    source, so when it does not match, every kernel compiles again.
    """
    for dispatcher in reachable(SWITCH.dispatchers()):
        dispatcher._cache.flush()


def warm(*, unless_warm: bool = False) -> float:
    """Compile (or load) every env kernel and write the marker; the seconds it took.

    Args:
        unless_warm: Do nothing if the marker says the cache is warm already (checked under
            the lock, so that a compiler that waited for another one does not start again).
    """
    start = time.perf_counter()
    SWITCH.use_compiled()
    directory = SWITCH.cache_directory()
    with compile_lock(directory):
        warm_already = is_warm(directory)
        if not (unless_warm and warm_already):
            key = marker_key()  # the sources compiled: an edit meanwhile leaves it stale
            if not warm_already:
                _forget()
            _exercise()
            write_marker(directory, key)
    return time.perf_counter() - start


def main(argv: Sequence[str] | None = None) -> int:
    """The command line: ``--background`` is the env's own call (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--background", action="store_true", help="at low priority; nothing if already warm"
    )
    args = parser.parse_args(argv)
    if args.background:
        if hasattr(os, "nice"):
            os.nice(10)  # the user's own process, interpreted meanwhile, comes first
        lock = compile_lock(SWITCH.cache_directory())
        try:
            lock.acquire(timeout=0)
        except Timeout:  # another compiler is at work: the env waits for it, not for this one
            print("chain_env.warmup: another process compiles into this cache")
            return 0
        lock.release()  # warm() takes it again (and does nothing if one got in between)
    seconds = warm(unless_warm=args.background)
    print(f"chain_env's kernels compiled or loaded in {seconds:.1f} s ({SWITCH.cache_directory()})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
