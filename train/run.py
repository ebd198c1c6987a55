"""One training run on an NLinkChain id: CleanRL-style, on stable-baselines3 (PPO, A2C, SAC, TD3).

Run it as ``nlink-train run --algo sac --env-id NLinkChain-n10-joints-v0 ...`` (``nlink-train
ppo ...`` and ``python -m train.ppo ...`` are the same with ``--algo ppo``); every flag is a
field of :class:`train.config.Args` and its ``--help`` text is that field's docstring.

What a run does, top to bottom (each step's home in brackets):

1. parse and validate the :class:`~train.config.Args` (a bad value exits with status 2 and
   names its flag) [:mod:`train.config`, :mod:`train.config_cli`], and check that the run
   directory can be written (status 2 and the path otherwise) before anything is built [here];
2. seed ``random``, numpy and torch in one place and pin ``torch_threads`` (1 by default: the
   shared 2-core machines collapse under torch's OpenMP spinning otherwise) [here];
3. build the training vector env (the native batched env through :mod:`train.sb3_vec`, SB3's
   ``DummyVecEnv`` of single envs, which a goal id always uses), with the short training
   horizon (a suite id's own), the optional target curriculum [:mod:`train.curriculum`] and, if
   asked, ``VecNormalize`` [here];
4. build the algorithm's model [:mod:`train.algo_models`], train it, evaluating it on
   validation episodes every ``curve_every`` timesteps into ``curve.csv``
   [:mod:`train.curve`], and write ``DIR/model.zip``, ``DIR/config.json`` and, with
   ``--normalize``, ``DIR/vecnormalize.pkl`` into the run directory ``DIR =
   out_dir/<env_id>__<algo>__<seed>`` [here]; ``config.json``'s ``status`` is ``"training"``
   meanwhile, then ``"trained"``, or ``"failed"`` (exit status 1) / ``"interrupted"``
   (Ctrl-C, exit status 130) with the error;
5. evaluate the policy, CCD and iCCD on the same seeded episodes (the test split by default)
   under the benchmark's cycle cap (``10000 n``, ``docs/semantics.md``) and write
   ``DIR/episodes.csv``, ``DIR/eval.csv``, ``DIR/validation.csv`` and ``DIR/eval.md``
   [:mod:`train.evaluate`, on :mod:`baselines.evaluation.episodes`].

PPO's defaults are the configuration that learns (``docs/ppo.md``); the other algorithms'
are in :data:`train.algos.ALGO_DEFAULTS`.
"""

from __future__ import annotations

import json
import math
import random
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import stable_baselines3
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from baselines.evaluation.lock import prepare_output_dir
from baselines.evaluation.progress import Mode, Progress
from baselines.evaluation.progress import progress_mode as shown_as
from baselines.evaluation.table import write_atomic
from train.algo_models import build_model
from train.algos import policy_label
from train.config import CONFIG_FILE, Args
from train.config_cli import parse_args, split_progress
from train.curriculum import TargetCurriculum, radius_fraction_at
from train.curve import CURVE_CSV, CurveCallback
from train.evaluate import EPISODES_CSV, EVAL_CSV, EVAL_MD, VALIDATION_CSV, evaluate_run
from train.mixed import export_mixed, is_mixed, make_mixed_env
from train.policy import MODEL_FILE, VECNORM_FILE, PPOPolicy
from train.sb3_vec import make_sb3_vec_env
from train.shared import LEARNED_SUBDIR, CCDGainVecEnv, export_run

__all__ = [
    "EXIT_INTERRUPTED",
    "EXIT_TRAINING_FAILED",
    "ProgressCallback",
    "ProgressMode",
    "RunDirError",
    "TrainedRun",
    "main",
    "make_train_env",
    "prepare_run_dir",
    "progress_mode",
    "run_dir_for",
    "seed_everything",
    "train",
]

EXIT_TRAINING_FAILED = 1
"""``nlink-train run``'s status when training raised (the run is marked ``"failed"``)."""
EXIT_INTERRUPTED = 130
"""``nlink-train run``'s status on Ctrl-C (128 + SIGINT; the run is marked ``"interrupted"``)."""


class RunDirError(ValueError):
    """The run directory refuses the run: it holds a model (no ``overwrite``) or is unwritable."""


