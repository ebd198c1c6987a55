"""``train.config``: the Args dataclass, its validation and derived fields, its command line."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import itertools
import json
import math
import re
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest

from chain_env.constants import MAX_CYCLES_PER_LINK
from train import cli, config, config_cli
from train.config import Args
from train.config_cli import parse_args, read_run_args


def field_docstrings() -> dict[str, str]:
    """The string literal under each field of Args, read from the source (test side only)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(Args)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, following in itertools.pairwise(body):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(following, ast.Expr)
            and isinstance(following.value, ast.Constant)
            and isinstance(following.value.value, str)
        ):
            docs[node.target.id] = inspect.cleandoc(following.value.value)
    return docs


def _squash(text: str) -> str:
    """Text without whitespace, so wrapped help compares to one line."""
    return re.sub(r"\s", "", text)


# --- the command line --------------------------------------------------------------------------


def test_every_field_has_a_docstring() -> None:
    docs = field_docstrings()
    assert sorted(docs) == sorted(f.name for f in dataclasses.fields(Args))
    assert all(docs.values())
    # One line each: argparse rewraps the help, so a line break would not show.
    assert not [name for name, doc in docs.items() if "\n" in doc]


def test_help_lists_every_flag_with_its_docstring_and_exits_zero(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["ppo", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    squashed = _squash(out)
    for name, doc in field_docstrings().items():
        if name == "algo":  # nlink-train ppo is nlink-train run with --algo ppo fixed
            assert "--algo" not in out
            continue
        assert "--" + name.replace("_", "-") in out, name
        assert _squash(doc) in squashed, name
    assert "nlink-train ppo" in out
    # Every flag shows its default, --no-progress included (--algo is not a flag here).
    assert out.count("(default:") == len(dataclasses.fields(Args))
    assert "--no-progress" in out and "--out DIR, --out-dir DIR" in out
    assert "(default:nonegiven)" in squashed and "(default:none)" in squashed


def test_out_and_episodes_are_the_other_commands_spellings_with_the_old_ones_kept() -> None:
    for out, episodes in (("--out", "--episodes"), ("--out-dir", "--eval-episodes")):
        args = parse_args([out, "elsewhere", episodes, "7"])
        assert (args.out_dir, args.eval_episodes) == ("elsewhere", 7)
    assert config_cli.flag_of("out_dir") == "--out" and config_cli.flag_of("n_links") == "--n-links"
    # --no-progress is the command's, not a setting of the run.
    assert parse_args(["--no-progress"]) == Args()


def test_abbreviations_and_unknown_flags_exit_2_in_one_line(
    capsys: pytest.CaptureFixture[str],
) -> None:
    for argv in (["--n", "3"], ["--bogus"], ["--n-links"]):
        with pytest.raises(SystemExit) as exc:
            parse_args(argv, prog="nlink-train ppo")
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert err.startswith("nlink-train ppo: error: ") and err.count("\n") == 1, err
        assert argv[0] in err


def test_negative_numbers_are_values() -> None:
    assert parse_args(["--log-std-init", "-1e-3"]).log_std_init == -1e-3
    assert parse_args(["--log-std-init", "-2"]).log_std_init == -2.0


def test_defaults_of_the_parser_are_the_dataclass_defaults() -> None:
    assert parse_args([]) == Args()


def test_flags_parse_to_typed_fields() -> None:
    args = parse_args(
        ["--net-arch", "32", "8", "--no-normalize", "--target-kl", "none", "--gamma", "0.5"]
    )
    assert args.net_arch == (32, 8)
    assert args.normalize is False
    assert args.target_kl is None
    assert args.gamma == 0.5
    assert parse_args(["--eval-max-cycles", "77"]).eval_max_cycles == 77


@pytest.mark.parametrize("spelling", ["none", "None", "NONE"])
def test_optional_numbers_take_none_in_any_case(spelling: str) -> None:
    args = parse_args(
        [
            "--target-kl", "0.1",
            "--train-cycles-per-link", "7",
            "--eval-max-cycles", "9",
            "--target-kl", spelling,
            "--train-cycles-per-link", spelling,
            "--eval-max-cycles", spelling,
        ]
    )  # fmt: skip
    assert (args.target_kl, args.train_cycles_per_link, args.eval_max_cycles) == (None,) * 3
    args = parse_args(["--target-kl", "0.02", "--train-cycles-per-link", "7"])
    assert args.target_kl == 0.02 and args.train_cycles_per_link == 7


def test_booleans_are_flag_pairs() -> None:
    for name in ("normalize", "normalize_reward", "tensorboard", "progress_bar", "overwrite"):
        flag = name.replace("_", "-")
        extra = ["--features", "raw"] if name == "normalize" else []
        assert getattr(parse_args([*extra, f"--{flag}"]), name) is True
        assert getattr(parse_args([f"--{flag}", f"--no-{flag}"]), name) is False


def test_the_readme_and_docs_commands_parse() -> None:
    readme = parse_args(
        "--n-links 5 --max-step-deg 10 --action-mode cyclic --total-timesteps 1000000 "
        "--out-dir runs".split()
    )
    assert (readme.n_links, readme.action_mode, readme.total_timesteps) == (5, "cyclic", 10**6)
    joints = parse_args(
        "--n-links 5 --max-step-deg 10 --action-mode joints --curriculum distance "
        "--total-timesteps 2000000 --out runs/n5_joints --vec-backend dummy".split()
    )
    assert joints.curriculum == "distance" and joints.vec_backend == "dummy"
    assert parse_args(["--n-links=4"]).n_links == 4


def test_training_horizon_defaults_per_mode() -> None:
    assert Args(n_links=4).train_max_cycles == 200
    assert Args(n_links=4, action_mode="cyclic").train_max_cycles == 400
    assert Args(n_links=4, train_cycles_per_link=7).train_max_cycles == 28
    with pytest.raises(ValueError, match="train_cycles_per_link"):
        Args(train_cycles_per_link=0)


def test_evaluation_cap_is_the_benchmark_cap() -> None:
    assert Args(n_links=4).benchmark_max_cycles == MAX_CYCLES_PER_LINK * 4
    assert Args(n_links=4, eval_max_cycles=9).benchmark_max_cycles == 9


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--n-links", "0"], "n_links"),
        (["--n-links", "two"], "--n-links"),
        (["--action-mode", "torque"], "--action-mode"),
        (["--env-id", "pkg.module:Evil"], "--env-id"),
        (["--gamma", "1.5"], "gamma"),
        (["--learning-rate", "nan"], "learning_rate"),
        (["--net-arch", "0"], "net_arch"),
        (["--batch-size", "99999"], "batch_size"),
        (["--features", "kinematic", "--normalize"], "normalize"),
        (["--curriculum", "distance", "--target", "point1"], "curriculum"),
        (["--target-kl", "nope"], "--target-kl"),
        (["--normalize", "true"], "true"),
    ],
)
def test_bad_values_exit_with_status_2_naming_them(
    argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["ppo", *argv])
    assert exc.value.code == 2
    assert needle in capsys.readouterr().err


