"""The evaluation of a PPO run: its policy, CCD and iCCD on the same seeded episodes.

:func:`evaluate_run` is the last step of ``nlink-train ppo`` (and re-evaluates a saved run):
it loads the run's policy (:func:`train.policy.load_policy`), runs it in its training mode in
lockstep, and solves CCD and iCCD as one batch each (:func:`solver_episodes`), all on the
episodes of ``nlink-eval policies`` (:mod:`baselines.evaluation.episodes`), and writes into the
run directory

* ``episodes.csv``: one row per policy and episode
  (:data:`baselines.evaluation.episodes.EPISODE_COLUMNS`; ``episode_return`` is ``nan`` in the
  CCD and iCCD rows, see :func:`solver_episodes`);
* ``eval.csv``: one summary row per chain length and policy (:data:`EVAL_COLUMNS`: the
  run's ``n_links``, then each of ``eval_n_links`` for a size-generalising policy; its typed
  table is :data:`train.eval_table.EVAL_TABLE`);
* ``eval.md``: the summary as a Markdown table.

``nlink-train evaluate RUN_DIR [RUN_DIR ...]`` (:func:`main`, also ``python -m
train.evaluate``) re-evaluates saved runs on their own settings: a run evaluated by an
nlink-train that ran CCD and iCCD through env episodes gets its baseline rows from
``solve_batch``, so that a sweep's leaderboard compares it with newer runs.

**Warning:** the model is unpickled on load: evaluate only runs you trust.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import gymnasium
import numpy as np

from baselines import solve_batch
from baselines.evaluation.episodes import (
    ENV_ID,
    episode_record,
    run_episodes_lockstep,
    summarize_by_policy,
    write_episodes,
)
from baselines.evaluation.table import write_atomic
from chain_env.constants import DEFAULT_ERROR_LIMIT
from chain_env.kinematics import validate_count
from train.config import Args, StartName, read_run_args
from train.eval_table import EVAL_COLUMNS, EVAL_CSV, EVAL_TABLE, eval_row
from train.policy import MODEL_FILE, VECNORM_FILE, PPOPolicy, load_policy
from train.shared import LEARNED_SUBDIR

__all__ = [
    "EPISODES_CSV",
    "EVAL_COLUMNS",
    "EVAL_CSV",
    "EVAL_MD",
    "SOLVERS",
    "SOLVER_BATCH",
    "evaluate_policies",
    "evaluate_run",
    "main",
    "solver_episodes",
]

EVAL_MD = "eval.md"
EPISODES_CSV = "episodes.csv"
SOLVERS: tuple[tuple[str, str], ...] = (("CCD", "ccd"), ("iCCD", "iccd"))
"""The baselines of the evaluation: ``(policy column, solve_batch method and env schedule)``."""
SOLVER_BATCH = 4096
"""Most episodes one :func:`baselines.solve_batch` call of :func:`solver_episodes` takes, so
that its memory (a row of ``n`` angles an episode) does not grow with the episodes."""


def solver_episodes(
    name: str,
    method: str,
    env_kwargs: Mapping[str, Any],
    episodes: int,
    seed: int,
    max_cycles: int | None,
) -> list[dict[str, Any]]:
    """CCD or iCCD on the seeded episodes of ``run_episodes``, solved by ``solve_batch``.

    The episodes, rows and stop rule of
    :func:`baselines.evaluation.episodes.run_episodes` with ``CCDPolicy`` (``ICCDPolicy``) in
    cyclic mode, without stepping the env: episode ``e``'s target and start are those of
    ``reset(seed=seed + e)`` of the env of ``env_kwargs`` (cyclic mode, schedule ``method``),
    and every episode is solved by one compiled :func:`baselines.solve_batch` call (one thread;
    at most :data:`SOLVER_BATCH` episodes a call) with the env's error limit, cap and link
    lengths. The env's cyclic episodes replay ``solve`` but for the last bits of the float64
    trajectory (``tests/baselines/test_policies.py``), so the rows agree with the env path's:

    * the target, the start, the settings: identical;
    * ``success``, ``cycles``: identical, except where the two trajectories reach a tie of
      CCD's ``atan2`` at ``+-pi`` (the target straight behind the pivot, a folded chain) and
      its last bits send the clipped move to ``+max_step`` in one and ``-max_step`` in the
      other: they then run apart, both valid CCD runs, the row is ``solve``'s (the paper's
      solver). At n = 100 from the straight chain, 5 of the default 100 CCD episodes
      (``benchmarks/bench_train_eval.py``), none in the tests' short chains;
    * ``joint_updates``: the cycles whose joint moved (``solve``'s ``joint_moves``, what the env
      counts). CCD: identical. iCCD moves joint ``n - 1`` twice in a row once a round of ``n``
      passes, and that second move is zero but for rounding; the env's float64 trajectory
      differs from ``solve``'s in the last bits (the env adds ``action * max_step`` and
      tracks its end point by rotations), so whether such a move is exactly 0 can differ:
      iCCD's counts differ by at most one a round (``tests/train/test_evaluate.py``);
    * ``final_error``: ``solve``'s, ``|p_n - t|`` by forward kinematics of the final angles;
      the env's incremental end point differs from it by ~1e-12;
    * ``episode_return``: ``nan``. The env's return is the sum of its step rewards, each a
      function of the error after that cycle; a batched solve keeps no per-cycle error, and
      no closed form sums the ``"log"`` rewards;
    * ``time_s``: the episode's share of the wall time of its batch (resets and solve).

    Args:
        name: The ``policy`` column (``"CCD"``, ``"iCCD"``).
        method: ``"ccd"`` or ``"iccd"``: the solver and the env's schedule.
        env_kwargs: Keyword arguments of ``gymnasium.make("NLinkChain-v0", ...)`` (``n_links``,
            ``max_step_deg``, ``start``, ...), without ``max_cycles``, ``action_mode`` and
            ``schedule``.
        episodes: Number of episodes, >= 1.
        seed: Seed of the first episode, >= 0.
        max_cycles: The cap in cycles; ``None`` for the env's default ``10000 n``.

    Returns:
        One row per episode (:data:`baselines.evaluation.episodes.EPISODE_COLUMNS`), in
        episode order.

    Raises:
        ValueError: On an unknown ``method``, ``episodes < 1``, a bad ``seed``, ``max_cycles``
            in ``env_kwargs`` or the env's own refusal of a setting.
    """
    if method not in dict(SOLVERS).values():
        raise ValueError(f"method must be one of {[m for _, m in SOLVERS]}, got {method!r}")
    episodes = validate_count("episodes", episodes)
    seed = validate_count("seed", seed, minimum=0)
    if "max_cycles" in env_kwargs:
        raise ValueError("pass the cap as max_cycles, not in env_kwargs")
    kwargs = dict(env_kwargs, action_mode="cyclic", schedule=method)
    if max_cycles is not None:
        kwargs["max_cycles"] = max_cycles
    env = gymnasium.make(ENV_ID, **kwargs)
    try:
        base = env.unwrapped
        rows: list[dict[str, Any]] = []
        for first in range(0, episodes, SOLVER_BATCH):
            count = min(SOLVER_BATCH, episodes - first)
            started = time.perf_counter()
            targets = np.empty((count, 2))
            starts = np.empty((count, base.n_links))
            for k in range(count):
                env.reset(seed=seed + first + k)
                targets[k] = base.target
                starts[k] = base.q
            result = solve_batch(
                method, base.n_links, targets, base.config.max_step_deg,
                error_limit=base.error_limit, max_cycles=base.max_cycles, q0=starts,
                link_lengths=base.link_lengths, workers=1,
            )  # fmt: skip
            share = (time.perf_counter() - started) / count
            moves = result.extra["joint_moves"]
            for k in range(count):
                info = {
                    "is_success": result.reached[k],
                    "cycles": result.cycles[k],
                    "joint_updates": moves[k],
                    "error": result.final_error[k],
                }
                e = first + k
                rows.append(
                    episode_record(name, e, seed + e, info, math.nan, share, base, targets[k])
                )
        return rows
    finally:
        env.close()


def evaluate_policies(
    policy: Any,
    args: Args,
    episodes: int,
    seed: int,
    max_cycles: int,
    start: StartName = "straight",
    n_links: int | None = None,
) -> list[dict[str, Any]]:
    """PPO, CCD and iCCD on the same seeded episodes, those of ``nlink-eval policies``.

    Episode ``e`` is ``reset(seed=seed + e)`` of ``NLinkChain-v0`` with random targets and the
    given start. PPO acts in its training mode through
    :func:`baselines.evaluation.episodes.run_episodes_lockstep`; CCD and iCCD are solved on the
    same episodes' targets and starts by :func:`solver_episodes` (``solve_batch``), whose rows
    are those of ``CCDPolicy`` and ``ICCDPolicy`` run through the env in cyclic mode but for
    ``episode_return`` (``nan``), ``time_s`` and the last bits of ``final_error``.

    ``n_links`` (default the run's) evaluates a size-generalising policy (``features
    "shared"``) zero-shot at another chain length.

    Returns:
        The episode rows of every policy (:data:`baselines.evaluation.episodes.EPISODE_COLUMNS`).
    """
    n = args.n_links if n_links is None else n_links
    common = {"n_links": n, "max_step_deg": args.max_step_deg, "start": start}
    ppo_kwargs = dict(
        common, action_mode=args.action_mode, schedule=args.schedule, reward_type=args.reward_type
    )
    rows = run_episodes_lockstep(policy, ppo_kwargs, episodes, seed, max_cycles, name="PPO")
    for name, method in SOLVERS:
        rows += solver_episodes(name, method, common, episodes, seed, max_cycles)
    return rows


def evaluate_run(
    run_dir: str | Path,
    episodes: int | None = None,
    seed: int | None = None,
    start: StartName | None = None,
    max_cycles: int | None = None,
) -> list[dict[str, Any]]:
    """Evaluate a saved run against CCD and iCCD on the same seeded episodes.

    The run's ``config.json`` supplies the defaults of every argument (``eval_episodes``,
    ``eval_seed``, ``eval_start`` and the benchmark cap ``10000 n`` or ``eval_max_cycles``).
    Writes ``episodes.csv``, ``eval.csv`` and ``eval.md`` into ``run_dir`` (module docstring).

    Warning:
        The model is unpickled (see :func:`train.policy.load_policy`): evaluate only runs you
        trust. The run's ``vecnormalize.pkl`` is loaded when its ``config.json`` says it
        normalised (``normalize`` or ``normalize_reward``).

    Returns:
        The summary rows: PPO, CCD, iCCD.

    Raises:
        ValueError: If ``run_dir`` holds no run.
    """
    directory = Path(run_dir)
    args = read_run_args(directory)
    n_episodes = args.eval_episodes if episodes is None else episodes
    eval_seed = args.eval_seed if seed is None else seed
    eval_start = args.eval_start if start is None else start
    # The run's own statistics, by the path its config names (normalised runs only).
    normalized = args.normalize or args.normalize_reward
    policy: Any
    policy_path = _policy_path(directory, args)
    if policy_path.name == LEARNED_SUBDIR:
        # The exported actor: the same weights, no unpickling, a compiled forward pass.
        from baselines.learned import load_learned

        policy = load_learned(args.max_step_deg, policy_path)
    else:
        policy = load_policy(policy_path, directory / VECNORM_FILE if normalized else None)
    rows: list[dict[str, Any]] = []
    table: list[dict[str, Any]] = []
    for n in args.eval_sizes:
        cap = args.eval_cap(n) if max_cycles is None else max_cycles
        acting = policy
        if n != args.n_links and isinstance(policy, PPOPolicy):
            # A joints-mode shared policy: the same weights in the policy of this n.
            from train.shared import joints_policy_at

            network = joints_policy_at(policy.model.policy, n)
            # PPOPolicy acts through a model's policy and spaces: this n's.
            model = SimpleNamespace(
                policy=network,
                observation_space=network.observation_space,
                action_space=network.action_space,
            )
            acting = PPOPolicy(model)
        block = evaluate_policies(acting, args, n_episodes, eval_seed, cap, eval_start, n)
        rows += block
        table += [{"n_links": n, **summary} for summary in summarize_by_policy(block)]
    _write_tables(directory, rows, table, args, eval_seed, eval_start)
    return table


def _policy_path(directory: Path, args: Args) -> Path:
    """What a run's evaluation loads: the exported actor of a shared cyclic run, else the model."""
    if args.features == "shared" and args.action_mode == "cyclic":
        return directory / LEARNED_SUBDIR
    return directory / MODEL_FILE


