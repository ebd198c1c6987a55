"""``nlink-train tune``: a search over one algorithm's hyperparameters, on Ray Tune.

Optuna's sampler (``ray.tune.search.optuna.OptunaSearch``, TPE, seeded by ``--search-seed``)
proposes the hyperparameters, at most ``--max-concurrent`` trials at once
(``ConcurrencyLimiter``), and the ASHA scheduler (``ray.tune.schedulers.ASHAScheduler``) stops
the trials whose learning curve lags: each trial is one ``train.run.train`` of ``--algo`` on
``--env-id`` (one CPU, one torch thread), whose curve points (:class:`train.curve.CurveCallback`:
the validation split's first ``--curve-episodes`` episodes every ``--curve-every`` timesteps,
never the test split) are reported to Tune as they are taken. The metric is :func:`score`: the
validation success rate, ties broken by the median cycles. Trials run on a local Ray instance
or on the cluster at ``--ray-address`` (:func:`train.sweep.backends.ray_session`).

:data:`SEARCH_SPACES` is each algorithm's space; every other field is the command line's (the
flags of ``nlink-train run``), the same in every trial. A sampled ``net_width`` ``w`` is
``net_arch = (w, w)``; PPO's ``batch_size`` is capped at the rollout (``n_steps * num_envs``);
SAC's and TD3's ``train_freq`` is also their ``gradient_steps`` (one gradient step per env
step, the RL Zoo's convention).

Under ``--out DIR``: ``trials/<trial id>/`` holds each trial's run directory (on the node that
ran it: a cluster without a shared file system keeps them there), ``ray/`` Tune's experiment
(a rerun with the same settings resumes it: finished trials are kept), ``tune.json`` the
settings, ``trials.csv`` one row per trial (the values it trained with, its last success rate,
median cycles, timesteps, score, status, and ``defaults``: whether it is :func:`default_point`,
the command line's own values, tried first where they lie in the space) and ``best.yml`` the
best trial as an RL Zoo entry (:func:`train.zoo.write_zoo_yaml`, at the full budget): among the
trials that trained the whole budget (if any did), the highest last score.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from baselines.cores import check_workers
from baselines.evaluation.table import write_atomic
from train.algos import ALGOS, ON_POLICY
from train.config import Args, ArgsError
from train.config_cli import add_args_flags, args_from
from train.dataclass_flags import FlagParser
from train.zoo import write_zoo_yaml

__all__ = [
    "BEST_YML",
    "METRIC",
    "SEARCH_SPACES",
    "TRIALS_CSV",
    "TUNE_JSON",
    "default_point",
    "main",
    "scheduler",
    "score",
    "search_space",
    "trial_args",
    "tune",
]

BEST_YML = "best.yml"
TRIALS_CSV = "trials.csv"
TUNE_JSON = "tune.json"
METRIC = "score"
"""The metric ASHA and Optuna maximise (:func:`score`)."""
PROG = "nlink-train tune"

# (kind, *values): "log" a log-uniform float in [low, high], "choice" one of the values.
_LR = ("log", 1e-5, 3e-3)
_GAMMA = ("choice", 0.5, 0.8, 0.9, 0.95, 0.99)
_WIDTH = ("choice", 64, 128, 256)
_TAU = ("choice", 0.001, 0.005, 0.01, 0.02, 0.05)
_OFF_BATCH = ("choice", 64, 128, 256, 512)
_TRAIN_FREQ = ("choice", 1, 4, 8)
SEARCH_SPACES: Mapping[str, Mapping[str, tuple[Any, ...]]] = {
    "ppo": {
        "learning_rate": _LR,
        "gamma": _GAMMA,
        "n_steps": ("choice", 64, 128, 256, 512),
        "batch_size": ("choice", 256, 512, 1024, 2048),
        "ent_coef": ("choice", 0.0, 1e-4, 1e-3, 1e-2),
        "net_width": _WIDTH,
    },
    "a2c": {
        "learning_rate": _LR,
        "gamma": _GAMMA,
        "n_steps": ("choice", 5, 8, 16, 32),
        "gae_lambda": ("choice", 0.9, 0.95, 1.0),
        "ent_coef": ("choice", 0.0, 1e-4, 1e-3, 1e-2),
        "net_width": _WIDTH,
    },
    "sac": {
        "learning_rate": _LR,
        "gamma": _GAMMA,
        "tau": _TAU,
        "batch_size": _OFF_BATCH,
        "train_freq": _TRAIN_FREQ,
        "net_width": _WIDTH,
    },
    "td3": {
        "learning_rate": _LR,
        "gamma": _GAMMA,
        "tau": _TAU,
        "batch_size": _OFF_BATCH,
        "train_freq": _TRAIN_FREQ,
        "action_noise_std": ("choice", 0.05, 0.1, 0.2, 0.3),
        "net_width": _WIDTH,
    },
}
"""The hyperparameters each algorithm's search samples, and their ranges (module docstring)."""