def test_unknown_algorithm_exits_with_status_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["dqn"])
    assert exc.value.code == 2
    assert "dqn" in capsys.readouterr().err


def test_args_raise_value_error_naming_the_field() -> None:
    with pytest.raises(ValueError, match="num_envs"):
        Args(num_envs=0)
    with pytest.raises(ValueError, match="schedule"):
        Args(schedule="random")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_step_deg"):
        Args(max_step_deg=math.inf)
    with pytest.raises(ValueError, match="normalize"):
        Args(normalize=1)  # type: ignore[arg-type]


def test_rollout_not_a_multiple_of_batch_size_warns() -> None:
    with pytest.warns(UserWarning, match="batch_size"):
        Args(num_envs=3, n_steps=100, batch_size=64)


def test_json_round_trip(tmp_path: Path) -> None:
    args = Args(n_links=4, net_arch=(8, 4), target_kl=0.05, out_dir=str(tmp_path))
    saved = json.loads(json.dumps(args.to_json()))
    assert saved["net_arch"] == [8, 4]
    assert Args.from_json(saved) == args
    with pytest.raises(ValueError, match="unknown"):
        Args.from_json({**saved, "bogus": 1})
    (tmp_path / config.CONFIG_FILE).write_text(json.dumps({"args": saved}))
    assert read_run_args(tmp_path) == args
    with pytest.raises(ValueError, match="not a run directory"):
        read_run_args(tmp_path / "missing")


@pytest.mark.subprocess
def test_module_entry_point_runs() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "train.ppo", "--help"], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0
    assert "--total-timesteps" in done.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "train.ppo", "--n-links", "-3"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert bad.returncode == 2
    assert "n_links" in bad.stderr


