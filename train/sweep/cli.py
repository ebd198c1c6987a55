"""``nlink-train sweep``'s command line: the grid's flags, the trainer's flags, and ``main``.

The sweep's own flags (``--env-id`` or ``--n-links``, ``--action-mode``,
``--max-step-deg``; ``--algo``, ``--seed``, ``--total-timesteps``, ``--episodes``,
``--backend``, ``--workers``, ``--ray-address``,
``--out``, ``--no-progress``) and every flag of ``nlink-train ppo`` but those the sweep sets
itself (:data:`train.sweep.settings.SWEEP_FIELDS`; a flag given goes to the algorithms that
read it, :meth:`train.sweep.settings.SweepConfig.settings_of`), built from the same
:class:`train.config.Args` fields (:func:`train.config_cli.add_args_flags`): one parser, one
``--help`` that lists them all with their defaults, and one-line errors that name the flag
(exit status 2).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from chain_env.splits import TEST, VALIDATION
from train.algos import ALGOS
from train.config import Args, ArgsError
from train.config_cli import add_args_flags
from train.dataclass_flags import FlagParser, field_values, flag_names
from train.sweep.driver import SweepResult, run_sweep
from train.sweep.settings import (
    BACKENDS,
    PROG,
    RUNS_DIR,
    SCALE_INSTALL,
    SWEEP_FIELDS,
    BackendUnavailableError,
    RayConnectError,
    SweepBusyError,
    SweepConfig,
    SweepError,
    SweepInterruptedError,
)

__all__ = ["build_parser", "main"]

_DESCRIPTION = (
    "Train and evaluate one nlink-train run per trial of the grid env-id x algo x seed on "
    "suite ids, or n-links x max-step-deg x action-mode x algo x seed on NLinkChain-v0, on a "
    "process pool or a Ray cluster. Writes DIR/runs/<env_id>/<env_id>__<algo>__<seed>/ or "
    "DIR/runs/n<N>__<mode>__<step>deg/NLinkChain-v0__<algo>__<seed>/ (one standard run "
    "directory per trial), DIR/runs.csv (one row per run and length evaluated: settings "
    "and evaluation on the --split episodes, by default the held-out test split, paired with "
    "CCD), DIR/leaderboard.csv and .md (IQM and 95 % stratified-bootstrap CIs over the "
    "seeds per algorithm, rliable), DIR/performance_profile.png, DIR/selection.md (the run "
    "chosen on the runs' validation.csv, never on the reported split), DIR/curves.csv and "
    "DIR/figures/curve__<task>.png (the runs' learning curves over the seeds, CCD beside; "
    "python -m train.curves DIR draws them again). A trainer flag of only some algorithms "
    "(--buffer-size, --n-epochs) goes to those. Rerunning the same command "
    "resumes: finished runs are kept, unfinished ones run again; a run evaluated on other "
    "episodes is refused."
)
_EPILOG = (
    "Exit status: 0; 1 if a trial failed (the others are kept); 2 on bad input, a missing "
    "package, an unreachable Ray cluster, a busy DIR or a damaged run in it (before any "
    "trial, nothing deleted); 130 on Ctrl-C (rerun to resume)."
)

# The parser's dest of each field a SweepConfig, run_sweep or trial error names.
_DESTS = {
    "algo": "algos",
    "env_id": "env_ids",
    "seed": "seeds",
    "action_mode": "action_modes",
    "max_step_deg": "max_step_degs",
    "out_dir": "out",
}

_SWEPT_FLAGS = {
    "overwrite": "a sweep keeps its finished runs: remove a run directory to train it again",
    "progress_bar": "the sweep shows its own progress: use --no-progress to hide it",
}
"""Trainer flags the sweep refuses, and why."""


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def build_parser(prog: str = PROG) -> argparse.ArgumentParser:
    """The parser of ``nlink-train sweep``: the grid's flags, then the trainer's."""
    parser = FlagParser(prog=prog, description=_DESCRIPTION, epilog=_EPILOG)
    grid = parser.add_argument_group("the grid and the sweep")
    add = grid.add_argument
    add("--env-id", dest="env_ids", nargs="+", default=None, metavar="ID",
        help="Suite ids (NLinkChain-n{10,20,50,100}-{joints,cyclic}-v0, "
        "NLinkChainGoal-n{10,20,50,100}-joints-v0): the grid env-id x algo x seed, each id "
        "fixing the chain, its moves and horizon. (default: none: the --n-links grid on "
        "NLinkChain-v0)")  # fmt: skip
    add("--algo", dest="algos", nargs="+", default=["ppo"], metavar="A",
        help=f"Algorithms, of {', '.join(ALGOS)}. (default: ppo)")  # fmt: skip
    add("--n-links", dest="n_links", type=_int, nargs="+", default=None, metavar="N",
        help="Chain lengths on NLinkChain-v0, each 1 to 1000. (default: none; required "
        "without --env-id)")  # fmt: skip
    add("--seed", "--seeds", dest="seeds", type=_int, nargs="+", required=True, metavar="S",
        help="Seeds of the runs, each 0 to 2**32 - 1, no repeats. (required)")  # fmt: skip
    add("--action-mode", dest="action_modes", nargs="+", default=None, metavar="M",
        help="Action modes on NLinkChain-v0: joints and / or cyclic. (default: none; required "
        "without --env-id)")  # fmt: skip
    add("--max-step-deg", dest="max_step_degs", type=_float, nargs="+", default=None,
        metavar="DEG", help="Largest joint moves per step [deg] on NLinkChain-v0. (default: "
        "10)")  # fmt: skip
    add("--total-timesteps", type=_int, required=True, metavar="T",
        help="Training timesteps of every run. (required)")  # fmt: skip
    add("--episodes", "--eval-episodes", dest="eval_episodes", type=_int, default=None,
        metavar="E", help="Evaluation episodes of every run, >= 1. (default: the --split's, "
        f"{TEST.default_episodes} test, {VALIDATION.default_episodes} validation)")  # fmt: skip
    add("--backend", default="local", metavar="{local,ray}",
        help=f"local: a process pool; ray: Ray tasks ({SCALE_INSTALL}). "
        "(default: local)")  # fmt: skip
    add("--workers", type=_int, default=None, metavar="K",
        help="Trials at once; more than the cores only slows each trial. (default: the "
        "available cores, at most the trials to run; with Ray the cluster's CPUs)")  # fmt: skip
    add("--ray-address", default=None, metavar="ADDR",
        help="A running Ray cluster (HEAD:6379, ray://HEAD:10001, or auto); needs --backend "
        "ray. (default: a local Ray instance started for the sweep)")  # fmt: skip
    add("--out", "--out-dir", dest="out", type=Path, required=True, metavar="DIR",
        help="The sweep directory. (required)")  # fmt: skip
    add("--no-progress", action="store_true",
        help="Hide the progress. (default: shown: bars of the trials and their steps when "
        "stderr is a terminal, else a line per finished trial)")  # fmt: skip
    trainer = parser.add_argument_group(
        "the trainer of every trial (nlink-train ppo's flags; see its --help)"
    )
    add_args_flags(trainer, exclude=SWEEP_FIELDS)
    return parser


def _refuse_swept(parser: argparse.ArgumentParser, argv: Sequence[str]) -> None:
    for token in argv:
        if not token.startswith("--"):
            continue
        name = token[2:].split("=", 1)[0].replace("-", "_")
        for field_name in (name, name[3:] if name.startswith("no_") else None):
            if field_name in _SWEPT_FLAGS:
                parser.error(f"argument {token.split('=', 1)[0]}: {_SWEPT_FLAGS[field_name]}")


def _flag_for(parser: argparse.ArgumentParser, field_name: str | None) -> str:
    if field_name is None:
        return ""
    return flag_names(parser, _DESTS.get(field_name, field_name)) or ""


@contextlib.contextmanager
def _warnings_as_lines(prog: str) -> Iterator[None]:
    """Show each distinct warning once, as one ``prog: warning: ...`` line on stderr."""
    seen: set[str] = set()

    def show(message: Any, category: Any, filename: Any, lineno: Any, *rest: Any) -> None:
        text = str(message)
        if text not in seen:
            seen.add(text)
            print(f"{prog}: warning: {text}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = show
        yield


def _check_grid(parser: argparse.ArgumentParser, options: argparse.Namespace) -> None:
    """Refuse a grid of both kinds, or of neither (one line naming the flags, exit 2)."""
    suite_fixed = {"--n-links": options.n_links, "--action-mode": options.action_modes,
                   "--max-step-deg": options.max_step_degs}  # fmt: skip
    if options.env_ids is not None:
        for flag, value in suite_fixed.items():
            if value is not None:
                parser.error(
                    f"argument {flag}: not allowed with argument --env-id (a suite id fixes "
                    "the chain length, the max step and the action mode)"
                )
        return
    lacking = [flag for flag in ("--n-links", "--action-mode") if suite_fixed[flag] is None]
    if lacking:
        parser.error(
            f"the following arguments are required: {', '.join(lacking)} (or --env-id ID ...)"
        )


def _given(options: argparse.Namespace) -> dict[str, Any]:
    """The trainer flags given: the parsed fields that differ from their defaults.

    Not a whole ``Args``: a field left at its default takes each algorithm's own value (a
    ``None`` hyperparameter, :mod:`train.algos`), and one only some algorithms read
    (``--buffer-size``) must not reach the others.
    """
    values = field_values(options, Args, SWEEP_FIELDS)
    defaults = {
        f.name: f.default if f.default is not dataclasses.MISSING else f.default_factory()
        for f in dataclasses.fields(Args)
        if f.name in values
    }
    return {name: value for name, value in values.items() if value != defaults[name]}


def main(argv: Sequence[str] | None = None, prog: str = PROG) -> int:
    """Command-line entry of ``nlink-train sweep``.

    Returns:
        The exit status: 0; 1 if a trial failed (the finished runs are kept and in the
        leaderboard); 2 on bad input, a missing package (Ray, rliable), an unreachable Ray
        cluster, a busy or unwritable ``--out``, a damaged run directory in it, or a finished
        run trained under other settings (all before any trial, nothing deleted); 130 on
        Ctrl-C.
    """
    parser = build_parser(prog)
    tokens = list(sys.argv[1:] if argv is None else argv)
    _refuse_swept(parser, tokens)
    options = parser.parse_args(tokens)
    if options.backend not in BACKENDS:
        parser.error(f"argument --backend: must be one of {BACKENDS}, got {options.backend!r}")
    if options.ray_address is not None and options.backend != "ray":
        parser.error(f"argument --ray-address: needs --backend ray (got {options.backend!r})")
    _check_grid(parser, options)
    try:
        with _warnings_as_lines(prog):
            config = SweepConfig(
                env_ids=tuple(options.env_ids or ()),
                algos=tuple(options.algos),
                n_links=tuple(options.n_links or ()),
                seeds=tuple(options.seeds),
                action_modes=tuple(options.action_modes or ()),
                total_timesteps=options.total_timesteps,
                eval_episodes=options.eval_episodes,
                max_step_degs=tuple(options.max_step_degs or ()),
                trainer=_given(options),
            )
            result = run_sweep(
                config,
                options.out,
                backend=options.backend,
                workers=options.workers,
                ray_address=options.ray_address,
                progress=not options.no_progress,
            )
    except (SweepError, ArgsError) as exc:
        flag = _flag_for(parser, exc.field)
        parser.error(f"argument {flag}: {exc}" if flag else str(exc))
    except (BackendUnavailableError, RayConnectError, SweepBusyError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except SweepInterruptedError as exc:
        print(
            f"{prog}: interrupted: {exc.finished} of {exc.total} runs finished (kept); run the "
            "same command again to resume",
            file=sys.stderr,
        )
        return 130
    except KeyboardInterrupt:
        print(f"{prog}: interrupted before any trial ran", file=sys.stderr)
        return 130
    return _report(result, prog)


def _report(result: SweepResult, prog: str) -> int:
    """Print what the sweep did; its exit status (1 if a trial failed)."""
    print(
        f"{len(result.rows)} of {len(result.rows) + len(result.failed)} runs finished "
        f"({result.kept} kept, {result.computed} run, {result.discarded} unfinished discarded) "
        f"on {result.backend} in {result.wall_s:.1f} s\nruns:        {result.runs_csv}"
    )
    if result.leaderboard is not None:
        print(
            f"leaderboard: {result.leaderboard.md_path}\n"
            f"             {result.leaderboard.csv_path}\n"
            f"figure:      {result.leaderboard.figure}\n"
            f"selection:   {result.selection} (chosen on the validation split)\n"
        )
        print(result.leaderboard.md_path.read_text(encoding="utf-8"), end="")
    if result.curves is not None:
        for note in result.curves.notes:
            print(f"note: curves: {note}")
        print(f"curves:      {result.curves.csv_path}")
        for figure in result.curves.figures:
            print(f"             {figure}")
    if result.outside:
        print(
            f"note: {result.outside} run director{'ies' if result.outside != 1 else 'y'} under "
            f"{result.out / RUNS_DIR} are not of this grid (left as they are, not in runs.csv)"
        )
    if result.failed:
        for label, error in result.failed:
            print(f"{prog}: error: trial {label} failed: {error}", file=sys.stderr)
        print(
            f"{prog}: {len(result.failed)} trial(s) failed (the finished runs are kept); run "
            "the same command again to retry them",
            file=sys.stderr,
        )
        return 1
    return 0
