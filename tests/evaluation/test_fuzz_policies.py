"""``nlink-eval policies`` as careless and hostile users run it (issue 18, items 7-10 and 13).

A second writer on one ``--out``; a full disk while ``policies.csv`` or a GIF is written
(``ENOSPC`` raised by a patched ``open`` after a few rows, the row or GIF being written cut in
half first); Ctrl-C in the middle of the episodes (in this process, and as a real ``SIGINT`` to a
subprocess); a huge ``--episodes``; the progress off a terminal; the lockstep runner's batches;
a learned policy scaled for another error limit; symlink loops as paths; a ``vecnormalize.pkl``
that is a directory.
"""

from __future__ import annotations

import builtins
import errno
import io
import json
import math
import os
import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from baselines.evaluation import episodes as episodes_module
from baselines.evaluation.cli import main
from baselines.evaluation.episodes import EPISODES, run_episodes, run_episodes_lockstep
from baselines.evaluation.lock import output_lock
from baselines.evaluation.policy_eval import run_policies
from tests.evaluation.cli_child import start_cli

ARGV = ["policies", "--n-links", "3", "--max-step-deg", "10", "--seed", "0", "--no-progress"]


def _no_episodes(monkeypatch) -> None:
    from baselines.evaluation import policy_eval

    def no_work(*args, **kwargs):
        raise AssertionError("an episode ran before the inputs were checked")

    monkeypatch.setattr(policy_eval, "run_episodes", no_work)
    monkeypatch.setattr(policy_eval, "run_episodes_lockstep", no_work)


