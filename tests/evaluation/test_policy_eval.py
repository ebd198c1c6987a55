"""``nlink-eval policies``: the baseline policies (and a PPO model) on seeded episodes."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from baselines.evaluation.cli import main
from baselines.evaluation.paired import PAIRED_COLUMNS, paired_stats
from baselines.evaluation.policy_eval import run_policies
from chain_env.splits import TEST, VALIDATION


def test_policies_command_writes_csv_and_markdown(tmp_path, capsys):
    out = tmp_path / "pol"
    argv = ["policies", "--n-links", "5", "--max-step-deg", "20", "--episodes", "3",
            "--seed", "4", "--action-mode", "joints", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    with (out / "policies.csv").open(newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    names = list(dict.fromkeys(r["policy"] for r in rows))
    assert names[:2] == ["CCDPolicy", "ICCDPolicy"] and len(names) >= 3  # + joints comparators
    assert len(rows) == 3 * len(names)
    text = (out / "policies.md").read_text(encoding="utf-8")
    for name in names:
        ok = sum(r["success"] == "True" for r in rows if r["policy"] == name)
        assert f"| {name} | {ok} / 3 (" in text
    assert "over the successful episodes only" in text
    assert str(out / "policies.md") in capsys.readouterr().out


def test_policies_refuses_a_model_trained_with_vecnormalize(tmp_path):
    # The zip alone would be fed unnormalised observations: refuse rather than mis-evaluate.
    model = tmp_path / "model.zip"
    model.write_bytes(b"")
    (tmp_path / "vecnormalize.pkl").write_bytes(b"")
    with pytest.raises(ValueError, match="VecNormalize"):
        run_policies(5, 10.0, 1, 0, ppo=model, out=tmp_path / "out")
    assert not (tmp_path / "out").exists()


# --- a PPO run's settings come from its config.json -------------------------------------------

# One rollout of 2 envs x 64 steps, one epoch, a 16x16 network (tests/train/conftest.py's TINY).
TINY_RUN = ["--n-links", "3", "--total-timesteps", "128", "--num-envs", "2", "--n-steps", "64",
            "--batch-size", "64", "--n-epochs", "1", "--net-arch", "16", "16",
            "--eval-episodes", "0"]  # fmt: skip
# What the runs of the fixture were trained with (not the policies command's defaults).
CYCLIC_RUN = {"n_links": 3, "max_step_deg": 15.0, "action_mode": "cyclic", "schedule": "iccd"}


@pytest.fixture(scope="module")
def ppo_runs(tmp_path_factory) -> dict[str, Path]:
    """Two tiny trained runs: cyclic iCCD at 15 degrees, and the default (joints) mode."""
    pytest.importorskip("stable_baselines3")
    import torch

    from train.config_cli import parse_args
    from train.ppo import train

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("runs")
    cyclic = train(parse_args([*TINY_RUN, "--out-dir", str(root / "cyclic"),
                               "--action-mode", "cyclic", "--schedule", "iccd",
                               "--max-step-deg", "15"]))  # fmt: skip
    joints = train(parse_args([*TINY_RUN, "--out-dir", str(root / "joints")]))
    return {"cyclic": cyclic.run_dir, "joints": joints.run_dir}


def _no_episodes(monkeypatch) -> None:
    from baselines.evaluation import policy_eval

    def no_work(*args, **kwargs):
        raise AssertionError("an episode ran before the settings were checked")

    monkeypatch.setattr(policy_eval, "run_episodes", no_work)
    monkeypatch.setattr(policy_eval, "run_episodes_lockstep", no_work)


def _policy_rows(out) -> list[dict[str, str]]:
    with (out / "policies.csv").open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


@pytest.mark.parametrize("target", ["dir", "zip"])
def test_ppo_is_evaluated_under_its_run_settings(ppo_runs, tmp_path, target):
    run_dir = ppo_runs["cyclic"]
    ppo = run_dir if target == "dir" else run_dir / "model.zip"
    out = tmp_path / "out"
    argv = ["policies", "--episodes", "2", "--seed", "3", "--max-cycles", "20",
            "--ppo", str(ppo), "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    rows = _policy_rows(out)
    assert {r["policy"] for r in rows} == {"CCDPolicy", "ICCDPolicy", "PPO"}
    for row in rows:  # every policy runs on the run's chain, in its mode
        assert (int(row["n_links"]), row["action_mode"]) == (3, "cyclic")
        assert float(row["max_step_deg"]) == pytest.approx(15.0, rel=1e-12)  # degrees(radians)
    assert {r["schedule"] for r in rows if r["policy"] == "PPO"} == {"iccd"}  # not ccd
    text = (out / "policies.md").read_text(encoding="utf-8")
    assert str(run_dir / "config.json") in text and "features kinematic" in text
    # Flags equal to the run's are accepted (--ppo-schedule is the former --schedule).
    again = tmp_path / "again"
    assert main([*argv[:-1], str(again), "--n-links", "3", "--max-step-deg", "15",
                 "--action-mode", "cyclic", "--ppo-schedule", "iccd"]) == 0  # fmt: skip
    untimed = [{k: v for k, v in r.items() if k != "time_s"} for r in _policy_rows(again)]
    assert untimed == [{k: v for k, v in r.items() if k != "time_s"} for r in rows]


def test_a_default_joints_run_is_evaluated_in_joints_mode(ppo_runs, tmp_path):
    # The bug: the default `nlink-train ppo` (joints) under the default `policies` (cyclic)
    # failed with SB3's "Unexpected observation shape" after all the baselines had run.
    out = tmp_path / "out"
    assert main(["policies", "--episodes", "1", "--seed", "0", "--max-cycles", "10",
                 "--ppo", str(ppo_runs["joints"]), "--out", str(out)]) == 0  # fmt: skip
    rows = _policy_rows(out)
    assert {r["action_mode"] for r in rows} == {"joints"}
    assert {"CCDPolicy", "ICCDPolicy", "DLSPolicy", "PPO"} <= {r["policy"] for r in rows}


@pytest.mark.parametrize(
    ("flag", "value", "message"),
    [
        ("--n-links", "4", "--n-links 4 conflicts with the run's n_links 3"),
        ("--max-step-deg", "10", "--max-step-deg 10 conflicts with the run's max_step_deg 15"),
        ("--action-mode", "joints",
         "--action-mode 'joints' conflicts with the run's action_mode 'cyclic'"),
        ("--schedule", "ccd", "--schedule 'ccd' conflicts with the run's schedule 'iccd'"),
        ("--ppo-schedule", "ccd", "--schedule 'ccd' conflicts with the run's schedule 'iccd'"),
    ],
)  # fmt: skip
def test_a_flag_conflicting_with_the_run_exits_2_before_any_episode(
    ppo_runs, tmp_path, capsys, monkeypatch, flag, value, message
):
    _no_episodes(monkeypatch)
    out = tmp_path / "out"
    for ppo in (ppo_runs["cyclic"], ppo_runs["cyclic"] / "model.zip"):
        with pytest.raises(SystemExit) as exit_info:
            main(["policies", "--episodes", "1", "--seed", "0", "--ppo", str(ppo),
                  flag, value, "--out", str(out)])  # fmt: skip
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert message in err
        assert str(ppo_runs["cyclic"] / "config.json") in err and "Traceback" not in err
    assert not out.exists()  # nothing written, not even the directory


def test_several_conflicts_are_named_together(ppo_runs, tmp_path, capsys, monkeypatch):
    _no_episodes(monkeypatch)
    with pytest.raises(SystemExit) as exit_info:
        main(["policies", "--episodes", "1", "--seed", "0", "--ppo", str(ppo_runs["joints"]),
              "--n-links", "5", "--max-step-deg", "10", "--action-mode", "cyclic",
              "--out", str(tmp_path / "out")])  # fmt: skip
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--n-links 5 conflicts with the run's n_links 3" in err
    assert "--action-mode 'cyclic' conflicts with the run's action_mode 'joints'" in err
    assert "--max-step-deg" not in err.split("error:")[1]  # 10 is the run's: no conflict


def test_without_a_config_the_settings_are_required(ppo_runs, tmp_path, capsys, monkeypatch):
    import shutil

    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(ppo_runs["cyclic"] / "model.zip", bare / "model.zip")
    out = tmp_path / "out"
    base = ["policies", "--episodes", "1", "--seed", "0", "--ppo", str(bare), "--out", str(out)]
    with monkeypatch.context() as patch:
        _no_episodes(patch)
        for extra, missing in (
            ([], ["--n-links", "--max-step-deg", "--action-mode", "--schedule"]),
            (["--n-links", "3", "--action-mode", "joints"], ["--max-step-deg"]),
        ):
            with pytest.raises(SystemExit) as exit_info:
                main([*base, *extra])
            assert exit_info.value.code == 2
            err = capsys.readouterr().err
            assert f"{', '.join(missing)} {'is' if len(missing) == 1 else 'are'} required" in err
            assert "config.json" in err
        # Settings the model cannot act in are refused before any episode too.
        with pytest.raises(SystemExit) as exit_info:
            main([*base, "--n-links", "3", "--max-step-deg", "15", "--action-mode", "joints"])
        assert exit_info.value.code == 2
        assert "acts on observations of shape (19,)" in capsys.readouterr().err
        assert not out.exists()
    assert main([*base, "--n-links", "3", "--max-step-deg", "15", "--action-mode", "cyclic",
                 "--schedule", "iccd", "--max-cycles", "5"]) == 0  # fmt: skip
    assert {r["schedule"] for r in _policy_rows(out) if r["policy"] == "PPO"} == {"iccd"}


def test_without_ppo_the_chain_is_required_and_schedule_refused(tmp_path, capsys, monkeypatch):
    _no_episodes(monkeypatch)
    out = tmp_path / "out"
    for extra, words in (
        ([], "--n-links, --max-step-deg are required"),
        (["--n-links", "3"], "--max-step-deg is required"),
        (["--n-links", "3", "--max-step-deg", "10", "--schedule", "iccd"],
         "--schedule sets the PPO model's env only"),
    ):  # fmt: skip
        with pytest.raises(SystemExit) as exit_info:
            main(["policies", "--episodes", "1", "--seed", "0", "--out", str(out), *extra])
        assert exit_info.value.code == 2
        assert words in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"status": "failed"}, "status is 'failed'"),
        ({"args": {"normalize": True}}, "VecNormalize"),
        ({"args": {"n_links": "three"}}, "args.n_links"),
        ({"args": {"schedule": "zigzag"}}, "args.schedule"),
    ],
)
def test_a_config_that_is_not_a_trained_runs_exits_2(
    ppo_runs, tmp_path, capsys, monkeypatch, change, words
):
    import json
    import shutil

    _no_episodes(monkeypatch)
    run = tmp_path / "run"
    shutil.copytree(ppo_runs["cyclic"], run)
    config = json.loads((run / "config.json").read_text())
    config.update({k: v for k, v in change.items() if k != "args"})
    config["args"].update(change.get("args", {}))
    (run / "config.json").write_text(json.dumps(config))
    with pytest.raises(SystemExit) as exit_info:
        main(["policies", "--episodes", "1", "--seed", "0", "--ppo", str(run),
              "--out", str(tmp_path / "out")])  # fmt: skip
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert words in err and str(run / "config.json") in err
    assert not (tmp_path / "out").exists()


def test_a_run_directory_without_a_model_exits_2(tmp_path, capsys):
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(SystemExit) as exit_info:
        main(["policies", "--episodes", "1", "--seed", "0", "--ppo", str(tmp_path),
              "--out", str(tmp_path / "out")])  # fmt: skip
    assert exit_info.value.code == 2
    assert "--ppo" in capsys.readouterr().err


def test_run_policies_names_its_parameters(ppo_runs, tmp_path, monkeypatch):
    from baselines.evaluation.policy_eval import SettingsError

    _no_episodes(monkeypatch)
    with pytest.raises(SettingsError, match="ppo_schedule 'ccd' conflicts") as exc:
        run_policies(None, None, 1, 0, ppo=ppo_runs["cyclic"], ppo_schedule="ccd",
                     out=tmp_path / "out")  # fmt: skip
    assert exc.value.kind == "conflict" and exc.value.fields == (("schedule", "ccd", "iccd"),)


# --- --animate --------------------------------------------------------------------------------


def _gif_frames(path) -> list:
    from PIL import Image

    with Image.open(path) as gif:
        assert gif.format == "GIF"
        frames = []
        for k in range(gif.n_frames):
            gif.seek(k)
            frames.append(np.asarray(gif.convert("RGB")))
    return frames


def _target_pixels(frame) -> set[tuple[int, int]]:
    """The red target ring's pixels in a panel's chain image (below the banner)."""
    from baselines.evaluation.animate import DEFAULT_SIZE

    image = frame[-DEFAULT_SIZE:].astype(int)
    red = (image[..., 0] > 150) & (image[..., 1] < 90) & (image[..., 2] < 90)
    return set(zip(*np.nonzero(red), strict=True))


def test_animate_writes_one_gif_per_policy_and_a_side_by_side(ppo_runs, tmp_path, capsys):
    from baselines.evaluation.animate import DEFAULT_MAX_FRAMES, DEFAULT_SIZE

    out = tmp_path / "out"
    # The untrained PPO runs to the cap: 400 steps are subsampled to at most 150 frames.
    assert main(["policies", "--episodes", "2", "--seed", "5", "--max-cycles", "400", "--ppo",
                 str(ppo_runs["cyclic"]), "--animate", "--out", str(out)]) == 0  # fmt: skip
    assert "GIFs:    4 in" in capsys.readouterr().out
    rows = [r for r in _policy_rows(out) if r["episode"] == "0"]
    names = [r["policy"] for r in rows]
    assert names == ["CCDPolicy", "ICCDPolicy", "PPO"]
    # Seeded identically: the first episode has one target for every policy...
    assert len({(r["target_x"], r["target_y"]) for r in rows}) == 1
    first_frames = {}
    for row in rows:
        frames = _gif_frames(out / "animations" / f"{row['policy']}.gif")
        cycles = int(row["cycles"])
        assert 1 < len(frames) <= min(cycles + 1, DEFAULT_MAX_FRAMES)
        assert frames[0].shape[1] == DEFAULT_SIZE
        first_frames[row["policy"]] = frames[0]
    assert int(rows[2]["cycles"]) == 400 and len(_gif_frames(out / "animations/PPO.gif")) == 150
    # ... and the first frames show it at the same pixels.
    targets = {name: _target_pixels(frame) for name, frame in first_frames.items()}
    assert targets["CCDPolicy"] and targets["CCDPolicy"] == targets["ICCDPolicy"] == targets["PPO"]
    chains = [frame[-DEFAULT_SIZE:] for frame in first_frames.values()]  # below the banners
    for chain in chains[1:]:
        np.testing.assert_array_equal(chain, chains[0])
    side = _gif_frames(out / "animations" / "side_by_side.gif")
    assert len(side) > 1 and side[0].shape[1] > 3 * DEFAULT_SIZE
    assert side[0].shape[0] == first_frames["PPO"].shape[0]
    # The side-by-side starts with the first panel's frame (white where it is white).
    white = first_frames["CCDPolicy"] == 255
    np.testing.assert_array_equal(side[0][:, :DEFAULT_SIZE] == 255, white)


def test_animate_output_is_checked_before_any_episode(tmp_path, capsys, monkeypatch):
    _no_episodes(monkeypatch)
    out = tmp_path / "out"
    (out / "animations").mkdir(parents=True)
    (out / "animations" / "CCDPolicy.gif").mkdir()  # a directory where a GIF goes
    with pytest.raises(SystemExit) as exit_info:
        main(["policies", "--n-links", "3", "--max-step-deg", "10", "--episodes", "1",
              "--seed", "0", "--animate", "--out", str(out)])  # fmt: skip
    assert exit_info.value.code == 2
    assert "CCDPolicy.gif" in capsys.readouterr().err


# --- --learned: the size-generalising learned policy ---------------------------------------------


def _learned_dir(folder: Path, **settings) -> Path:
    """A learned policy with a zero head (CCD's action rule), as ``save_learned`` exports it.

    ``settings`` are :class:`~baselines.learned.LearnedSettings` fields (``max_step_deg=(15.0,)``).
    """
    import math

    torch = pytest.importorskip("torch")
    from baselines.learned import CyclicActor, LearnedSettings, save_learned

    torch.manual_seed(0)
    actor = CyclicActor([16, 16], "tanh", math.radians(10.0))  # load_learned rebinds the step
    torch.nn.init.zeros_(actor.head.weight)
    torch.nn.init.zeros_(actor.head.bias)
    return save_learned(actor, LearnedSettings(net_arch=(16, 16), **settings), folder)


def test_learned_runs_beside_ccd_and_iccd(tmp_path, capsys):
    policy = _learned_dir(tmp_path / "learned")
    out = tmp_path / "out"
    assert main(["policies", "--learned", "--learned-dir", str(policy), "--n-links", "4",
                 "--max-step-deg", "10", "--episodes", "3", "--seed", "2",
                 "--out", str(out)]) == 0  # fmt: skip
    rows = _policy_rows(out)
    assert [r["policy"] for r in rows] == ["CCDPolicy"] * 3 + ["ICCDPolicy"] * 3 + ["Learned"] * 3
    by_policy = {name: [r for r in rows if r["policy"] == name] for name in ("CCDPolicy",
                                                                            "Learned")}  # fmt: skip
    for row in rows:
        assert (row["n_links"], row["action_mode"], row["max_cycles"]) == ("4", "cyclic", "40000")
    assert {r["schedule"] for r in by_policy["Learned"]} == {"ccd"}  # its settings' schedule
    # The same seeded episodes; a zero head is CCD's rule, so it reaches what CCD reaches.
    for learned, ccd in zip(by_policy["Learned"], by_policy["CCDPolicy"], strict=True):
        assert (learned["target_x"], learned["target_y"]) == (ccd["target_x"], ccd["target_y"])
        assert learned["success"] == ccd["success"]
    text = (out / "policies.md").read_text(encoding="utf-8")
    assert "| Learned | " in text and f"Learned = {policy} (schedule ccd" in text


def test_learned_dir_implies_learned_and_its_schedule_is_used(tmp_path):
    policy = _learned_dir(tmp_path / "learned", schedule="iccd")
    run = run_policies(3, 10.0, 2, 0, learned_dir=policy, out=tmp_path / "out", max_cycles=50)
    learned = [r for r in _policy_rows(run.csv_path.parent) if r["policy"] == "Learned"]
    assert len(learned) == 2 and {r["schedule"] for r in learned} == {"iccd"}
    assert run.episodes == 6 and [s["policy"] for s in run.summaries][-1] == "Learned"


@pytest.mark.parametrize(
    ("flags", "settings", "words"),
    [
        (["--n-links", "1"], {"min_links": 2}, "supports n_links 2..1000, got 1"),
        (["--n-links", "6"], {"max_links": 5}, "supports n_links 1..5, got 6"),
        (["--max-step-deg", "5"], {}, "supports max_step_deg 10, got 5"),
        (["--action-mode", "joints"], {}, "acts in 'cyclic' mode, not 'joints'"),
        (["--action-mode", "joints", "--max-step-deg", "5"], {}, "not 'joints'"),
    ],
)  # fmt: skip
def test_settings_the_learned_policy_does_not_support_exit_2_before_any_episode(
    tmp_path, capsys, monkeypatch, flags, settings, words
):
    _no_episodes(monkeypatch)
    policy = _learned_dir(tmp_path / "learned", **settings)
    out = tmp_path / "out"
    given = {"--n-links": "4", "--max-step-deg": "10"}
    given.update(dict(zip(flags[::2], flags[1::2], strict=True)))
    with pytest.raises(SystemExit) as exit_info:
        main(["policies", "--episodes", "1", "--seed", "0", "--learned-dir", str(policy),
              "--out", str(out), *[part for item in given.items() for part in item]])  # fmt: skip
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert words in err and f"learned policy {str(policy)!r}" in err and "Traceback" not in err
    assert not out.exists()


def test_a_missing_or_broken_learned_policy_exits_2(tmp_path, capsys, monkeypatch):
    from baselines.learned import UnsupportedSettingsError

    _no_episodes(monkeypatch)
    out = tmp_path / "out"
    argv = ["policies", "--n-links", "4", "--max-step-deg", "10", "--episodes", "1", "--seed",
            "0", "--out", str(out), "--learned-dir"]  # fmt: skip
    with pytest.raises(SystemExit) as exit_info:
        main([*argv, str(tmp_path / "nowhere")])
    assert exit_info.value.code == 2
    assert "no learned policy file" in capsys.readouterr().err
    broken = _learned_dir(tmp_path / "broken")
    (broken / "cyclic_shared.json").write_text('{"dropout": 0.5}', encoding="utf-8")
    with pytest.raises(SystemExit) as exit_info:
        main([*argv, str(broken)])
    assert exit_info.value.code == 2
    assert "unknown entries ['dropout']" in capsys.readouterr().err
    # In Python: the same refusals, UnsupportedSettingsError for a setting.
    with pytest.raises(UnsupportedSettingsError, match="not 'joints'"):
        run_policies(4, 10.0, 1, 0, action_mode="joints", learned=True,
                     learned_dir=_learned_dir(tmp_path / "ok"), out=out)  # fmt: skip
    assert not out.exists()


def test_learned_runs_beside_a_ppo_model_under_its_run_settings(ppo_runs, tmp_path, capsys,
                                                                monkeypatch):  # fmt: skip
    # The cyclic run: n = 3, 15 degrees, iCCD; the learned policy (15 degrees) acts beside it.
    policy = _learned_dir(tmp_path / "learned", max_step_deg=(15.0,))
    out = tmp_path / "out"
    assert main(["policies", "--episodes", "2", "--seed", "3", "--max-cycles", "30",
                 "--ppo", str(ppo_runs["cyclic"]), "--learned-dir", str(policy),
                 "--out", str(out)]) == 0  # fmt: skip
    rows = _policy_rows(out)
    assert list(dict.fromkeys(r["policy"] for r in rows)) == [
        "CCDPolicy", "ICCDPolicy", "Learned", "PPO"]  # fmt: skip
    assert {(r["n_links"], r["schedule"]) for r in rows if r["policy"] == "Learned"} == {
        ("3", "ccd")}  # fmt: skip
    assert {r["schedule"] for r in rows if r["policy"] == "PPO"} == {"iccd"}
    # A joints-mode run's settings are refused for the learned policy, before the episodes.
    _no_episodes(monkeypatch)
    with pytest.raises(SystemExit) as exit_info:
        main(["policies", "--episodes", "1", "--seed", "0", "--ppo", str(ppo_runs["joints"]),
              "--learned-dir", str(policy), "--out", str(tmp_path / "joints")])  # fmt: skip
    assert exit_info.value.code == 2
    assert "acts in 'cyclic' mode, not 'joints'" in capsys.readouterr().err


def test_the_progress_bar_counts_lockstep_episodes(tmp_path, capsys, monkeypatch):
    from baselines.evaluation import progress

    monkeypatch.setattr(progress, "stderr_is_terminal", lambda: True)
    policy = _learned_dir(tmp_path / "learned")
    run_policies(3, 10.0, 4, 0, learned_dir=policy, out=tmp_path / "out", max_cycles=40,
                 progress=True)  # fmt: skip
    assert "12/12" in capsys.readouterr().err  # CCD, iCCD and Learned: 4 episodes each


def _policies_rows(out: Path) -> list[dict[str, str]]:
    with (out / "policies.csv").open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def test_policies_default_to_the_test_split_and_say_so(tmp_path, capsys):
    out = tmp_path / "pol"
    argv = ["policies", "--n-links", "3", "--max-step-deg", "10", "--episodes", "4",
            "--max-cycles", "300", "--no-progress", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    rows = _policies_rows(out)
    assert {r["split"] for r in rows} == {"test"}
    assert sorted({int(r["seed"]) for r in rows}) == TEST.seeds(4)
    text = (out / "policies.md").read_text(encoding="utf-8")
    assert f"split = test, episodes = 4, seeds = {TEST.first_seed}..{TEST.first_seed + 3}" in text
    assert "median cycle ratio to CCD [95 % CI]" in text
    assert "| CCDPolicy |" not in text or "1 [1, 1]" in text
    assert f"of the test split from seed {TEST.first_seed}" in capsys.readouterr().out


def test_policies_pair_every_policy_with_ccd_on_the_same_episodes(tmp_path):
    run = run_policies(3, 10.0, 6, split="validation", out=tmp_path / "o", max_cycles=200)
    rows = _policies_rows(tmp_path / "o")
    assert {r["split"] for r in rows} == {"validation"}
    by_name = {s["policy"]: s for s in run.summaries}
    ccd = by_name["CCDPolicy"]
    assert (ccd["median_ratio"], ccd["share_won"], ccd["share_tied"]) == (1.0, 0.0, 1.0)
    assert ccd["split"] == "validation" and ccd["first_seed"] == VALIDATION.first_seed

    def capped(name: str) -> list[float]:
        mine = [r for r in rows if r["policy"] == name]
        return [float(r["cycles"]) if r["success"] == "True" else 200.0 for r in mine]

    # ICCDPolicy's numbers are those of the one implementation on its rows and CCD's.
    want = paired_stats(capped("ICCDPolicy"), capped("CCDPolicy"))
    got = by_name["ICCDPolicy"]
    assert {k: got[k] for k in PAIRED_COLUMNS} == want


@pytest.mark.parametrize(
    ("seed", "label"), [(7, "custom"), (None, "test"), (VALIDATION.first_seed + 5, "validation")]
)
def test_an_explicit_seed_overrides_the_split_and_is_labelled(tmp_path, seed, label):
    run = run_policies(2, 10.0, 2, seed, split="test", out=tmp_path / "o", max_cycles=50)
    first = TEST.first_seed if seed is None else seed
    assert {(s["split"], s["first_seed"]) for s in run.summaries} == {(label, first)}
    rows = _policies_rows(tmp_path / "o")
    assert {r["split"] for r in rows} == {label}
    assert sorted({int(r["seed"]) for r in rows}) == [first, first + 1]


def test_the_default_episode_count_is_the_splits(tmp_path):
    run = run_policies(2, 10.0, split="validation", out=tmp_path / "o", max_cycles=20)
    assert {s["episodes"] for s in run.summaries} == {VALIDATION.default_episodes}
