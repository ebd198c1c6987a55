"""The evaluation of a run (PPO, A2C, SAC, TD3): its policy, CCD and iCCD on the same episodes.

:func:`evaluate_run` is the last step of ``nlink-train ppo`` (and re-evaluates a saved run):
it loads the run's policy (:func:`train.policy.load_policy`), runs it in its training mode in
lockstep, and solves CCD and iCCD as one batch each (:func:`solver_episodes`), all on the
episodes of ``nlink-eval policies`` (:mod:`baselines.evaluation.episodes`), and writes into the
run directory

* ``episodes.csv``: one row per policy and episode of the evaluation
  (:data:`baselines.evaluation.episodes.EPISODE_COLUMNS`, its ``split`` among them;
  ``episode_return`` is ``nan`` in the CCD and iCCD rows, see :func:`solver_episodes`);
* ``eval.csv``: one summary row per chain length and policy (:data:`EVAL_COLUMNS`: the
  run's ``n_links``, then each of ``eval_n_links`` for a size-generalising policy; its typed
  table is :data:`train.eval_table.EVAL_TABLE`) on the run's evaluation episodes, by default
  the held-out ``test`` split's (:func:`train.eval_table.eval_range`), each policy paired with
  CCD on the same episodes (:mod:`baselines.evaluation.paired`): what is reported;
* ``validation.csv``: the same rows on the validation split's first
  :data:`~chain_env.splits.VALIDATION_EPISODES` episodes (``validation_episodes``): what
  choosing a run reads (:mod:`train.selection`);
* ``eval.md``: the summary as a Markdown table, naming the split and its first seed.

``nlink-train evaluate RUN_DIR [RUN_DIR ...]`` (:func:`main`, also ``python -m
train.evaluate``) re-evaluates saved runs on their own settings: a run evaluated by an
nlink-train that ran CCD and iCCD through env episodes gets its baseline rows from
``solve_batch``, so that a sweep's leaderboard compares it with newer runs. A run whose
``config.json`` predates the splits (an ``eval_seed`` and ``eval_episodes`` of its own) is
evaluated on those seeds, labelled by the split holding them, unless ``--split`` says
otherwise (``--episodes``, ``--seed`` override the count and the first seed); every run also
gets its ``validation.csv``.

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
from baselines.evaluation.episode_split import EpisodeRange, resolve_episodes, split_label
from baselines.evaluation.episodes import (
    ENV_ID,
    episode_record,
    run_episodes_lockstep,
    summarize_by_policy,
    write_episodes,
)
from baselines.evaluation.paired import NOTE, PAIRED_HEADERS, paired_cells, paired_from_rows
from baselines.evaluation.table import write_atomic
from baselines.learned import LearnedPolicy
from chain_env.constants import DEFAULT_ERROR_LIMIT
from chain_env.kinematics import validate_count
from chain_env.splits import SPLIT_NAMES, VALIDATION, VALIDATION_EPISODES
from train.algos import policy_label
from train.bounds import MAX_EVAL_EPISODES
from train.config import Args, StartName
from train.config_cli import read_run_args
from train.eval_table import (
    EVAL_COLUMNS,
    EVAL_CSV,
    EVAL_TABLE,
    VALIDATION_CSV,
    eval_range,
    eval_row,
)
from train.policy import MODEL_FILE, VECNORM_FILE, PPOPolicy, load_policy
from train.shared import LEARNED_SUBDIR

__all__ = [
    "EPISODES_CSV",
    "EVAL_COLUMNS",
    "EVAL_CSV",
    "EVAL_MD",
    "SOLVERS",
    "SOLVER_BATCH",
    "VALIDATION_CSV",
    "evaluate_policies",
    "evaluate_run",
    "evaluation_range",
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
    policy: Any = None,
) -> list[dict[str, Any]]:
    """CCD, iCCD or a learned policy on the seeded episodes of ``run_episodes``, by ``solve_batch``.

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
        method: ``"ccd"`` or ``"iccd"``: the solver and the env's schedule; or ``"learned"``
            with ``policy``, a :class:`~baselines.learned.LearnedPolicy` (its own schedule):
            ``solve_batch("learned")`` runs its env episodes bit for bit, so its rows are the
            lockstep runner's but for ``episode_return`` and ``time_s``.
        env_kwargs: Keyword arguments of ``gymnasium.make("NLinkChain-v0", ...)`` (``n_links``,
            ``max_step_deg``, ``start``, ...), without ``max_cycles``, ``action_mode`` and
            ``schedule``.
        episodes: Number of episodes, >= 1.
        seed: Seed of the first episode, >= 0.
        max_cycles: The cap in cycles; ``None`` for the env's default ``10000 n``.
        policy: Method ``"learned"`` only: the policy.

    Returns:
        One row per episode (:data:`baselines.evaluation.episodes.EPISODE_COLUMNS`), in
        episode order.

    Raises:
        ValueError: On an unknown ``method``, ``episodes < 1``, a bad ``seed``, ``max_cycles``
            in ``env_kwargs`` or the env's own refusal of a setting.
    """
    known = [m for _, m in SOLVERS]
    if method not in known and not (method == "learned" and policy is not None):
        raise ValueError(
            f"method must be one of {known} or 'learned' with a policy, got {method!r}"
        )
    episodes = validate_count("episodes", episodes)
    seed = validate_count("seed", seed, minimum=0)
    if "max_cycles" in env_kwargs:
        raise ValueError("pass the cap as max_cycles, not in env_kwargs")
    schedule = policy.settings.schedule if method == "learned" else method
    kwargs = dict(env_kwargs, action_mode="cyclic", schedule=schedule)
    if max_cycles is not None:
        kwargs["max_cycles"] = max_cycles
    env = gymnasium.make(ENV_ID, **kwargs)
    split = split_label(seed, episodes)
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
                link_lengths=base.link_lengths, workers=1, policy=policy,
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
                record = episode_record(
                    name, e, seed + e, info, math.nan, share, base, targets[k], split=split
                )
                rows.append(record)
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
    :func:`baselines.evaluation.episodes.run_episodes_lockstep`, or, the exported actor of a
    shared cyclic run (a :class:`~baselines.learned.LearnedPolicy`), through
    ``solve_batch("learned")`` (:func:`solver_episodes`: the same episodes, compiled); CCD and
    iCCD are solved on the same episodes' targets and starts by :func:`solver_episodes`
    (``solve_batch``), whose rows are those of ``CCDPolicy`` and ``ICCDPolicy`` run through the
    env in cyclic mode but for ``episode_return`` (``nan``), ``time_s`` and the last bits of
    ``final_error``.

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
    if isinstance(policy, LearnedPolicy):  # the exported actor of a shared cyclic run
        rows = solver_episodes("PPO", "learned", common, episodes, seed, max_cycles, policy)
    else:
        label = policy_label(args.algo)
        rows = run_episodes_lockstep(policy, ppo_kwargs, episodes, seed, max_cycles, name=label)
    for name, method in SOLVERS:
        rows += solver_episodes(name, method, common, episodes, seed, max_cycles)
    return rows


def evaluation_range(
    args: Args,
    split: str | None = None,
    episodes: int | None = None,
    seed: int | None = None,
) -> EpisodeRange:
    """The episodes a run's evaluation runs: its ``config.json``'s, unless told otherwise.

    Without ``split``, ``episodes`` and ``seed`` it is :func:`eval_range` (the run's
    ``eval_split``, ``eval_episodes`` and ``eval_seed``). A ``split`` given drops the run's
    count and first seed (they were its own split's) for the split's; ``episodes`` and ``seed``
    given override the count and the first seed (:func:`resolve_episodes`: a seed is labelled
    by the split holding its range, else ``"custom"``).

    Raises:
        ValueError: Naming the split, the episodes (1 to 100000) or the seed.
    """
    if split is None and episodes is None and seed is None:
        return eval_range(args)
    if split is None:
        split = args.eval_split
        episodes = args.eval_episodes if episodes is None else episodes
        seed = args.eval_seed if seed is None else seed
    return resolve_episodes(split, episodes, seed, maximum=MAX_EVAL_EPISODES)


def _validation_range(episodes: int) -> EpisodeRange | None:
    """The episodes of ``validation.csv``: the validation split's first ``episodes`` (0: none)."""
    if episodes == 0:
        return None
    return resolve_episodes(VALIDATION.name, episodes, None, maximum=MAX_EVAL_EPISODES)


def evaluate_run(
    run_dir: str | Path,
    episodes: int | None = None,
    seed: int | None = None,
    start: StartName | None = None,
    max_cycles: int | None = None,
    split: str | None = None,
    validation_episodes: int = VALIDATION_EPISODES,
) -> list[dict[str, Any]]:
    """Evaluate a saved run against CCD and iCCD on the same seeded episodes.

    The run's ``config.json`` supplies the defaults of every argument (``eval_split``,
    ``eval_episodes``, ``eval_seed``, ``eval_start`` and the benchmark cap ``10000 n`` or
    ``eval_max_cycles``; :func:`evaluation_range`). Writes ``episodes.csv``, ``eval.csv`` and
    ``eval.md``, and ``validation.csv`` on the validation split's first ``validation_episodes``
    episodes (default :data:`~chain_env.splits.VALIDATION_EPISODES`; 0 writes none and removes
    an earlier one), into ``run_dir`` (module docstring).

    Warning:
        The model is unpickled (see :func:`train.policy.load_policy`): evaluate only runs you
        trust. The run's ``vecnormalize.pkl`` is loaded when its ``config.json`` says it
        normalised (``normalize`` or ``normalize_reward``).

    Returns:
        The summary rows of ``eval.csv``: PPO, CCD, iCCD at each length.

    Raises:
        ValueError: If ``run_dir`` holds no run, or on a bad ``split``, ``episodes`` or
            ``seed`` (before the model is loaded).
    """
    directory = Path(run_dir)
    args = read_run_args(directory)
    chosen = evaluation_range(args, split, episodes, seed)
    validation = _validation_range(validation_episodes)
    eval_start = args.eval_start if start is None else start
    policy = _load(directory, args)
    rows, table = _evaluate(policy, args, chosen, eval_start, max_cycles)
    if validation is None:
        (directory / VALIDATION_CSV).unlink(missing_ok=True)
    else:
        if validation == chosen:  # the same episodes: no second evaluation
            checked = table
        else:
            checked = _evaluate(policy, args, validation, eval_start, max_cycles)[1]
        EVAL_TABLE.write(directory / VALIDATION_CSV, [eval_row(r["n_links"], r) for r in checked])
    write_episodes(directory / EPISODES_CSV, rows)
    EVAL_TABLE.write(directory / EVAL_CSV, [eval_row(row["n_links"], row) for row in table])
    write_atomic(directory / EVAL_MD, _markdown(table, args, chosen, eval_start))
    return table


def _load(directory: Path, args: Args) -> Any:
    """The run's policy: the exported actor of a shared cyclic run, else the PPO model."""
    # The run's own statistics, by the path its config names (normalised runs only).
    normalized = args.normalize or args.normalize_reward
    policy_path = _policy_path(directory, args)
    if policy_path.name == LEARNED_SUBDIR:
        # The exported actor: the same weights, no unpickling, a compiled forward pass.
        from baselines.learned import load_learned

        return load_learned(args.max_step_deg, policy_path)
    return load_policy(policy_path, directory / VECNORM_FILE if normalized else None)


def _evaluate(
    policy: Any,
    args: Args,
    chosen: EpisodeRange,
    start: StartName,
    max_cycles: int | None,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The episode rows and the summary rows (paired with CCD) at every evaluated length."""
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
        block = evaluate_policies(acting, args, chosen.episodes, chosen.seed, cap, start, n)
        rows += block
        paired = paired_from_rows(block)
        where = {"split": chosen.split, "first_seed": chosen.seed}
        table += [
            {"n_links": n, **where, **summary, **paired[summary["policy"]]}
            for summary in summarize_by_policy(block)
        ]
    return rows, table


def _policy_path(directory: Path, args: Args) -> Path:
    """What a run's evaluation loads: the exported actor of a shared cyclic run, else the model."""
    if args.features == "shared" and args.action_mode == "cyclic":
        return directory / LEARNED_SUBDIR
    return directory / MODEL_FILE


def _markdown(table: Sequence[dict[str, Any]], args: Args, chosen: EpisodeRange, start: str) -> str:
    episodes, seed = chosen.episodes, chosen.seed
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
    label = policy_label(args.algo)
    header = (
        f"# {label} vs CCD and iCCD on NLinkChain-v0\n\n"
        f"Split: {chosen.split}, first seed {seed}.\n\n"
        f"n = {', '.join(str(n) for n in sizes)}, max step {args.max_step_deg:g} deg, "
        f"{episodes} episodes of the {chosen.split} split (reset seeds {seed}.."
        f"{seed + episodes - 1}, random reachable targets, start {start}), success = error < "
        f"{DEFAULT_ERROR_LIMIT:g} within {caps} cycles. {label} trained on {args.env_id} in "
        f"'{args.action_mode}' mode for {args.total_timesteps} timesteps (seed {args.seed}, "
        f"features '{args.features}').{zero_shot} CCD and iCCD are solved "
        "on the same targets and starts by baselines.solve_batch (their episode_return in "
        "episodes.csv is nan: a batched solve keeps no per-cycle error to sum the rewards "
        f"of). Cycle percentiles are over the successful episodes but the last column's. {NOTE}"
        "\n\n"
    )
    columns = [
        "n", "policy", "mode", "success", "median cycles", "p90 cycles", "median joint updates",
        "median final error", *PAIRED_HEADERS,
    ]  # fmt: skip
    lines = [
        "| " + " | ".join(columns) + " |",
        "|" + "|".join("---" if c in ("policy", "mode") else "---:" for c in columns) + "|",
    ]
    for row in table:
        lines.append(
            f"| {row['n_links']} | {row['policy']} | {row['action_mode']} | {row['successes']} / "
            f"{row['episodes']} ({100 * row['success_rate']:.0f} %) "
            f"| {row['cycles_median']:.0f} | {row['cycles_p90']:.0f} "
            f"| {row['joint_updates_median']:.0f} | {row['final_error_median']:.3g} "
            f"| {' | '.join(paired_cells(row))} |"
        )
    return header + "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None, prog: str = "nlink-train evaluate") -> int:
    """``nlink-train evaluate [--split S] [--episodes E] [--seed K] RUN_DIR [RUN_DIR ...]``.

    Every directory is checked to hold a run (its ``config.json`` and model), and the
    episodes asked for to be valid for it, before the first is evaluated; each is then
    evaluated on its own ``config.json``'s settings but for the flags given
    (:func:`evaluate_run`, :func:`evaluation_range`) and its ``eval.md`` printed.

    Returns:
        The exit status: 0; 2 if a directory holds no run or a flag is bad (one line naming
        it, nothing evaluated); 130 on Ctrl-C (the runs evaluated so far keep their new files).
    """
    parser = argparse.ArgumentParser(
        prog=prog,
        description=(
            "Evaluate saved nlink-train runs again against CCD and iCCD on their own "
            "evaluation settings (rewrites episodes.csv, eval.csv, validation.csv and "
            "eval.md). WARNING: the model is unpickled, which runs code: evaluate only runs "
            "you trained yourself."
        ),
    )
    parser.add_argument("run_dirs", nargs="+", type=Path, metavar="RUN_DIR")
    parser.add_argument(
        "--split",
        choices=SPLIT_NAMES,
        default=None,
        help="evaluate on this split's episodes (default: the run's config.json's)",
    )
    parser.add_argument(
        "--episodes",
        type=int,
        default=None,
        metavar="E",
        help="episodes (default: the run's, or with --split the split's default)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        metavar="K",
        help="episode e is reset(seed=K + e) (default: the run's, or the split's first seed)",
    )
    args = parser.parse_args(argv)
    for directory in args.run_dirs:
        try:
            run_args = read_run_args(directory)
            evaluation_range(run_args, args.split, args.episodes, args.seed)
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
            evaluate_run(directory, args.episodes, args.seed, split=args.split)
            print(f"{directory}: evaluated in {time.perf_counter() - started:.1f} s")
            print((directory / EVAL_MD).read_text(), end="")
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main(prog="python -m train.evaluate"))
