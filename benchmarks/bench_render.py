"""Frames per second of ``render()`` (``rgb_array``, 512 px), against the env's own step rate.

For ``NLinkChain-n10-joints-v0`` and ``NLinkChain-n100-cyclic-v0`` (``--ids``), made with
``gymnasium.make(id, render_mode="rgb_array")``, prints

* ``step``: ``env.step`` alone (actions drawn beforehand, ``reset()`` when an episode ends):
  the reference measured in the same run, in the same process;
* ``render``: ``env.render()`` alone, on a state that stays put: one call is the forward
  kinematics of the state, the frame's geometry, a copy of the kept background (the annulus,
  axes and outlines, drawn once per geometry, :mod:`chain_env.rendering`) and the strokes of
  the links, joints, base, target ring and end point: a fresh ``(512, 512, 3)`` uint8 frame;
* ``render, background redrawn``: the same with the background drawn afresh for every frame
  (the cache bypassed), the per-pixel pass that every frame paid before the cache;
* ``step + render``: what ``gymnasium.wrappers.RecordVideo`` does per step (a ``step``, then a
  ``render()`` of the new state; ``reset()`` and its frame when an episode ends), without
  keeping the frames (RecordVideo keeps an episode's frames in a list, 768 KiB each at
  512 px, and hands them to moviepy at its end; neither is timed here).

``seconds per 10000 steps`` is what ``step + render`` makes of one ``NLinkChain-n100-cyclic-v0``
episode that runs to its horizon (10,000 steps). Every figure is the best of ``--repeats``
runs: on a shared machine other work only ever slows a run down.

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_render.py
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym

import chain_env  # noqa: F401  (registers the ids)
from chain_env import rendering


def best_rate(run: Callable[[], int], repeats: int) -> float:
    """The best of ``repeats`` rates of ``run`` (which returns the count it did)."""
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        count = run()
        rates.append(count / (time.perf_counter() - start))
    return max(rates)


def step_loop(env: Any, actions: Sequence[Any], render: bool) -> int:
    """Step through ``actions`` (rendering each new state if ``render``); the steps taken."""
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
        if render:
            env.render()
    return len(actions)


def render_loop(env: Any, frames: int) -> int:
    """``frames`` calls of ``env.render()`` on the current state."""
    for _ in range(frames):
        env.render()
    return frames


def main(argv: Sequence[str] | None = None) -> dict[str, float]:
    """Run the benchmark, print the table and return the rates by name."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--ids", nargs="+", default=["NLinkChain-n10-joints-v0", "NLinkChain-n100-cyclic-v0"]
    )
    parser.add_argument("--frames", type=int, default=300, help="frames per timed run")
    parser.add_argument("--steps", type=int, default=20_000, help="steps per timed step run")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs")
    args = parser.parse_args(argv)

    rates: dict[str, float] = {}
    for env_id in args.ids:
        env = gym.make(env_id, render_mode="rgb_array")
        env.reset(seed=0)
        env.action_space.seed(0)
        actions = [env.action_space.sample() for _ in range(args.steps)]
        step_loop(env, actions[:1000], render=False)  # load the compiled kernels
        rates[f"{env_id} step"] = best_rate(
            lambda e=env, a=actions: step_loop(e, a, render=False), args.repeats
        )
        rates[f"{env_id} render"] = best_rate(
            lambda e=env: render_loop(e, args.frames), args.repeats
        )
        cached = rendering._CACHED_SIZE
        rendering._CACHED_SIZE = 0  # every frame draws its background, as before the cache
        try:
            rates[f"{env_id} render, background redrawn"] = best_rate(
                lambda e=env: render_loop(e, max(args.frames // 10, 1)), args.repeats
            )
        finally:
            rendering._CACHED_SIZE = cached
        few = actions[: args.frames]
        rates[f"{env_id} step + render"] = best_rate(
            lambda e=env, a=few: step_loop(e, a, render=True), args.repeats
        )
        env.close()

    size = rendering.DEFAULT_SIZE
    print(f"{size} px frames; best of {args.repeats} runs; load average {os.getloadavg()[0]:.2f}")
    print(f"{'':58s} {'per s':>9s} {'ms each':>8s} {'s per 10000 steps':>18s}")
    for name, rate in rates.items():
        per_episode = f"{10_000 / rate:18.1f}" if name.endswith("step + render") else ""
        print(f"{name:58s} {rate:9.0f} {1e3 / rate:8.3f} {per_episode}")
    return rates


if __name__ == "__main__":
    main()