# Fields a trial sets itself, or that are no setting of a search (its --out is the search's).
_FIXED_FIELDS = ("out_dir", "overwrite", "progress_bar", "torch_threads", "tensorboard")


def search_space(algo: str) -> dict[str, Any]:
    """``algo``'s :data:`SEARCH_SPACES` in Ray Tune's terms (``tune.loguniform``, ``tune.choice``).

    Raises:
        ValueError: On an algorithm not in :data:`train.algos.ALGOS`.
    """
    if algo not in SEARCH_SPACES:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    from ray import tune

    space: dict[str, Any] = {}
    for name, (kind, *values) in SEARCH_SPACES[algo].items():
        space[name] = tune.loguniform(*values) if kind == "log" else tune.choice(values)
    return space


def default_point(base: Args) -> dict[str, Any] | None:
    """``base``'s own values of its algorithm's space, or ``None`` if one lies outside it.

    The search evaluates this point first, so that ``trials.csv`` holds the defaults (the
    command line's values) at the same budget as the trials, beside them.
    """
    point: dict[str, Any] = {}
    for name, (kind, *values) in SEARCH_SPACES[base.algo].items():
        if name == "net_width":
            if len(set(base.net_arch)) != 1 or len(base.net_arch) != 2:
                return None
            value: Any = base.net_arch[0]
        else:
            value = getattr(base, name)
        inside = values[0] <= value <= values[1] if kind == "log" else value in values
        if value is None or not inside:
            return None
        point[name] = value
    return point


def trial_args(base: Args, sampled: Mapping[str, Any], out_dir: str | Path) -> Args:
    """The arguments of one trial: ``base`` with the ``sampled`` values, its run under ``out_dir``.

    Raises:
        ValueError: On a sampled name outside ``base.algo``'s space (named), or a value
            :class:`Args` refuses.
    """
    space = SEARCH_SPACES[base.algo]
    unknown = sorted(set(sampled) - set(space))
    if unknown:
        raise ValueError(f"not in the {base.algo} search space: {', '.join(unknown)}")
    fields = {name: value for name, value in sampled.items() if name != "net_width"}
    if "net_width" in sampled:
        width = int(sampled["net_width"])
        fields["net_arch"] = (width, width)
    if base.algo == "ppo":
        rollout = int(fields.get("n_steps", base.n_steps)) * int(base.num_envs or 1)
        fields["batch_size"] = min(int(fields.get("batch_size", base.batch_size)), rollout)
    if base.algo not in ON_POLICY and "train_freq" in fields:
        fields["gradient_steps"] = fields["train_freq"]
    # A trial's directory is its own: a trial Tune runs again replaces what it left.
    return dataclasses.replace(
        base, out_dir=str(out_dir), torch_threads=1, overwrite=True, **fields
    )


def score(success_rate: float, median_cycles: float, max_cycles: int, episodes: int) -> float:
    """The search's metric: the success rate, ties broken by fewer median cycles.

    ``success_rate + (1 - median_cycles / max_cycles) / (2 episodes)``: the tie-breaker stays
    below half a success step (``1 / episodes``), so a higher success rate always wins.
    """
    return success_rate + (1.0 - median_cycles / max_cycles) / (2.0 * episodes)


def _trainable(base_json: dict[str, Any], trials_dir: str) -> Callable[[dict[str, Any]], None]:
    def run_trial(config: dict[str, Any]) -> None:
        import torch
        from ray import tune as ray_tune

        from train.curve import CurveCallback
        from train.run import run_dir_for, train

        torch.set_num_threads(1)
        trial_id = ray_tune.get_context().get_trial_id()
        args = trial_args(Args.from_json(base_json), config, Path(trials_dir) / str(trial_id))
        run_dir = run_dir_for(args)

        def report(point: Any) -> None:
            ray_tune.report(
                {
                    METRIC: score(
                        point.success_rate, point.median_cycles, point.max_cycles, point.episodes
                    ),
                    "success_rate": point.success_rate,
                    "median_cycles": point.median_cycles,
                    "mean_return": point.mean_return,
                    "timesteps": point.timesteps,
                }
            )

        # This curve replaces the run's own (train() adds none beside a CurveCallback given).
        train(args, callbacks=[CurveCallback(args, run_dir, on_point=report)])

    return run_trial


