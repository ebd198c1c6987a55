"""``nlink-eval``: the command line of the paper's evaluation and of the policy evaluation.

``nlink-eval paper [--out DIR] [--workers K] [--resume] [--quick] [--targets K]`` runs the
paper's grid (:data:`baselines.evaluation.grid.PAPER_GRID`, or
:data:`~baselines.evaluation.grid.QUICK_GRID` with ``--quick``), then the distribution study
(:mod:`baselines.evaluation.distribution`), through :func:`baselines.evaluation.runner.run_paper`
and writes

* ``DIR/results.csv``: one row per solve (columns
  :data:`baselines.evaluation.results_csv.CSV_COLUMNS`), appended and flushed as each solve
  finishes, so an interrupted run loses nothing;
* ``DIR/distribution.csv``: the distribution study (columns
  :data:`baselines.evaluation.distribution.DISTRIBUTION_COLUMNS`): per method, step and n the cycles
  over ``--targets`` random targets (success rate, median, IQR, p90), where each paper point falls
  among them, and its spread when moved by 1e-9; appended one size n at a time;
* ``DIR/report.md``: the paper's Tables 1-4 with our numbers, the agreement on reached / not
  reached, the shape study, the distribution study, the paper's claims against our numbers (on
  the three points and on the distribution) and the comparators;
* ``DIR/figures/*.png``: the paper's Fig. 2-8, a comparator figure and the distribution's.

The output directory is checked (created and written to) before any solve, and locked: a
second ``nlink-eval paper`` on the same ``DIR`` while one runs exits 2. Ctrl-C exits 130 with
one line saying how many solves were written; ``--resume`` continues. ``--workers`` is capped
at the available cores (with a warning); it is also the thread count of the distribution
study, which without it uses every available core (the paper's solves then run in this one
process, as their times are measured one by one).

``nlink-eval policies`` runs the baseline policies (and, if given, an SB3 PPO model) through
``gymnasium.make("NLinkChain-v0", ...)`` on the same seeded episodes, the test split's unless
``--split validation`` or ``--seed K`` says otherwise
(:func:`baselines.evaluation.policy_eval.run_policies`). ``--ppo`` takes a run directory or its
``model.zip``; the run's ``config.json`` sets ``--n-links``, ``--max-step-deg``,
``--action-mode`` and ``--schedule`` (a flag that differs exits 2 before any episode).
``--animate`` writes GIFs of the first episode (:mod:`baselines.evaluation.animate`). Its rows
are appended to ``policies.csv`` as each episode ends: Ctrl-C exits 130 with one line, a full
disk exits 1 with one line, and either way the file holds the finished episodes' rows whole.

Both commands are also ``python -m baselines.evaluation.cli``, and :func:`main` takes the same
arguments from Python.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import math
import sys
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from baselines.evaluation.episode_split import DEFAULT_SPLIT
from baselines.evaluation.grid import DEFAULT_TARGETS, QUICK_TARGETS
from baselines.evaluation.learned_study import DEFAULT_LEARNED_TARGETS
from baselines.evaluation.lock import refuse_symlink_loop
from baselines.evaluation.policy_eval import (
    DEFAULT_POLICIES_OUT,
    MAX_EPISODES,
    PPO_WARNING,
    SettingsError,
    run_policies,
)
from baselines.evaluation.runner import (
    DEFAULT_PAPER_OUT,
    OutputBusyError,
    PaperInterrupted,
    SolveError,
    run_paper,
)
from chain_env.constants import MAX_CYCLES_PER_LINK
from chain_env.splits import SPLIT_NAMES, TEST, VALIDATION

__all__ = ["build_parser", "main"]


class _DefaultsFormatter(argparse.HelpFormatter):
    """Help that shows every flag's default: ``(default: ...)`` where the text does not say it."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if action.required:
            return f"{text} (required)"
        if "default" in text or action.default is argparse.SUPPRESS or not action.option_strings:
            return text
        if action.nargs == 0:  # a switch
            return f"{text} (default: {'on' if action.default else 'off'})"
        return f"{text} (default: {action.default})"