def _exit_2(argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


def _whole_rows(path: Path) -> list:
    """The rows of ``path``, which must end in a whole row and hold no broken line."""
    assert path.read_bytes().endswith(b"\r\n")
    kept, dropped = EPISODES.scan(path)
    assert dropped == []
    return [row for _, row in kept]


# --- item 7: one writer per --out ------------------------------------------------------------


def test_a_second_policies_run_on_one_out_exits_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "busy"
    out.mkdir()
    with output_lock(out):
        assert main([*ARGV, "--episodes", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(out) in err and "in use by another nlink-eval run" in err
    assert not (out / "policies.csv").exists()


# --- item 8: a full disk ---------------------------------------------------------------------


class _Full:
    """A file on a disk that fills up: ``write`` passes until the budget is spent, then writes
    half of what it was given and raises ``ENOSPC``."""

    def __init__(self, real, disk) -> None:
        self._real = real
        self._disk = disk

    def write(self, data):
        if not self._disk.take(data):
            self._real.write(data[: len(data) // 2])
            self._real.flush()
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), self._real.name)
        return self._real.write(data)

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self._real.close()

    def __getattr__(self, name):
        return getattr(self._real, name)


class _Disk:
    """Patches ``open`` (the builtin, as Pillow calls it, and ``io.open``, as pathlib does) so
    that the files whose name has ``part`` in it share a budget: ``lines`` line ends, or
    ``size`` bytes."""

    def __init__(self, monkeypatch, part: str, lines: int | None = None, size: int | None = None):
        self.part, self.lines, self.size = part, lines, size
        real_open = builtins.open

        def fake_open(file, *args, **kwargs):
            handle = real_open(file, *args, **kwargs)
            if isinstance(file, (str, os.PathLike)) and part in os.path.basename(file):
                return _Full(handle, self)
            return handle

        monkeypatch.setattr(builtins, "open", fake_open)
        monkeypatch.setattr(io, "open", fake_open)

    def take(self, data) -> bool:
        if self.lines is not None:
            text = bytes(data) if not isinstance(data, str) else data.encode("utf-8")
            if text.count(b"\n") > self.lines:
                return False
            self.lines -= text.count(b"\n")
            return True
        assert self.size is not None
        if len(data) > self.size:
            return False
        self.size -= len(data)
        return True


def test_a_full_disk_keeps_the_whole_rows_of_the_finished_episodes(tmp_path, capsys, monkeypatch):
    out = tmp_path / "full"
    _Disk(monkeypatch, "policies.csv", lines=1 + 5)  # the header and five rows fit
    assert main([*ARGV, "--episodes", "4", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "No space left on device" in lines[0] and str(out / "policies.csv") in lines[0]
    rows = _whole_rows(out / "policies.csv")
    assert [(r.policy, r.episode) for r in rows] == [("CCDPolicy", e) for e in range(4)] + [
        ("ICCDPolicy", 0)
    ]
    assert not (out / "policies.md").exists()


def test_a_full_disk_while_a_gif_is_written_leaves_no_half_gif(tmp_path, capsys, monkeypatch):
    out = tmp_path / "gifs"
    _Disk(monkeypatch, ".gif", size=100)
    argv = [*ARGV, "--episodes", "1", "--max-cycles", "20", "--animate", "--out", str(out)]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "No space left on device" in err and "Traceback" not in err, err
    assert list((out / "animations").iterdir()) == []  # neither a GIF nor a temporary file
    assert len(_whole_rows(out / "policies.csv")) == 2


# --- item 10: Ctrl-C -------------------------------------------------------------------------

_INTERRUPTED = (
    r"nlink-eval policies: interrupted: (\d+) episode\(s\) of this run written to "
    r"(.+policies\.csv) \((\d+) rows in all\)"
)


def test_ctrl_c_keeps_every_finished_episode_in_one_line(tmp_path, capsys, monkeypatch):
    real, made = episodes_module.episode_record, []

    def interrupting(*args, **kwargs):
        if len(made) == 7:  # Ctrl-C as the 8th episode (iCCD's second) ends
            raise KeyboardInterrupt
        made.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(episodes_module, "episode_record", interrupting)
    out = tmp_path / "ctrl-c"
    assert main([*ARGV, "--episodes", "6", "--out", str(out)]) == 130
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    found = re.fullmatch(_INTERRUPTED, lines[0])
    assert found and found[1] == found[3] == "7" and found[2] == str(out / "policies.csv")
    rows = _whole_rows(out / "policies.csv")
    assert [(r.policy, r.episode) for r in rows] == [("CCDPolicy", e) for e in range(6)] + [
        ("ICCDPolicy", 0)
    ]


@pytest.mark.subprocess
@pytest.mark.skipif(not hasattr(signal, "SIGINT") or os.name != "posix", reason="POSIX signals")
def test_a_real_sigint_exits_130_with_the_finished_rows_on_disk(tmp_path):
    out = tmp_path / "sigint"
    csv_path = out / "policies.csv"
    argv = [*ARGV, "--episodes", "1000000", "--out", str(out)]
    process = start_cli(argv)
    try:
        deadline = time.monotonic() + 60
        while not csv_path.exists() or csv_path.read_bytes().count(b"\n") < 3:
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "no row reached policies.csv within 60 s"
            time.sleep(0.02)
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 130, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    found = re.fullmatch(_INTERRUPTED, lines[0])
    assert found, lines[0]
    rows = _whole_rows(csv_path)
    assert int(found[1]) == len(rows) >= 2
    assert [r.episode for r in rows] == list(range(len(rows)))  # CCD's, in episode order


# --- item 9: huge counts, progress, bounded memory -------------------------------------------


def test_a_huge_episode_count_exits_2_naming_the_flag_and_bound(tmp_path, capsys, monkeypatch):
    _no_episodes(monkeypatch)
    out = tmp_path / "huge"
    for count in ("1000000000", "1000001"):
        err = _exit_2([*ARGV, "--episodes", count, "--out", str(out)], capsys)
        assert "--episodes" in err and "1..1000000" in err and count in err
    with pytest.raises(ValueError, match=r"episodes must be an integer in \[1, 1000000\]"):
        run_policies(3, 10.0, 10**9, 0, out=out)
    assert not out.exists()
    text = _help_text()
    assert "1..1000000" in text


def _help_text() -> str:
    from baselines.evaluation.cli import build_parser

    parser = build_parser()
    action = parser._subparsers._group_actions[0]  # the commands
    return action.choices["policies"].format_help()


def test_progress_off_a_terminal_prints_a_line_per_tenth_as_episodes_end(tmp_path, capsys):
    run_policies(3, 10.0, 10, 0, max_cycles=40, out=tmp_path / "lines", progress=True)
    err = capsys.readouterr().err.splitlines()
    tenths = [k for k, line in enumerate(err) if re.match(r"nlink-eval policies: \d+ / 20 ", line)]
    assert len(tenths) == 10
    first_block = next(k for k, line in enumerate(err) if "[1/2] CCDPolicy" in line)
    assert tenths[0] < first_block  # during the first policy's episodes, not after them


class _RowWise:
    """CCD's action from the observation (its CCD angle), each row on its own (bit for bit)."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        from chain_env.observation import ObservationLayout

        obs = np.asarray(observation, dtype=np.float64)
        at = ObservationLayout.from_size(obs.shape[-1], cyclic=True).ccd_angle.start
        phi = np.arctan2(obs[..., at + 1 : at + 2], obs[..., at : at + 1])
        return np.clip(phi / math.radians(10.0), -1.0, 1.0).astype(np.float32), None


def _timeless(rows):
    return [{k: v for k, v in row.items() if k != "time_s"} for row in rows]


def test_lockstep_runs_in_batches_of_bounded_envs_with_the_same_rows(monkeypatch):
    import gymnasium

    kwargs = {"n_links": 3, "max_step_deg": 10.0, "action_mode": "cyclic"}
    whole = run_episodes_lockstep(_RowWise(), kwargs, 10, 5, 60, name="P")
    made, real_make = [], gymnasium.make

    def counting_make(*args, **kw):
        made.append(1)
        return real_make(*args, **kw)

    monkeypatch.setattr(episodes_module, "LOCKSTEP_BATCH", 4)
    monkeypatch.setattr(gymnasium, "make", counting_make)
    streamed: list[dict] = []
    kept = run_episodes_lockstep(_RowWise(), kwargs, 10, 5, 60, name="P", sink=streamed.append)
    assert kept == []  # the rows went to the sink
    assert len(made) == 4  # four envs for ten episodes, each reset anew
    assert _timeless(streamed) == _timeless(whole)  # same episodes, same order
    assert [row["episode"] for row in streamed] == list(range(10))
    # The one-at-a-time runner streams the same way.
    one: list[dict] = []
    assert run_episodes(_RowWise(), kwargs, 3, 5, 60, name="P", sink=one.append) == []
    assert _timeless(one) == _timeless(whole[:3])


def test_ctrl_c_in_a_lockstep_batch_hands_on_every_finished_episode(monkeypatch):
    monkeypatch.setattr(episodes_module, "LOCKSTEP_BATCH", 6)
    kwargs = {"n_links": 3, "max_step_deg": 10.0, "action_mode": "cyclic"}
    ended: set[int] = set()

    def observer(episode, step, env, info, done):
        if done:
            ended.add(episode)
        if episode >= 6 and len([e for e in ended if e >= 6]) >= 2 and not done:
            raise KeyboardInterrupt  # in the second batch, once two of its episodes ended

    streamed: list[dict] = []
    with pytest.raises(KeyboardInterrupt):
        run_episodes_lockstep(
            _RowWise(), kwargs, 12, 0, 400, name="P", observer=observer, sink=streamed.append
        )
    assert sorted(row["episode"] for row in streamed) == sorted(ended)
    assert [row["episode"] for row in streamed] == [0, 1, 2, 3, 4, 5, 6, 11]  # 11 waited for 7


def test_a_bad_cap_is_refused_before_the_old_file_is_replaced(tmp_path, monkeypatch):
    out = tmp_path / "cap"
    run_policies(3, 10.0, 1, 0, max_cycles=20, out=out)
    before = (out / "policies.csv").read_bytes()
    _no_episodes(monkeypatch)
    with pytest.raises(ValueError, match="max_cycles"):
        run_policies(3, 10.0, 1, 0, max_cycles=10**30, out=out)
    assert (out / "policies.csv").read_bytes() == before


# --- item 13: error_limit, symlink loops, a vecnormalize.pkl directory -----------------------


def _learned_dir(folder: Path) -> Path:
    torch = pytest.importorskip("torch")
    from baselines.learned import CyclicActor, LearnedSettings, save_learned

    torch.manual_seed(0)
    actor = CyclicActor([8], "tanh", math.radians(10.0))
    return save_learned(actor, LearnedSettings(net_arch=(8,)), folder)


@pytest.mark.parametrize("limit", [-1, 0, float("nan"), float("inf"), 0.02, "0.01"])
def test_a_learned_error_limit_other_than_the_envs_exits_2_before_any_episode(
    tmp_path, capsys, monkeypatch, limit
):
    policy = _learned_dir(tmp_path / "learned")
    settings = policy / "cyclic_shared.json"
    data = json.loads(settings.read_text(encoding="utf-8"))
    data["error_limit"] = limit
    settings.write_text(json.dumps(data), encoding="utf-8")
    _no_episodes(monkeypatch)
    out = tmp_path / "out"
    err = _exit_2([*ARGV, "--episodes", "1", "--learned-dir", str(policy), "--out", str(out)],
                  capsys)  # fmt: skip
    assert "error_limit" in err and str(policy) in err
    assert not out.exists()


@pytest.fixture
def loop(tmp_path) -> Path:
    a, b = tmp_path / "loop_a", tmp_path / "loop_b"
    a.symlink_to(b)
    b.symlink_to(a)
    return a


@pytest.mark.parametrize("flag", ["--out", "--ppo", "--learned-dir"])
def test_a_symlink_loop_is_named_as_one(flag, loop, tmp_path, capsys, monkeypatch):
    _no_episodes(monkeypatch)
    argv = [*ARGV, "--episodes", "1", flag, str(loop)]
    if flag != "--out":
        argv += ["--out", str(tmp_path / "out")]
    err = _exit_2(argv, capsys)
    assert f"{str(loop)!r} is a symlink loop" in err
    assert not (tmp_path / "out").exists()


def test_a_vecnormalize_pkl_that_is_a_directory_is_refused(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "model.zip").write_bytes(b"")
    (run / "vecnormalize.pkl").mkdir()
    with pytest.raises(ValueError, match=r"vecnormalize\.pkl' beside the PPO model is not a file"):
        run_policies(3, 10.0, 1, 0, ppo=run, out=tmp_path / "out")
    assert not (tmp_path / "out").exists()
