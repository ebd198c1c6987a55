"""Compile the project's kernels into numba's on-disk cache, once, at installation.

numba compiles a kernel on its first call in a process and, with ``cache=True``, stores the
machine code beside the source (``__pycache__``), so later processes load it. On a fresh
installation nothing is stored yet: the first ``nlink-eval paper`` would spend about 17 s of a
2-core machine compiling, and the first step of the environment about as long. ``make
install`` runs this module instead, so that compiling is part of the installation, as building
a C extension would be. Two parts, each calling every kernel of its path in the types a user's
call has:

* the kernels of ``nlink-eval paper``: the quick grid (``--quick``: n = 10, 20) with 2 targets
  per cell of the distribution study, into a temporary directory (nothing is kept);
* the environment's: every env kernel through ``chain_env.warmup`` (``python -m
  chain_env.warmup`` alone after a ``pip install``), which also writes the marker that lets a
  process use them at once instead of running them interpreted while it compiles them in the
  background; then ``NLinkChain-v0`` in joints mode and in cyclic mode (both schedules),
  its native vector env in both autoreset modes, the goal env, each reset and stepped, and the
  CCD policy and the shipped learned policy acting on them, and the learned policy's solver.

The cache stays valid until a source file changes.

    python -m baselines.evaluation.precompile
"""

from __future__ import annotations

import tempfile
import time

import gymnasium as gym
import numpy as np

import chain_env  # noqa: F401  (registers the ids)
from baselines.evaluation.runner import run_paper
from baselines.learned import load_learned
from baselines.policies import CCDPolicy, ICCDPolicy
from baselines.solve import solve
from chain_env.envs.vector import NLinkChainVectorEnv
from chain_env.warmup import warm as warm_env_kernels

__all__ = ["main", "warm_envs", "warm_paper"]

# Long enough for every stage of a step to run, short enough that the warm-up costs nothing.
_STEPS = 3


def warm_paper() -> None:
    """Run the quick grid with 2 targets per cell in a temporary directory."""
    with tempfile.TemporaryDirectory(prefix="nlink-precompile-") as out:
        run_paper(out, quick=True, targets=2, progress=False)


def _step_env(env: gym.Env, policy: object | None = None) -> None:
    obs, _ = env.reset(seed=0)
    for _ in range(_STEPS):
        action = env.action_space.sample() if policy is None else policy.predict(obs)[0]
        obs, *_ = env.step(action)
    env.close()


def warm_envs() -> None:
    """Every env kernel, then every env kind stepped and the policies acting on them.

    :func:`chain_env.warmup.warm` first (every env kernel, and the marker that says the cache
    is warm); then each env kind reset and stepped, the vector env in both autoreset modes,
    and the policies.
    """
    warm_env_kernels()
    for mode, schedule in (("joints", "ccd"), ("cyclic", "ccd"), ("cyclic", "iccd")):
        kwargs = {"n_links": 5, "action_mode": mode, "schedule": schedule}
        _step_env(gym.make("NLinkChain-v0", **kwargs))
        if mode == "cyclic":
            env = gym.make("NLinkChain-v0", **kwargs)
            _step_env(env, (CCDPolicy if schedule == "ccd" else ICCDPolicy)(env))
        for autoreset in (gym.vector.AutoresetMode.NEXT_STEP, gym.vector.AutoresetMode.SAME_STEP):
            vector = NLinkChainVectorEnv(2, autoreset_mode=autoreset, max_cycles=2, **kwargs)
            vector.reset(seed=0)
            for _ in range(_STEPS):
                # float32 actions as a learner gives them, float64 as a baseline policy does.
                vector.step(vector.action_space.sample())
                vector.step(vector.action_space.sample().astype(np.float64))
            vector.close()
    _step_env(gym.make("NLinkChainGoal-v0", n_links=5))
    learned = load_learned(10.0)
    env = gym.make("NLinkChain-v0", n_links=5, action_mode="cyclic")
    _step_env(env, learned)
    learned.predict(np.zeros((2, *env.observation_space.shape), dtype=np.float32))
    solve("learned", 5, 1, 10.0, policy=learned)  # its compiled episodes (solve_batch's too)


def main() -> None:
    """Warm both parts and say how long it took."""
    start = time.perf_counter()
    warm_paper()
    paper = time.perf_counter() - start
    warm_envs()
    total = time.perf_counter() - start
    print(
        f"kernels compiled or loaded in {total:.1f} s "
        f"(nlink-eval paper {paper:.1f} s, the environments {total - paper:.1f} s)"
    )


if __name__ == "__main__":
    main()