@pytest.mark.subprocess
def test_the_cli_works_without_the_sources() -> None:
    """Where inspect cannot read the source (a zip import), flags parse; help only loses text."""
    script = textwrap.dedent(
        """
        import contextlib, inspect, io

        def no_source(obj):
            raise OSError("could not get source code")

        inspect.getsource = inspect.getsourcelines = no_source
        from train.config_cli import parse_args

        args = parse_args(["--n-links", "4", "--target-kl", "none", "--net-arch", "8", "8"])
        assert (args.n_links, args.target_kl, args.net_arch) == (4, None, (8, 8)), args
        out = io.StringIO()
        try:
            with contextlib.redirect_stdout(out):
                parse_args(["--help"])
        except SystemExit as exc:
            assert exc.code == 0, exc.code
        assert "--total-timesteps" in out.getvalue()
        assert "Number of links" not in out.getvalue()
        print("ok")
        """
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"


# --- bounds and hostile input (docs/decisions.md) ----------------------------------------------


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["--num-envs", "1000000000"], "--num-envs"),
        (["--num-envs", str(config.MAX_NUM_ENVS + 1)], "--num-envs"),
        (["--n-links", str(10**30)], "--n-links"),
        (["--n-links", str(config.MAX_N_LINKS + 1)], "--n-links"),
        (["--n-steps", str(2**62)], "--n-steps"),
        (["--batch-size", str(2**63)], "--batch-size"),
        (["--total-timesteps", str(10**30)], "--total-timesteps"),
        (["--n-epochs", str(10**12)], "--n-epochs"),
        (["--torch-threads", str(10**9)], "--torch-threads"),
        (["--eval-episodes", str(10**12)], "--eval-episodes"),
        (["--eval-max-cycles", str(2**63)], "--eval-max-cycles"),
        (["--train-cycles-per-link", str(2**63)], "--train-cycles-per-link"),
        (["--train-cycles-per-link", str(2**31 // 5 + 1)], "--train-cycles-per-link"),
        (["--seed", "-1"], "--seed"),
        (["--seed", str(2**32)], "--seed"),
        (["--eval-seed", "-5"], "--eval-seed"),
        (["--eval-seed", str(2**70)], "--eval-seed"),
        (["--verbose", "3"], "--verbose"),
        (["--verbose", "-1"], "--verbose"),
        (["--max-step-deg", "nan"], "--max-step-deg"),
        (["--max-step-deg", "1e-300"], "--max-step-deg"),
        (["--learning-rate", "inf"], "--learning-rate"),
        (["--gamma", "-inf"], "--gamma"),
        (["--clip-range", "1e308"], "--clip-range"),
        (["--ent-coef", "nan"], "--ent-coef"),
        (["--vf-coef", "1e999"], "--vf-coef"),
        (["--max-grad-norm", "-0.0"], "--max-grad-norm"),
        (["--target-kl", "nan"], "--target-kl"),
        (["--log-std-init", "inf"], "--log-std-init"),
        (["--curriculum-start", "nan"], "--curriculum-start"),
        (["--net-arch", str(10**9)], "--net-arch"),
        (["--net-arch", *["8"] * 17], "--net-arch"),
        (["--net-arch", "1.5"], "--net-arch"),
        (["--out-dir", "a\0b"], "--out-dir"),
        (["--out-dir", ""], "--out-dir"),
        (["--schedule", "random"], "--schedule"),
        (["--vec-backend", "subproc"], "--vec-backend"),
        (["--n-steps", str(2**20), "--num-envs", str(2**10)], "--n-steps"),
        (["--n-links", "1000", "--num-envs", "4096"], "--n-steps"),
    ],
)
def test_hostile_values_exit_2_naming_the_flag_without_a_traceback(
    argv: list[str], flag: str, capsys: pytest.CaptureFixture[str]
) -> None:
    # parse_args, not cli.main: a value that wrongly passed would start a training run.
    with pytest.raises(SystemExit) as exc:
        parse_args(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert flag in err, err
    assert "Traceback" not in err


def test_validation_errors_name_the_flag_and_the_field(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        parse_args(["--num-envs", "1000000000"], prog="nlink-train ppo")
    err = capsys.readouterr().err
    assert err.startswith("nlink-train ppo: error: argument --num-envs: num_envs must be")
    assert err.count("\n") == 1  # one line
    with pytest.raises(config.ArgsError) as caught:
        Args(num_envs=10**9)
    assert caught.value.field == "num_envs" and isinstance(caught.value, ValueError)


@pytest.mark.parametrize(("name", "bounds"), sorted(config.INT_BOUNDS.items()))
def test_integer_bounds_are_inclusive(name: str, bounds: tuple[int, int]) -> None:
    low, high = bounds
    # Settings that let each bound be reached alone (the rollout and cycle caps are separate);
    # an off-policy field is SAC's (TD3's policy_delay).
    off_policy = {"buffer_size", "learning_starts", "train_freq", "gradient_steps"}
    roomy: dict[str, object] = {"n_links": 1, "n_steps": 1, "num_envs": 2, "batch_size": 2}
    if name in off_policy | {"n_sampled_goal", "policy_delay"}:
        roomy = {"n_links": 1, "algo": "td3" if name == "policy_delay" else "sac"}
    fits = {"n_steps": {"num_envs": 2}, "num_envs": {"n_steps": 2}}.get(name, {})
    # batch_size's effective upper bound is one rollout (test_batch_size_is_at_most_a_rollout).
    for value in (low,) if name == "batch_size" else (low, high):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            Args(**{**roomy, **fits, name: value})
    for value in (low - 1, high + 1):
        with warnings.catch_warnings(), pytest.raises(ValueError, match=name):
            warnings.simplefilter("ignore")
            Args(**{**roomy, **fits, name: value})


def test_batch_size_is_at_most_a_rollout() -> None:
    assert Args(n_steps=64, num_envs=4, batch_size=256).batch_size == 256
    with pytest.raises(ValueError, match="batch_size 257 exceeds the rollout size n_steps"):
        Args(n_steps=64, num_envs=4, batch_size=257)


def test_every_bound_is_in_its_field_docstring() -> None:
    docs = field_docstrings()
    spelled = {
        2**32 - 1: "2**32 - 1",
        2**31 - 1: "2**31 - 1",
        2**20: "2**20",
        2**16: "65536",
        10**12: "10**12",
        10**8: "10**8",
    }
    for name, (_, high) in config.INT_BOUNDS.items():
        if name in ("batch_size",):
            assert "n_steps * num_envs" in docs[name]
            continue
        assert spelled.get(high, str(high)) in docs[name], name
    for name, (_, high, _) in config.FLOAT_BOUNDS.items():
        assert f"{high:g}" in docs[name], name
    assert "2**20" in docs["n_steps"] and "2**30" in docs["n_steps"]
    assert f"{config.MAX_HIDDEN_LAYERS}" in docs["net_arch"]
    assert f"{config.MAX_HIDDEN_SIZE}" in docs["net_arch"]


def test_rollout_buffer_is_bounded_in_values() -> None:
    per_step = Args(n_links=10).rollout_values_per_step
    assert per_step == 2 * 10 + 8 + 10 + 6  # observation, action, six scalars
    assert Args(n_links=10, action_mode="cyclic").rollout_values_per_step == 2 * 10 + 8 + 12 + 1 + 6
    steps = config.MAX_ROLLOUT_VALUES // per_step // 64  # over 64 envs: n_steps in bounds
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        Args(n_links=10, num_envs=64, n_steps=steps)
        with pytest.raises(ValueError, match=r"rollout buffer.*n_steps \* num_envs"):
            Args(n_links=10, num_envs=64, n_steps=steps + 1)


def test_hostile_python_values_raise_value_error() -> None:
    for kwargs in (
        {"net_arch": None},
        {"net_arch": 5},
        {"net_arch": "ab"},
        {"action_mode": ["joints"]},
        {"out_dir": None},
        {"out_dir": "\ud800"},
        {"seed": 2.0},
        {"gamma": complex(0.5, 0)},
        {"n_links": np.float64(3)},
    ):
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            Args(**kwargs)  # type: ignore[arg-type]
    args = Args(n_links=np.int64(3), gamma=np.float32(0.5), net_arch=[np.int32(8), 8])
    assert args.net_arch == (8, 8) and type(args.net_arch[0]) is int
    assert type(args.n_links) is int and type(args.gamma) is float
    assert json.loads(json.dumps(args.to_json()))["n_links"] == 3  # plain JSON


def test_read_run_args_refuses_a_broken_config(tmp_path: Path) -> None:
    path = tmp_path / config.CONFIG_FILE
    for text in ("{not json", "[]", '{"args": 3}', '{"args": {"net_arch": 5}}', "\udcff"):
        path.write_text(text, errors="surrogateescape")
        with pytest.raises(ValueError):
            read_run_args(tmp_path)