def _int_at_least(minimum: int, maximum: int | None = None) -> Callable[[str], int]:
    """An argparse ``type`` accepting integers >= ``minimum`` (and <= ``maximum``)."""
    wanted = f">= {minimum}" if maximum is None else f"in {minimum}..{maximum}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = minimum - 1
        if value < minimum or (maximum is not None and value > maximum):
            raise argparse.ArgumentTypeError(f"must be an integer {wanted}, got {text!r}")
        return value

    return parse


_positive_int = _int_at_least(1)
_nonnegative_int = _int_at_least(0)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def _add_paper_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "paper",
        formatter_class=_DefaultsFormatter,
        help="run the paper's grid and write results.csv, report.md and figures",
        description=(
            "Run the grid of Trebuna and Bobovsky (2011): n = 10..100 by 10, max step 1/10/100 "
            "degrees, CCD and iCCD on points 1-3 and paths 1-3, the comparators (jt, dls, "
            "fabrik, two_joint) on the points, then the shape study (n = 100, point 2, "
            "1/90/180 degrees); then the distribution study: CCD and iCCD on --targets seeded "
            "random targets per cell and on each paper point moved by 1e-9 in 100 directions. "
            "Writes DIR/results.csv (one row per solve, appended as each finishes), "
            "DIR/distribution.csv (one size n at a time), DIR/report.md and DIR/figures/*.png."
        ),
    )
    parser.add_argument(
        "--out",
        "--out-dir",
        dest="out",
        type=Path,
        default=DEFAULT_PAPER_OUT,
        metavar="DIR",
        help=f"output directory (default: {DEFAULT_PAPER_OUT})",
    )
    parser.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        metavar="K",
        help=(
            "solver processes (spawn) for the paper's solves, 1 solving in this process "
            "(default: 1), and threads of the distribution study's compiled batches (default: "
            "every available core); at most the cores available (more warns and uses that "
            "many). With several, the solves' times are measured while they share the cores"
        ),
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help=(
            "keep the rows of an existing DIR/results.csv and run only the missing solves "
            "(keyed on method, task, index, max step, n); a line cut short, unparsable or "
            "impossible, or run under other settings, is dropped and its solve run again; "
            "without --resume an existing results.csv is REPLACED"
        ),
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="a small grid (n = 10, 20; shape study at n = 20) with the same outputs",
    )
    parser.add_argument(
        "--targets",
        type=_nonnegative_int,
        default=None,
        metavar="K",
        help=(
            "random targets per cell (method, max step, n) of the distribution study (default: "
            f"{DEFAULT_TARGETS}, with --quick {QUICK_TARGETS}); 0 skips the study (then "
            "distribution.csv holds no rows, or with --resume is left as it is)"
        ),
    )
    parser.add_argument(
        "--learned",
        action="store_true",
        help=(
            "also evaluate the shipped learned cyclic policy (baselines/data/learned) with its "
            "compiled solver on the paper's points and paths, every n and every max step of "
            "the grid it supports (the others are listed as not evaluated), into "
            "DIR/learned.csv (appended as each solve ends; --resume applies), and in the "
            "distribution study (method 'learned' rows of distribution.csv, on the first "
            "--learned-targets targets of each cell; solved again on every run, as "
            "distribution.csv names no policy), and add its rows to report.md's tables and "
            "claims; a policy whose files are missing or that fits none of the grid exits 2 "
            "before any solve"
        ),
    )
    parser.add_argument(
        "--learned-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="evaluate the exported policy in DIR instead of the shipped one (implies --learned)",
    )
    parser.add_argument(
        "--learned-targets",
        type=_nonnegative_int,
        default=None,
        metavar="K",
        help=(
            "with --learned: the first K random targets of each distribution cell solved by the "
            "learned policy (the same targets as CCD's and iCCD's, paired), and the first "
            "min(K, 100) moved copies of each paper point (default: "
            f"{DEFAULT_LEARNED_TARGETS}; at most --targets); 0 skips the learned study rows. "
            "The learned kernel is far slower per cycle than CCD's and a target it misses runs "
            "to the cap: K bounds its time"
        ),
    )
    parser.add_argument(
        "--no-progress",
        action="store_true",
        help="hide the progress (a bar on a terminal, else a line per tenth of the work)",
    )
    parser.set_defaults(handler=functools.partial(_paper_command, parser))


