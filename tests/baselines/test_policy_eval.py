"""``nlink-eval policies``: the baseline policies (and a PPO model) on seeded episodes."""

from __future__ import annotations

import csv

import pytest

from baselines.cli import main
from baselines.policy_eval import run_policies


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
