"""A malformed learned-policy file is refused by ``nlink-eval`` before any work, in one line.

``nlink-eval policies --learned-dir`` and ``nlink-eval paper --learned-dir`` (and ``--resume``)
run with episode and solve functions that fail the test if called: a spoiled settings field or
non-finite weights must end the run with exit 2, one error line on stderr (after argparse's
usage) naming the file and the field, no traceback, and no output directory.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest

from baselines.evaluation import policy_eval, runner
from baselines.evaluation.cli import main
from baselines.evaluation.results_csv import write_results
from baselines.evaluation.runner import RESULTS_NAME

torch = pytest.importorskip("torch")

from baselines.learned import LEARNED_DIR, SETTINGS_FILE, WEIGHTS_FILE  # noqa: E402


def _spoiled(folder: Path, case: str) -> tuple[Path, str, str]:
    """A copy of the shipped policy with one thing spoiled: (folder, file named, word named)."""
    shutil.copytree(LEARNED_DIR, folder)
    settings = folder / SETTINGS_FILE
    data = json.loads(settings.read_text(encoding="utf-8"))
    if case == "nan-weights":
        state = torch.load(folder / WEIGHTS_FILE, weights_only=True)
        state["trunk.0.weight"][0, 0] = math.nan
        torch.save(state, folder / WEIGHTS_FILE)
        return folder, WEIGHTS_FILE, "trunk.0.weight"
    field, value = {
        "schedule": ("schedule", "bogus"),
        "provenance": ("provenance", [1, 2]),
        "net_arch": ("net_arch", [64.7, 64.2]),
    }[case]
    data[field] = value
    settings.write_text(json.dumps(data), encoding="utf-8")
    return folder, SETTINGS_FILE, field


def _refused(argv: list[str], folder: Path, file: str, word: str, capsys, monkeypatch) -> None:
    def ran(*args: object, **kwargs: object) -> None:
        raise AssertionError("work ran before the learned policy was checked")

    for module, name in [(policy_eval, "run_episodes"), (policy_eval, "run_episodes_lockstep"),
                         (runner, "solve_key")]:  # fmt: skip
        monkeypatch.setattr(module, name, ran)
    capsys.readouterr()
    try:
        code = main(argv)
    except SystemExit as exited:  # argparse's error
        code = exited.code
    captured = capsys.readouterr()
    # argparse's usage, then the one line of the refusal.
    errors = [line for line in captured.err.splitlines() if ": error: " in line]
    assert code == 2, captured.err
    assert len(errors) == 1 and "Traceback" not in captured.err, captured.err
    assert captured.err.strip().splitlines()[-1] == errors[0]
    assert str(folder / file) in errors[0] and word in errors[0], errors[0]
    assert captured.out == ""


@pytest.mark.parametrize("case", ["schedule", "nan-weights", "net_arch"])
def test_policies_refuses_a_spoiled_learned_policy_before_any_episode(
    tmp_path, case, capsys, monkeypatch
) -> None:
    folder, file, word = _spoiled(tmp_path / "policy", case)
    out = tmp_path / "out"
    argv = ["policies", "--n-links", "4", "--max-step-deg", "10", "--episodes", "2", "--seed",
            "0", "--no-progress", "--learned-dir", str(folder), "--out", str(out)]  # fmt: skip
    _refused(argv, folder, file, word, capsys, monkeypatch)
    assert not out.exists()


@pytest.mark.parametrize(
    ("case", "resume"), [("provenance", False), ("nan-weights", False), ("schedule", True)]
)
def test_paper_refuses_a_spoiled_learned_policy_before_any_solve(
    tmp_path, case, resume, capsys, monkeypatch
) -> None:
    folder, file, word = _spoiled(tmp_path / "policy", case)
    out = tmp_path / "out"
    argv = ["paper", "--quick", "--no-progress", "--workers", "1", "--learned-dir", str(folder),
            "--out", str(out)]  # fmt: skip
    if resume:  # a resumed run is refused the same way, its directory left as it was
        out.mkdir()
        write_results(out / RESULTS_NAME, [])
        before = (out / RESULTS_NAME).read_bytes()
        argv.append("--resume")
    _refused(argv, folder, file, word, capsys, monkeypatch)
    if resume:
        assert [p.name for p in out.iterdir()] == [RESULTS_NAME]
        assert (out / RESULTS_NAME).read_bytes() == before
    else:
        assert not out.exists()