@contextlib.contextmanager
def _warnings_as_lines(prog: str) -> Iterator[None]:
    """Show warnings as one ``prog: warning: ...`` line on stderr (no source line)."""

    def show(message: Any, category: Any, filename: Any, lineno: Any, *rest: Any) -> None:
        print(f"{prog}: warning: {message}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield


_MAX_NOTES = 10


def _paper_command(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    prog = "nlink-eval paper"
    try:
        with _warnings_as_lines(prog):
            run = run_paper(
                args.out,
                workers=1 if args.workers is None else args.workers,
                resume=args.resume,
                quick=args.quick,
                progress=not args.no_progress,
                targets=args.targets,
                study_workers=args.workers,
                learned=args.learned,
                learned_dir=args.learned_dir,
                learned_targets=args.learned_targets,
            )
    except ValueError as exc:  # bad arguments or output paths: nothing was solved
        parser.error(str(exc))
    except OutputBusyError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except SolveError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        print("the finished rows are kept; rerun with --resume to continue", file=sys.stderr)
        return 1
    except PaperInterrupted as exc:
        print(f"{prog}: {exc}; rerun with --resume to continue", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print(f"{prog}: interrupted before any solve", file=sys.stderr)
        return 130
    except OSError as exc:  # the disk filled up, a file vanished...: no traceback
        print(f"{prog}: error: {exc}", file=sys.stderr)
        print("the finished rows are kept; rerun with --resume to continue", file=sys.stderr)
        return 1
    _print_dropped("results.csv", "the grid's solves", run.dropped_lines, run.dropped)
    _print_dropped("distribution.csv", "the grid's units", run.distribution_dropped_lines)
    print(
        f"{run.computed} solves run, {run.resumed} resumed, in {run.wall_s:.1f} s\n"
        f"distribution: {run.units_computed} of {run.units_computed + run.units_resumed} "
        f"sizes run, {run.units_resumed} resumed ({len(run.distribution_rows)} rows)\n"
        f"results: {run.results}\ndistribution: {run.distribution}\nreport:  {run.report}\n"
        f"figures: {len(run.figures)} PNG files in {run.report.parent / 'figures'}"
    )
    if run.lost:
        return _rows_lost(prog, f"{run.lost} of the {run.computed + run.lost}", run.results)
    if run.distribution_lost:
        return _rows_lost(prog, f"{run.distribution_lost} of the", run.distribution)
    if run.learned is not None:
        return _paper_learned_lines(prog, run)
    return 0


def _paper_learned_lines(prog: str, run: Any) -> int:
    """Print what ``--learned`` did; 1 if rows it wrote went missing, else 0."""
    _print_dropped("learned.csv", "the policy's solves", run.learned_dropped_lines)
    skipped = "; ".join(run.learned_not_evaluated)
    print(
        f"learned: {run.learned_computed} solves run, {run.learned_resumed} resumed "
        f"({len(run.learned_rows)} rows, policy {run.learned_identity})"
        + (f"; not evaluated: {skipped}" if skipped else "")
        + f"\nlearned: {run.learned}"
    )
    if run.learned_lost:
        return _rows_lost(prog, f"{run.learned_lost} of the", run.learned)
    return 0


def _print_dropped(file: str, redone: str, notes: Sequence[str], count: int | None = None) -> None:
    """Say which lines of the old ``file`` a resume dropped (the first :data:`_MAX_NOTES`)."""
    count = len(notes) if count is None else count
    if not count:
        return
    print(f"dropped {count} line(s) of the old {file} ({redone} among them were run again):")
    for note in notes[:_MAX_NOTES]:
        print(f"  {note}")
    if count > _MAX_NOTES:
        print(f"  ... and {count - _MAX_NOTES} more")


def _rows_lost(prog: str, share: str, path: Any) -> int:
    """Report rows this run wrote that ``path`` no longer holds (another writer); return 1."""
    print(
        f"{prog}: error: {share} rows this run wrote are not in {path}: another process changed "
        "it during the run; rerun with --resume to recompute them",
        file=sys.stderr,
    )
    return 1


_POLICY_FLAGS = {
    "n_links": "--n-links",
    "max_step_deg": "--max-step-deg",
    "action_mode": "--action-mode",
    "schedule": "--schedule",
}
"""The flag of each setting a PPO run fixes
(:data:`baselines.evaluation.policy_eval.RUN_SETTINGS`)."""


def _add_policies_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "policies",
        formatter_class=_DefaultsFormatter,
        help="run the baseline policies (and a PPO model, the learned policy) on seeded episodes",
        description=(
            "Run CCDPolicy, ICCDPolicy (and the comparator policies that fit the action mode) "
            "and optionally an SB3 PPO model and the learned policy through "
            "gymnasium.make('NLinkChain-v0') on the same episodes, by default the test split's "
            f"(reset(seed={TEST.first_seed} + e), random targets; --split validation: "
            f"{VALIDATION.first_seed} + e; --seed K: K + e), up to the cap, and pairs each with "
            "CCD on the same episodes (median cycle ratio, share of episodes won, bootstrap "
            "CIs). Writes DIR/policies.csv (one row per policy and episode, its split named) "
            "and DIR/policies.md, and with --animate DIR/animations/*.gif. With --ppo, "
            "the run's config.json (beside the model) sets --n-links, --max-step-deg, "
            "--action-mode and --schedule: each may be left out, and one that differs from the "
            "run's is refused (exit 2) before any episode; without a config.json they are "
            "required. --learned (or --learned-dir) adds the learned policy, in cyclic mode "
            "with its own schedule; settings it does not support exit 2 before any episode."
        ),
    )
    run_default = "default: the --ppo run's config.json"
    required = "required unless the --ppo run's config.json gives it"
    parser.add_argument(
        "--n-links",
        type=_positive_int,
        default=None,
        metavar="N",
        help=f"links of the chain ({required})",
    )
    parser.add_argument(
        "--max-step-deg",
        type=_positive_float,
        default=None,
        metavar="S",
        help=f"largest joint move per step [deg] ({required})",
    )
    parser.add_argument(
        "--split",
        choices=SPLIT_NAMES,
        default=DEFAULT_SPLIT,
        help=(
            "the episodes: the held-out test split (what every reported number uses) or the "
            "validation split (what choosing uses); docs/semantics.md, 'Evaluation protocol'"
        ),
    )
    parser.add_argument(
        "--episodes",
        type=_int_at_least(1, MAX_EPISODES),
        default=None,
        metavar="E",
        help=(
            f"episodes per policy, 1..{MAX_EPISODES} (default: the split's, "
            f"{TEST.default_episodes} test, {VALIDATION.default_episodes} validation; each "
            "row is appended to policies.csv as its episode ends; Ctrl-C keeps the finished "
            "ones)"
        ),
    )
    parser.add_argument(
        "--seed",
        type=_nonnegative_int,
        default=None,
        metavar="K",
        help=(
            "episode e is reset(seed=K + e) instead of the split's (the same episodes for "
            "every policy; labelled with the split holding them, else 'custom')"
        ),
    )
    parser.add_argument(
        "--action-mode",
        choices=("joints", "cyclic"),
        default=None,
        help=f"{run_default}; cyclic without --ppo; required with a --ppo that has none",
    )
    parser.add_argument(
        "--max-cycles",
        type=_positive_int,
        default=None,
        metavar="C",
        help=f"cap in env steps per episode (default: {MAX_CYCLES_PER_LINK} * n)",
    )
    parser.add_argument(
        "--ppo",
        type=Path,
        default=None,
        metavar="PATH",
        help=(
            "an nlink-train ppo run directory, or an SB3 PPO model.zip, to evaluate too. "
            "WARNING: SB3 zips are unpickled, which runs code: give only a model you trained "
            "yourself. A run trained with --normalize (vecnormalize.pkl) is refused: use "
            "train.evaluate.evaluate_run"
        ),
    )
    parser.add_argument(
        "--schedule",
        "--ppo-schedule",
        dest="schedule",
        choices=("ccd", "iccd"),
        default=None,
        help=(
            f"schedule of the PPO model's env in cyclic mode ({run_default}; required "
            "without one); the baselines use their own. --ppo-schedule is its former spelling"
        ),
    )
    parser.add_argument(
        "--learned",
        action="store_true",
        help=(
            "also evaluate the learned policy shipped with the package (policy 'Learned'): "
            "one set of weights for any --n-links it supports, in cyclic mode with its own "
            "schedule; an --n-links, --max-step-deg or --action-mode it does not support "
            "exits 2 before any episode. Combines with --ppo (both run under the same settings)"
        ),
    )
    parser.add_argument(
        "--learned-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help=(
            "evaluate the learned policy exported into DIR (cyclic_shared.json and "
            "cyclic_shared.pt, e.g. a training run's learned/ folder) instead of the shipped "
            "one; implies --learned. Its weights are read as tensors only: nothing is unpickled"
        ),
    )
    parser.add_argument(
        "--animate",
        action="store_true",
        help=(
            "also write a GIF of each policy's first episode (the same target for all) and "
            "one of them side by side: DIR/animations/<policy>.gif, side_by_side.gif"
        ),
    )
    parser.add_argument(
        "--out",
        "--out-dir",
        dest="out",
        type=Path,
        default=DEFAULT_POLICIES_OUT,
        metavar="DIR",
        help=f"output directory (default: {DEFAULT_POLICIES_OUT})",
    )
    parser.add_argument(
        "--no-progress",
        action="store_true",
        help=(
            "hide the progress (a bar over the episodes when stderr is a terminal, else a line "
            "per tenth of the episodes and one per policy as its episodes finish)"
        ),
    )
    parser.set_defaults(handler=functools.partial(_policies_command, parser))


def _policies_command(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    prog = "nlink-eval policies"
    if args.ppo is not None:
        try:
            refuse_symlink_loop(args.ppo, "--ppo")
        except ValueError as exc:
            parser.error(str(exc))
        if not (args.ppo.is_file() or (args.ppo / "model.zip").is_file()):
            parser.error(
                f"--ppo {str(args.ppo)!r} is neither a model file nor a run directory holding "
                "model.zip"
            )
        print(f"warning: {PPO_WARNING}", file=sys.stderr)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="loading an SB3 model")
            run = run_policies(
                args.n_links,
                args.max_step_deg,
                args.episodes,
                args.seed,
                split=args.split,
                action_mode=args.action_mode,
                ppo=args.ppo,
                ppo_schedule=args.schedule,
                out=args.out,
                max_cycles=args.max_cycles,
                animate=args.animate,
                progress=not args.no_progress,
                learned=args.learned,
                learned_dir=args.learned_dir,
            )
    except OutputBusyError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except SettingsError as exc:
        parser.error(exc.describe(_POLICY_FLAGS))
    except ValueError as exc:
        parser.error(str(exc))
    except PaperInterrupted as exc:  # the rows of the finished episodes are in policies.csv
        print(f"{prog}: {exc}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print(f"{prog}: interrupted before any episode", file=sys.stderr)
        return 130
    except OSError as exc:  # the disk filled up...: policies.csv keeps its whole rows
        print(
            f"{prog}: error: {exc}; the finished episodes' rows are kept in "
            f"{args.out / 'policies.csv'}",
            file=sys.stderr,
        )
        return 1
    first = run.summaries[0] if run.summaries else {}
    where = f" of the {first['split']} split from seed {first['first_seed']}" if first else ""
    print(f"{run.episodes} episodes{where}\nresults: {run.csv_path}\nreport:  {run.md_path}")
    if run.gifs:
        print(f"GIFs:    {len(run.gifs)} in {run.gifs['side_by_side'].parent}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``nlink-eval`` parser: one subparser per command (``paper``, ``policies``)."""
    parser = argparse.ArgumentParser(
        prog="nlink-eval",
        formatter_class=_DefaultsFormatter,
        description="Evaluate CCD / iCCD and their comparators: the paper's grid, or policies.",
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_paper_parser(subparsers)
    _add_policies_parser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``nlink-eval`` (and ``python -m baselines.evaluation.cli``).

    Args:
        argv: Arguments without the program name; ``None`` for ``sys.argv[1:]``.

    Returns:
        The exit status (bad arguments exit through :meth:`argparse.ArgumentParser.error`,
        status 2).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    # Each handler is bound to its own subparser, whose error() names the command.
    return int(args.handler(args))


if __name__ == "__main__":
    sys.exit(main())