def tune(
    base: Args,
    out_dir: str | Path,
    *,
    num_samples: int,
    max_concurrent: int,
    ray_address: str | None = None,
    search_seed: int = 0,
    grace_points: int = 2,
) -> list[dict[str, Any]]:
    """Run the search (module docstring); returns the rows of ``trials.csv``.

    Args:
        base: The settings every trial shares (its ``algo`` picks the space).
        out_dir: The search directory.
        num_samples: Trials to run.
        max_concurrent: Trials at once (locally: at most the available cores).
        ray_address: A Ray cluster's address; ``None`` starts a local instance.
        search_seed: Seed of Optuna's sampler.
        grace_points: Curve points a trial reaches before ASHA may stop it.

    Raises:
        ValueError: On a bad count, a curve that has no point (``curve_every`` 0), or a
            directory holding a search of other settings (named).
    """
    from train.curve import curve_every
    from train.sweep.backends import ray_session

    for name, value in (("num_samples", num_samples), ("grace_points", grace_points)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    if ray_address is None:
        max_concurrent = check_workers(max_concurrent, name="max_concurrent")
    elif isinstance(max_concurrent, bool) or not isinstance(max_concurrent, int):
        raise ValueError(f"max_concurrent must be an integer >= 1, got {max_concurrent!r}")
    every = curve_every(base)
    if every == 0:
        raise ValueError("curve_every=0 leaves the search no metric; give it curve points")
    _require_search()
    from ray import tune as ray_tune
    from ray.tune.search import ConcurrencyLimiter
    from ray.tune.search.optuna import OptunaSearch

    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    settings = {
        "args": base.to_json(),
        "num_samples": num_samples,
        "search_seed": search_seed,
        "grace_points": grace_points,
        "space": {name: list(spec) for name, spec in SEARCH_SPACES[base.algo].items()},
    }
    _check_settings(out / TUNE_JSON, settings)
    write_atomic(out / TUNE_JSON, json.dumps(settings, indent=2) + "\n")
    experiment = out / "ray" / "search"
    trainable = ray_tune.with_resources(_trainable(base.to_json(), str(out / "trials")), {"cpu": 1})
    with ray_session(ray_address, max_concurrent if ray_address is None else None):
        if ray_tune.Tuner.can_restore(str(experiment)):
            tuner = ray_tune.Tuner.restore(
                str(experiment), trainable=trainable, resume_errored=True
            )
        else:
            first = default_point(base)
            searcher = OptunaSearch(
                seed=search_seed, points_to_evaluate=None if first is None else [first]
            )
            tuner = ray_tune.Tuner(
                trainable,
                param_space=search_space(base.algo),
                tune_config=ray_tune.TuneConfig(
                    metric=METRIC,
                    mode="max",
                    num_samples=num_samples,
                    search_alg=ConcurrencyLimiter(searcher, max_concurrent=max_concurrent),
                    scheduler=scheduler(base, grace_points),
                ),
                run_config=ray_tune.RunConfig(
                    name=experiment.name,
                    storage_path=str(experiment.parent),
                    verbose=0,
                    failure_config=ray_tune.FailureConfig(max_failures=0),
                ),
            )
        results = tuner.fit()
        first = default_point(base)
        rows = [_trial_row(base, result, first) for result in results]
    _write_trials(out / TRIALS_CSV, base.algo, rows)
    best = _best(rows, base.total_timesteps)
    if best is not None:
        best_args = trial_args(base, best["config"], base.out_dir)
        header = (
            f"nlink-train tune: the best of {len(rows)} {base.algo} trials on {base.env_id} "
            f"(trial {best['trial_id']}: validation success {best['success_rate']:.3f}, "
            f"median cycles {best['median_cycles']:g} at {best['timesteps']} timesteps)"
        )
        write_zoo_yaml(out / BEST_YML, {base.env_id: best_args}, header=header)
    return rows


def _require_search() -> None:
    """Refuse a missing Ray or Optuna, naming the extra that installs it."""
    from train.sweep.backends import import_ray
    from train.sweep.settings import BackendUnavailableError

    import_ray()
    try:
        import optuna  # noqa: F401
    except ImportError as exc:
        raise BackendUnavailableError(
            f"nlink-train tune needs Optuna, which is not installed ({exc}): "
            'pip install "nlink-chain[zoo]" (in a checkout: pip install -e ".[zoo]")'
        ) from exc


def scheduler(base: Args, grace_points: int) -> Any:
    """ASHA on the curve's timesteps, its rungs below the full budget; ``None`` if none fits.

    ASHA (reduction factor 3) may stop a trial at ``grace_points`` curve points, 3 times that,
    9 times, ... while that is below ``total_timesteps``: a trial at the full budget is never
    stopped (``stop_last_trials`` off, ``max_t`` one below the budget), so it saves its model.
    A grace period at or past the budget leaves no rung: every trial trains it all.
    """
    from ray.tune.schedulers import ASHAScheduler

    from train.curve import curve_every

    grace = grace_points * curve_every(base)
    if grace >= base.total_timesteps:
        return None
    return ASHAScheduler(
        time_attr="timesteps",
        max_t=base.total_timesteps - 1,
        grace_period=grace,
        reduction_factor=3,
        stop_last_trials=False,
    )


def _check_settings(path: Path, settings: Mapping[str, Any]) -> None:
    if not path.exists():
        return
    try:
        saved = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a search's settings ({exc})") from exc
    if saved != json.loads(json.dumps(settings)):
        differ = sorted(k for k in settings if saved.get(k) != json.loads(json.dumps(settings[k])))
        raise ValueError(
            f"{path.parent} holds a search of other settings ({', '.join(differ) or 'keys'}): "
            "use another --out"
        )


def _trial_row(base: Args, result: Any, first: Mapping[str, Any] | None) -> dict[str, Any]:
    metrics = result.metrics or {}
    sampled = {name: result.config[name] for name in SEARCH_SPACES[base.algo]}
    used = trial_args(base, sampled, base.out_dir)
    # The values trained with (PPO's batch capped at the rollout), not the sampled ones.
    config = {
        name: used.net_arch[0] if name == "net_width" else getattr(used, name) for name in sampled
    }
    done = metrics.get("timesteps", 0)
    if result.error is not None:
        status = "error"
    elif done >= base.total_timesteps:
        status = "finished"
    else:
        status = "stopped"  # ASHA's early stop (or no point reported)
    return {
        "trial_id": metrics.get("trial_id") or Path(result.path).name,
        "config": config,
        "success_rate": metrics.get("success_rate", math.nan),
        "median_cycles": metrics.get("median_cycles", math.nan),
        "timesteps": done,
        METRIC: metrics.get(METRIC, math.nan),
        "status": status,
        "defaults": first is not None and sampled == dict(first),
    }


def _write_trials(path: Path, algo: str, rows: Sequence[Mapping[str, Any]]) -> None:
    names = list(SEARCH_SPACES[algo])
    columns = ["trial_id", *names, "success_rate", "median_cycles", "timesteps", METRIC]
    columns += ["status", "defaults"]

    def write(handle: Any) -> None:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(columns)
        for row in sorted(rows, key=lambda r: str(r["trial_id"])):
            values = {**row["config"], **row}
            writer.writerow([values[column] for column in columns])

    write_atomic(path, write)


def _best(rows: Sequence[Mapping[str, Any]], budget: int) -> Mapping[str, Any] | None:
    scored = [row for row in rows if not math.isnan(row[METRIC])]
    full = [row for row in scored if row["timesteps"] >= budget]
    pool = full or scored
    return max(pool, key=lambda row: row[METRIC]) if pool else None


def build_parser(prog: str = PROG) -> argparse.ArgumentParser:
    """The command line: the search's flags, then those of ``nlink-train run`` (the base)."""
    parser = FlagParser(
        prog=prog,
        description=(
            "Search one algorithm's hyperparameters on Ray Tune (Optuna's sampler, ASHA early "
            "stopping on the validation learning curve); write trials.csv and the best trial "
            "as an RL Zoo yaml (best.yml) under --out."
        ),
    )
    search = parser.add_argument_group("search")
    search.add_argument("--out", required=True, metavar="DIR", help="the search directory")
    search.add_argument("--num-samples", type=int, default=20, help="trials (default: 20)")
    search.add_argument("--max-concurrent", type=int, default=2, help="trials at once (default: 2)")
    search.add_argument(
        "--ray-address", default=None, help="a Ray cluster's address (default: a local Ray)"
    )
    search.add_argument(
        "--search-seed", type=int, default=0, help="seed of Optuna's sampler (default: 0)"
    )
    search.add_argument(
        "--grace-points",
        type=int,
        default=2,
        help="curve points before ASHA may stop a trial (default: 2)",
    )
    add_args_flags(parser.add_argument_group("every trial"), exclude=_FIXED_FIELDS)
    return parser


def main(argv: Sequence[str] | None = None, prog: str = PROG) -> int:
    """``nlink-train tune``: parse, search, print where the results are.

    Returns:
        0; 2 on a refused value (one line on stderr, before any trial).
    """
    parser = build_parser(prog)
    ns = parser.parse_args(None if argv is None else list(argv))
    base = args_from(parser, ns, exclude=_FIXED_FIELDS)
    try:
        rows = tune(
            base,
            ns.out,
            num_samples=ns.num_samples,
            max_concurrent=ns.max_concurrent,
            ray_address=ns.ray_address,
            search_seed=ns.search_seed,
            grace_points=ns.grace_points,
        )
    except (ValueError, ArgsError, ImportError, ConnectionError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    out = Path(ns.out)
    print(f"{len(rows)} trials: {out / TRIALS_CSV}")
    if (out / BEST_YML).exists():
        print(f"best: {out / BEST_YML}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