def run_dir_for(args: Args) -> Path:
    """Run directory ``out_dir/<env_id>__<algo>__<seed>`` (CleanRL's naming, no time stamp)."""
    return Path(args.out_dir) / f"{args.env_id}__{args.algo}__{args.seed}"


def seed_everything(seed: int, torch_threads: int = 1) -> None:
    """The run's one seeding block: ``random``, numpy's legacy global RNG, torch; torch threads."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    torch.set_num_threads(torch_threads)
    torch.backends.cudnn.deterministic = True


class CurriculumCallback(BaseCallback):
    """Raise the curriculum radius with the timesteps done (:func:`radius_fraction_at`)."""

    def __init__(self, args: Args) -> None:
        super().__init__()
        self.args = args

    def _update(self) -> None:
        fraction = radius_fraction_at(
            self.num_timesteps,
            self.args.total_timesteps,
            self.args.curriculum_start,
            self.args.curriculum_fraction,
        )
        self.training_env.env_method("set_radius_fraction", fraction)
        self.logger.record("curriculum/radius_fraction", fraction)

    def _on_training_start(self) -> None:
        self._update()

    def _on_rollout_start(self) -> None:
        self._update()

    def _on_step(self) -> bool:
        return True


ProgressMode = Mode
"""How training progress shows on stderr: a tqdm bar, or one line per tenth of the timesteps."""


def progress_mode(args: Args, progress: bool | None = None) -> ProgressMode | None:
    """How a run shows its training progress on stderr, if at all.

    Args:
        args: The run (its ``progress_bar``).
        progress: ``True`` (``nlink-train run`` without ``--no-progress``): a tqdm bar when
            stderr is a terminal or ``args.progress_bar`` is on, else one line per tenth of
            the timesteps (a log file or a pipe gets no carriage-return redraws). ``False``
            (``--no-progress``): nothing. ``None`` (:func:`train`'s default from Python):
            the bar if ``args.progress_bar``, else nothing.
    """
    if progress is None:
        progress = args.progress_bar
    return shown_as(progress, bar=True if args.progress_bar else None)


class ProgressCallback(BaseCallback):
    """Training progress on stderr, a bar or a line per tenth, and an optional hook.

    The reporter is :class:`baselines.evaluation.progress.Progress` (SB3's own bar needs
    ``rich``, not a dependency). ``on_progress(timesteps)`` is called at the end of every
    rollout (the sweep reports each trial's steps through it).
    """

    def __init__(
        self,
        total_timesteps: int,
        mode: ProgressMode | None,
        on_progress: Callable[[int], None] | None = None,
        label: str = "nlink-train run",
    ) -> None:
        super().__init__()
        self.total_timesteps = total_timesteps
        self.mode = mode
        self.on_progress = on_progress
        self.label = label
        self._progress: Progress | None = None

    def _on_training_start(self) -> None:
        self._progress = Progress(self.label, self.total_timesteps, unit="step", mode=self.mode)

    def _on_step(self) -> bool:
        if self._progress is not None and self.mode == "bar":
            self._progress.advance_to(self.num_timesteps)
        return True

    def _on_rollout_end(self) -> None:
        done = self.num_timesteps
        if self.on_progress is not None:
            self.on_progress(done)
        if self._progress is not None and self.mode == "lines":
            self._progress.advance_to(done)  # a line per tenth, at the end of a rollout

    def _on_training_end(self) -> None:
        if self._progress is not None:
            self._progress.close()
            self._progress = None


def _callbacks(
    args: Args,
    run_dir: Path,
    progress: bool | None = None,
    on_progress: Callable[[int], None] | None = None,
    given: Sequence[BaseCallback] = (),
) -> list[BaseCallback]:
    callbacks: list[BaseCallback] = []
    if args.curriculum == "distance":
        callbacks.append(CurriculumCallback(args))
    if args.curve_every != 0 and not any(isinstance(c, CurveCallback) for c in given):
        callbacks.append(CurveCallback(args, run_dir))  # a caller's own curve replaces it
    mode = progress_mode(args, progress)
    if mode is not None or on_progress is not None:
        # PPO's lines keep the name of its own command; the others name the algorithm.
        label = "nlink-train ppo" if args.algo == "ppo" else f"nlink-train run --algo {args.algo}"
        callbacks.append(ProgressCallback(args.total_timesteps, mode, on_progress, label))
    return callbacks


def make_train_env(args: Args) -> VecEnv:
    """The training ``VecEnv``: short horizon, optional curriculum, optional ``VecNormalize``.

    ``vec_backend="native"`` steps all sub-envs in one batched computation through the SB3
    adapter ``train.sb3_vec``; ``"dummy"`` is SB3's ``DummyVecEnv`` of ``Monitor``-wrapped
    single envs (the reference the adapter is checked against, and a goal id's env: its dict
    observations and ``compute_reward`` are the single env's). A suite id is made by its id,
    so that its settings and horizon are the registration's.
    """
    kwargs = args.env_kwargs(args.train_max_cycles, args.target, args.start)
    curriculum = args.curriculum == "distance"
    if is_mixed(args):  # a mix of n and max steps: always the native env, features observed
        venv = make_mixed_env(args)
    elif args.vec_backend == "native":
        venv = make_sb3_vec_env(
            args.env_id,
            num_envs=args.num_envs,
            seed=args.seed,
            curriculum=args.curriculum_start if curriculum else None,
            **kwargs,
        )
    else:
        if args.is_goal:
            kwargs["max_episode_steps"] = kwargs["max_cycles"]  # the id's TimeLimit, or longer
        venv = make_vec_env(
            f"chain_env:{args.env_id}",
            n_envs=args.num_envs,
            seed=args.seed,
            env_kwargs=kwargs,
            wrapper_class=TargetCurriculum if curriculum else None,
            wrapper_kwargs={"radius_fraction": args.curriculum_start} if curriculum else None,
        )
    if args.features == "shared" and args.action_mode == "cyclic" and not is_mixed(args):
        venv = CCDGainVecEnv(venv, math.radians(args.max_step_deg))
    if (args.normalize or args.normalize_reward) and not is_mixed(args):  # a mix: per group
        venv = VecNormalize(
            venv,
            norm_obs=args.normalize,
            norm_reward=args.normalize_reward,
            gamma=args.gamma,
        )
    return venv


def _versions() -> dict[str, str]:
    return {
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "gymnasium": gymnasium.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
    }


def prepare_run_dir(args: Args) -> Path:
    """Create and check the run directory before anything is built; remove a replaced run.

    It must not hold a model unless ``overwrite``, and must be a writable directory
    (:func:`baselines.evaluation.lock.prepare_output_dir`). Then the files of a replaced run
    are removed.

    Returns:
        The run directory :func:`run_dir_for` names.

    Raises:
        RunDirError: Naming the path, if it holds a model and ``overwrite`` is off, or it cannot
            be created or written (an ``OSError`` such as a read-only or full file system, a
            file in the way, a name too long).
    """
    run_dir = run_dir_for(args)
    try:
        if (run_dir / MODEL_FILE).exists() and not args.overwrite:
            raise RunDirError(f"run directory {run_dir} already holds a model; pass --overwrite")
        prepare_output_dir(run_dir)
        for stale in (
            MODEL_FILE,
            VECNORM_FILE,
            EVAL_CSV,
            EVAL_MD,
            EPISODES_CSV,
            VALIDATION_CSV,
            CURVE_CSV,
        ):
            (run_dir / stale).unlink(missing_ok=True)
    except (OSError, ValueError) as exc:
        if isinstance(exc, RunDirError):
            raise
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise RunDirError(
            f"--out {args.out_dir!r}: cannot write the run directory {str(run_dir)!r} ({reason})"
        ) from exc
    return run_dir


def _write_config(run_dir: Path, args: Args, extra: dict[str, Any]) -> None:
    config = {
        "args": args.to_json(),
        "run_dir": str(run_dir),
        "algo": args.algo,
        "train_max_cycles": args.train_max_cycles,
        "eval_max_cycles": args.benchmark_max_cycles,
        "versions": _versions(),
        **extra,
    }
    # Written whole, then renamed: an interrupt or a full disk never leaves half a config.
    write_atomic(run_dir / CONFIG_FILE, json.dumps(config, indent=2) + "\n")


def _mark_ended(
    run_dir: Path,
    args: Args,
    status: str,
    exc: BaseException,
    model: Any,
    start: float | None,
) -> None:
    """Record in ``config.json`` why training ended early; never masks ``exc``."""
    extra: dict[str, Any] = {
        "status": status,
        "error": {
            "type": type(exc).__name__,
            "message": str(exc),
            "traceback": "".join(traceback.format_exception(exc)),
        },
    }
    if model is not None:
        extra["timesteps"] = int(model.num_timesteps)
    if start is not None:
        extra["train_wall_s"] = round(time.perf_counter() - start, 3)
    try:
        _write_config(run_dir, args, extra)
    except Exception as write_error:  # the disk may be why training failed
        add_note = getattr(exc, "add_note", None)  # Python >= 3.11
        if add_note is not None:
            add_note(f"(could not mark the run {status} in {run_dir / CONFIG_FILE}: {write_error})")


@dataclass(frozen=True)
class TrainedRun:
    """What :func:`train` returns.

    Attributes:
        run_dir: The run directory (``model.zip``, ``config.json``, ...).
        model: The trained SB3 model (``PPO``, ``A2C``, ``SAC``, ``TD3``), still in memory.
        policy: ``model`` with its frozen observation statistics, as
            :func:`train.policy.load_policy` gives.
    """

    run_dir: Path
    model: Any
    policy: PPOPolicy


def train(
    args: Args,
    *,
    progress: bool | None = None,
    on_progress: Callable[[int], None] | None = None,
    callbacks: Sequence[BaseCallback] = (),
) -> TrainedRun:
    """Train ``args.algo`` as configured and save the run.

    Checks the run directory first (:func:`prepare_run_dir`), then writes ``config.json`` with
    ``"status": "training"``, builds the envs and trains, writing the learning curve
    (``curve.csv``, :class:`train.curve.CurveCallback`) unless ``curve_every`` is 0. On success
    it writes ``model.zip``, ``vecnormalize.pkl`` (when ``normalize`` or ``normalize_reward``)
    and ``config.json`` with ``"status": "trained"`` (the arguments, derived caps, library
    versions, training time). If training raises, ``config.json`` says ``"status": "failed"``
    (``"interrupted"`` on ``KeyboardInterrupt``) with the error's type, message and traceback
    under ``"error"``, and the exception propagates; no model is saved.

    Progress shows on stderr as :func:`progress_mode` says for ``progress`` (from Python, by
    default only with ``args.progress_bar``); ``on_progress`` is called with the timesteps done
    at the end of every rollout; ``callbacks`` are more SB3 callbacks, called after the run's
    own (a :class:`~train.curve.CurveCallback` among them replaces the run's, so that a tuner
    reporting the curve's points does not evaluate twice).

    Raises:
        RunDirError: A ``ValueError``: the run directory holds a model and ``overwrite`` is
            off, or it cannot be written. Nothing was built or written then.
    """
    run_dir = prepare_run_dir(args)
    seed_everything(args.seed, args.torch_threads)
    try:
        _write_config(run_dir, args, {"status": "training"})
    except OSError as exc:
        raise RunDirError(
            f"--out {args.out_dir!r}: cannot write {str(run_dir / CONFIG_FILE)!r} "
            f"({exc.strerror or exc})"
        ) from exc
    model = None
    start = None
    try:
        venv = make_train_env(args)
        model = build_model(args, venv, run_dir)
        start = time.perf_counter()
        model.learn(
            total_timesteps=args.total_timesteps,
            callback=[*_callbacks(args, run_dir, progress, on_progress, callbacks), *callbacks],
            tb_log_name="tensorboard",
        )
        wall = time.perf_counter() - start
        model.save(run_dir / MODEL_FILE)
        if is_mixed(args):
            export_mixed(model.policy, run_dir / LEARNED_SUBDIR, args, _provenance(args, model))
        elif args.features == "shared" and args.action_mode == "cyclic":
            export_run(
                model.policy,
                run_dir / LEARNED_SUBDIR,
                schedule=args.schedule,
                max_step_deg=(args.max_step_deg,),
                provenance={
                    "trained_n_links": args.n_links,
                    "seed": args.seed,
                    "timesteps": int(model.num_timesteps),
                    "run": run_dir.name,
                },
            )
        if (args.normalize or args.normalize_reward) and not is_mixed(args):
            venv.save(str(run_dir / VECNORM_FILE))
        vecnormalize = venv if isinstance(venv, VecNormalize) else None
        venv.close()
        _write_config(
            run_dir,
            args,
            {
                "status": "trained",
                "timesteps": int(model.num_timesteps),
                "train_wall_s": round(wall, 3),
                "train_fps": round(model.num_timesteps / wall, 1) if wall > 0 else None,
            },
        )
    except KeyboardInterrupt as exc:
        _discard_partial_run(run_dir)
        _mark_ended(run_dir, args, "interrupted", exc, model, start)
        raise
    except Exception as exc:
        _discard_partial_run(run_dir)
        _mark_ended(run_dir, args, "failed", exc, model, start)
        raise
    return TrainedRun(run_dir, model, PPOPolicy(model, vecnormalize, env_kwargs=_acting(args)))


def _acting(args: Args) -> dict[str, Any]:
    """The env settings a trained model acts in (a goal model needs them to cut its dict)."""
    return {"n_links": args.n_links, "action_mode": args.action_mode}


def _discard_partial_run(run_dir: Path) -> None:
    """Remove what a run that did not finish saved: a model without its ``"trained"`` status."""
    for name in (MODEL_FILE, VECNORM_FILE):
        try:
            (run_dir / name).unlink(missing_ok=True)
        except OSError:
            pass


def _provenance(args: Args, model: Any) -> dict[str, Any]:
    return {
        "trained_n_links": list(args.train_n_links) or [args.n_links],
        "trained_max_step_deg": list(args.train_max_step_deg) or [args.max_step_deg],
        "seed": args.seed,
        "timesteps": int(model.num_timesteps),
        "run": run_dir_for(args).name,
    }


def main(
    argv: Sequence[str] | None = None, prog: str = "nlink-train run", algo: str | None = None
) -> int:
    """Command-line entry: train, save, evaluate; prints the evaluation table.

    Progress shows on stderr (:func:`progress_mode`) unless ``argv`` holds ``--no-progress``.
    ``algo`` given (``nlink-train ppo``), the command has no ``--algo`` flag.

    Returns:
        The exit status: 0; 2 if the run directory refuses the run (it holds a model, or
        ``--out`` cannot be written: checked before anything is built);
        :data:`EXIT_TRAINING_FAILED` (1) if training raised (one line on stderr, the run
        marked ``"failed"`` with the traceback in ``config.json``); :data:`EXIT_INTERRUPTED`
        (130) on Ctrl-C. Bad arguments exit with status 2 (:func:`train.config_cli.parse_args`).
    """
    rest, progress = split_progress(argv)
    args = parse_args(rest, prog, algo)
    run_dir = run_dir_for(args)
    try:
        try:
            run_dir = train(args, progress=progress).run_dir
        except RunDirError as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print(f"{prog}: interrupted; see {run_dir / CONFIG_FILE}", file=sys.stderr)
            return EXIT_INTERRUPTED
        except Exception as exc:
            print(
                f"{prog}: error: training failed with {type(exc).__name__}: {exc} "
                f"({run_dir / CONFIG_FILE} marks the run failed and holds the traceback)",
                file=sys.stderr,
            )
            return EXIT_TRAINING_FAILED
        print(f"saved {run_dir / MODEL_FILE}")
        if args.eval_episodes > 0:
            shown = progress_mode(args, progress) is not None
            if shown:
                print(
                    f"{prog}: evaluating {policy_label(args.algo)}, CCD and iCCD on "
                    f"{args.eval_episodes} episodes "
                    f"(cap {args.benchmark_max_cycles} cycles)",
                    file=sys.stderr,
                    flush=True,
                )
            start = time.perf_counter()
            evaluate_run(run_dir)
            if shown:
                print(
                    f"{prog}: evaluated in {time.perf_counter() - start:.1f} s",
                    file=sys.stderr,
                    flush=True,
                )
            print((run_dir / EVAL_MD).read_text(), end="")
    except KeyboardInterrupt:
        print(f"{prog}: interrupted during the evaluation (the model is saved)", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


if __name__ == "__main__":
    raise SystemExit(main(prog="python -m train.run"))