def _write_tables(
    directory: Path,
    rows: Sequence[dict[str, Any]],
    table: Sequence[dict[str, Any]],
    args: Args,
    seed: int,
    start: str,
) -> None:
    write_episodes(directory / EPISODES_CSV, rows)
    EVAL_TABLE.write(directory / EVAL_CSV, [eval_row(row["n_links"], row) for row in table])
    write_atomic(directory / EVAL_MD, _markdown(table, args, seed, start))


def _markdown(table: Sequence[dict[str, Any]], args: Args, seed: int, start: str) -> str:
    episodes = table[0]["episodes"]
    sizes = sorted({row["n_links"] for row in table}, key=list(args.eval_sizes).index)
    cap_of = {n: next(r["max_cycles"] for r in table if r["n_links"] == n) for n in sizes}
    caps = (
        str(cap_of[sizes[0]])
        if len(sizes) == 1
        else ", ".join(f"{cap_of[n]} at n = {n}" for n in sizes)
    )
    zero_shot = (
        f" The policy was trained at n = {args.n_links} and is evaluated zero-shot at the "
        "other lengths (the same weights)."
        if len(sizes) > 1
        else ""
    )
    header = (
        f"# PPO vs CCD and iCCD on NLinkChain-v0\n\n"
        f"n = {', '.join(str(n) for n in sizes)}, max step {args.max_step_deg:g} deg, "
        f"{episodes} episodes (reset seeds {seed}..{seed + episodes - 1}, random reachable "
        f"targets, start {start}), success = error < {DEFAULT_ERROR_LIMIT:g} within {caps} "
        f"cycles. PPO trained in '{args.action_mode}' mode for {args.total_timesteps} timesteps "
        f"(seed {args.seed}, features '{args.features}').{zero_shot} CCD and iCCD are solved "
        "on the same targets and starts by baselines.solve_batch (their episode_return in "
        "episodes.csv is nan: a batched solve keeps no per-cycle error to sum the rewards "
        "of). Cycle percentiles are over the successful episodes.\n\n"
    )
    lines = [
        "| n | policy | mode | success | median cycles | p90 cycles | median joint updates "
        "| median final error |",
        "|---:|---|---|---:|---:|---:|---:|---:|",
    ]
    for row in table:
        lines.append(
            f"| {row['n_links']} | {row['policy']} | {row['action_mode']} | {row['successes']} / "
            f"{row['episodes']} ({100 * row['success_rate']:.0f} %) "
            f"| {row['cycles_median']:.0f} | {row['cycles_p90']:.0f} "
            f"| {row['joint_updates_median']:.0f} | {row['final_error_median']:.3g} |"
        )
    return header + "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None, prog: str = "nlink-train evaluate") -> int:
    """``nlink-train evaluate RUN_DIR [RUN_DIR ...]``: evaluate saved runs again.

    Every directory is checked to hold a run (its ``config.json`` and model) before the first
    is evaluated; each is then evaluated on its own ``config.json``'s settings
    (:func:`evaluate_run`) and its ``eval.md`` printed.

    Returns:
        The exit status: 0; 2 if a directory holds no run (one line naming it, nothing
        evaluated); 130 on Ctrl-C (the runs evaluated so far keep their new files).
    """
    parser = argparse.ArgumentParser(
        prog=prog,
        description=(
            "Evaluate saved nlink-train runs again against CCD and iCCD on their own "
            "evaluation settings (rewrites episodes.csv, eval.csv and eval.md). WARNING: the "
            "model is unpickled, which runs code: evaluate only runs you trained yourself."
        ),
    )
    parser.add_argument("run_dirs", nargs="+", type=Path, metavar="RUN_DIR")
    args = parser.parse_args(argv)
    for directory in args.run_dirs:
        try:
            run_args = read_run_args(directory)
        except ValueError as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return 2
        policy_file = _policy_path(directory, run_args)
        if not policy_file.exists():
            print(
                f"{prog}: error: {str(policy_file)!r} is missing: not a trained run",
                file=sys.stderr,
            )
            return 2
    try:
        for directory in args.run_dirs:
            started = time.perf_counter()
            evaluate_run(directory)
            print(f"{directory}: evaluated in {time.perf_counter() - started:.1f} s")
            print((directory / EVAL_MD).read_text(), end="")
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main(prog="python -m train.evaluate"))
