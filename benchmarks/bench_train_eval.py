"""The evaluation of an ``nlink-train ppo`` run: CCD and iCCD by env episodes vs ``solve_batch``.

At the run's evaluation settings (``train.config.Args`` defaults: ``--n-links 100``, the run's
``eval_episodes`` episodes from ``eval_seed``, start ``eval_start``, the cap ``10000 n``), in one
run:

* ``env episodes``: the old path, :func:`baselines.evaluation.episodes.run_episodes` with
  ``CCDPolicy`` / ``ICCDPolicy`` in cyclic mode: building the env, every reset, every step
  (the policy's forward kinematics and ``atan2``, the env's compiled step) and the rows;
* ``solve_batch``: :func:`train.evaluate.solver_episodes`, what ``evaluate_policies`` runs now:
  building the env, every reset (for the targets and starts), one ``solve_batch`` call on one
  thread and the rows.

Both are timed warm (each compiled once on a small chain first). The rows of the two are then
compared column by column (``success``, ``cycles``, the targets and settings must be identical;
``final_error`` and ``joint_updates`` are reported as they differ, ``episode_return`` is
``nan`` in the batched rows: :func:`train.evaluate.solver_episodes`).

The PPO rows of a run's evaluation stay lockstep env episodes
(:func:`~baselines.evaluation.episodes.run_episodes_lockstep`); their cost is the policy's
episode length, so it is measured apart: ``--ppo-steps`` lockstep steps of an untrained PPO
(the ``Args`` network, joints mode) on the same episodes, reported per step of all episodes
together; a run's PPO rows cost about that times the steps its slowest episode takes (up to the
cap when one never reaches). ``--ppo-steps 0`` skips it, ``--no-env`` skips the old path (about
4 minutes at n = 100 on one core).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_train_eval.py
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_train_eval.py --n-links 20
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

from baselines.evaluation.episodes import run_episodes, run_episodes_lockstep
from baselines.policies import CCDPolicy, ICCDPolicy
from train.config import Args
from train.evaluate import SOLVERS, solver_episodes

FACTORIES = {"ccd": CCDPolicy, "iccd": ICCDPolicy}
SETTINGS = ("episode", "seed", "target_x", "target_y", "n_links", "max_cycles", "schedule")


def _timed(call: Callable[[], Any]) -> tuple[Any, float]:
    start = time.perf_counter()
    out = call()
    return out, time.perf_counter() - start


def _env_path(method: str, name: str, common: dict[str, Any], episodes: int, seed: int, cap: int):
    kwargs = dict(common, action_mode="cyclic", schedule=method)
    return run_episodes(FACTORIES[method], kwargs, episodes, seed, cap, name=name)


def _outcome(row: dict[str, Any]) -> str:
    return f"{row['cycles']} cycles ({'reached' if row['success'] else 'capped'})"


def _compare(batched: list[dict[str, Any]], stepped: list[dict[str, Any]]) -> str:
    pairs = list(zip(batched, stepped, strict=True))
    same = [c for c in SETTINGS if all(b[c] == s[c] for b, s in pairs)]
    if same != list(SETTINGS):
        raise SystemExit(f"the paths ran other episodes: {sorted(set(SETTINGS) - set(same))}")
    apart = [(b, s) for b, s in pairs if (b["success"], b["cycles"]) != (s["success"], s["cycles"])]
    kept = [(b, s) for b, s in pairs if (b["success"], b["cycles"]) == (s["success"], s["cycles"])]
    error = max((abs(b["final_error"] - s["final_error"]) / s["final_error"] for b, s in kept),
                default=0.0)  # fmt: skip
    updates = sum(b["joint_updates"] != s["joint_updates"] for b, s in kept)
    lines = [
        f"targets, starts, settings identical; success and cycles identical in "
        f"{len(kept)} of {len(pairs)} episodes; in those, final_error within {error:.1e} "
        f"(relative) and joint_updates identical in {len(kept) - updates}"
    ]
    lines += [
        f"episode {b['episode']}: solve_batch {_outcome(b)}, env episodes {_outcome(s)}"
        for b, s in apart
    ]
    return "\n       ".join(lines)


def _ppo_per_step(common: dict[str, Any], episodes: int, seed: int, steps: int) -> float:
    import torch
    from stable_baselines3 import PPO

    from train.policy import PPOPolicy
    from train.ppo import make_train_env

    args = Args(n_links=common["n_links"], max_step_deg=common["max_step_deg"])
    torch.set_num_threads(args.torch_threads)  # as a run pins it
    venv = make_train_env(args)
    model = PPO("MlpPolicy", venv, policy_kwargs={"net_arch": list(args.net_arch)}, device="cpu")
    kwargs = dict(common, action_mode="joints", schedule="ccd", reward_type="log")
    policy = PPOPolicy(model)
    run_episodes_lockstep(policy, kwargs, 2, seed, 2)  # warm
    rows, wall = _timed(lambda: run_episodes_lockstep(policy, kwargs, episodes, seed, steps))
    venv.close()
    return wall / max(max(row["cycles"] for row in rows), 1)


def main() -> None:
    """Print the figures (module docstring)."""
    defaults = Args()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-links", type=int, default=100)
    parser.add_argument("--max-step-deg", type=float, default=defaults.max_step_deg)
    parser.add_argument("--episodes", type=int, default=defaults.eval_episodes)
    parser.add_argument("--seed", type=int, default=defaults.eval_seed)
    parser.add_argument("--start", default=defaults.eval_start, choices=("straight", "random"))
    parser.add_argument("--ppo-steps", type=int, default=200)
    parser.add_argument("--no-env", action="store_true", help="skip the env-episode path")
    options = parser.parse_args()
    n, episodes, seed = options.n_links, options.episodes, options.seed
    cap = Args(n_links=n).eval_cap(n)
    common = {"n_links": n, "max_step_deg": options.max_step_deg, "start": options.start}
    small = dict(common, n_links=3)
    print(
        f"n = {n}, {options.max_step_deg:g} deg, {episodes} episodes from seed {seed}, start "
        f"{options.start}, cap {cap} cycles (nlink-train ppo's evaluation)"
    )
    total_new = total_old = 0.0
    for name, method in SOLVERS:
        solver_episodes(name, method, small, 2, 0, 30)  # compile outside the timings
        batched, new = _timed(
            lambda name=name, method=method: solver_episodes(
                name, method, common, episodes, seed, cap
            )
        )
        total_new += new
        cycles = sum(row["cycles"] for row in batched)
        reached = sum(row["success"] for row in batched)
        line = f"{name:>5}: solve_batch {new:7.2f} s ({cycles} cycles, {reached} reached)"
        if not options.no_env:
            _env_path(method, name, small, 2, 0, 30)
            stepped, old = _timed(
                lambda name=name, method=method: _env_path(
                    method, name, common, episodes, seed, cap
                )
            )
            total_old += old
            line += f" | env episodes {old:7.2f} s | {old / new:6.1f}x\n       "
            line += _compare(batched, stepped)
        print(line, flush=True)
    summary = f"CCD + iCCD: solve_batch {total_new:.2f} s"
    if not options.no_env:
        summary += f", env episodes {total_old:.2f} s ({total_old / total_new:.1f}x)"
    print(summary)
    if options.ppo_steps > 0:
        step = _ppo_per_step(common, episodes, seed, options.ppo_steps)
        print(
            f"  PPO: lockstep {1e3 * step:.2f} ms a step of all {episodes} episodes (untrained "
            f"network {list(defaults.net_arch)}, joints mode, {options.ppo_steps} steps): "
            f"{step * 100:.2f} s if its slowest episode ends within 100 steps, "
            f"{step * cap:.0f} s if one runs to the cap"
        )
    print("(one thread; wall seconds of the calls the module docstring lists, warm caches)")


if __name__ == "__main__":
    main()
