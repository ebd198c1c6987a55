"""Learning curves over seeds (``train.curves``): known IQMs, CCD beside, the figures, the CLI."""

from __future__ import annotations

import csv
import json
from importlib.util import find_spec
from pathlib import Path

import pytest

from chain_env.splits import VALIDATION
from train import curves
from train.config import CONFIG_FILE, Args
from train.curve import CURVE_COLUMNS, CURVE_CSV

pytestmark = pytest.mark.skipif(
    find_spec("rliable") is None,
    reason='rliable is not installed: pip install -e ".[stats]" (make install installs it)',
)

ENV_ID = "NLinkChain-n10-joints-v0"
EPISODES = 3
CAP = 40
REPS = 50
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

# Per seed, its points (timesteps, success_rate, median_cycles); seed 3 stops before 200.
PPO = {
    0: [(100, 0.1, 10.0), (200, 0.2, 30.0)],
    1: [(100, 0.5, 20.0), (200, 0.4, 36.0)],
    2: [(100, 0.7, 30.0), (200, 0.9, 33.0)],
    3: [(100, 0.9, 40.0)],
}
A2C = {0: [(100, 0.0, 40.0)], 1: [(100, 0.0, 40.0)], 2: [(100, 0.0, 40.0)]}


def _run(sweep: Path, algo: str, seed: int, points: list[tuple[int, float, float]] | None) -> Path:
    """A finished run directory with a hand-written ``curve.csv`` (none for ``points=None``)."""
    args = Args(env_id=ENV_ID, algo=algo, seed=seed, eval_episodes=1)
    run_dir = sweep / "runs" / ENV_ID / f"{ENV_ID}__{algo}__{seed}"
    run_dir.mkdir(parents=True)
    config = {"status": "trained", "args": args.to_json(), "timesteps": 200}
    (run_dir / CONFIG_FILE).write_text(json.dumps(config), encoding="utf-8")
    if points is not None:
        lines = [",".join(CURVE_COLUMNS)]
        for steps, success, cycles in points:
            values = {
                "timesteps": steps,
                "success_rate": success,
                "median_cycles": cycles,
                "mean_return": -1.0,
                "episodes": EPISODES,
                "max_cycles": CAP,
                "split": VALIDATION.name,
                "first_seed": VALIDATION.first_seed,
                "wall_s": 0.5,
            }
            lines.append(",".join(str(values[c]) for c in CURVE_COLUMNS))
        (run_dir / CURVE_CSV).write_text("\n".join(lines) + "\n", encoding="utf-8")
    return run_dir


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    sweep = tmp_path_factory.mktemp("curves")
    for seed, points in PPO.items():
        _run(sweep, "ppo", seed, points)
    for seed, points in A2C.items():
        _run(sweep, "a2c", seed, points)
    _run(sweep, "ppo", 9, None)  # trained with --curve-every 0: skipped with a note
    return sweep


@pytest.fixture(scope="module")
def written(sweep_dir: Path) -> curves.Curves:
    return curves.write_curves(sweep_dir, reps=REPS)


def _point(result: curves.Curves, algo: str, steps: int) -> dict:
    return next(r for r in result.rows if (r["algo"], r["timesteps"]) == (algo, steps))


def test_the_iqm_over_seeds_is_the_mean_of_the_middle_half(written: curves.Curves) -> None:
    # Four seeds: the middle two (0.5, 0.7 and 20, 30); three seeds: all three (n // 4 = 0).
    first = _point(written, "ppo", 100)
    assert first["seeds"] == 4
    assert first["success_iqm"] == pytest.approx(0.6)
    assert first["cycles_iqm"] == pytest.approx(25.0)
    second = _point(written, "ppo", 200)
    assert second["seeds"] == 3
    assert second["success_iqm"] == pytest.approx(0.5)
    assert second["cycles_iqm"] == pytest.approx(33.0)
    for row in (first, second):
        for metric in ("success", "cycles"):
            assert row[f"{metric}_ci_low"] <= row[f"{metric}_iqm"] <= row[f"{metric}_ci_high"]
        assert row["success_ci_low"] >= 0.1 and row["success_ci_high"] <= 0.9
    # Equal values over the seeds are their own interval.
    flat = _point(written, "a2c", 100)
    assert (flat["success_iqm"], flat["success_ci_low"], flat["success_ci_high"]) == (0, 0, 0)
    assert flat["seeds"] == 3 and flat["cycles_ci_high"] == 40.0


def test_ccd_is_beside_on_the_curves_episodes(written: curves.Curves) -> None:
    from baselines.evaluation.episodes import summarize
    from train.evaluate import solver_episodes

    args = Args(env_id=ENV_ID)
    common = {"n_links": 10, "max_step_deg": 10.0, "start": args.eval_start}
    episodes = solver_episodes("CCD", "ccd", common, EPISODES, VALIDATION.first_seed, CAP)
    assert {r["ccd_success_rate"] for r in written.rows} == {summarize(episodes)["success_rate"]}
    assert all(0 <= r["ccd_median_cycles"] <= CAP for r in written.rows)
    assert {
        (r["split"], r["first_seed"], r["episodes"], r["max_cycles"]) for r in written.rows
    } == {(VALIDATION.name, VALIDATION.first_seed, EPISODES, CAP)}


def test_curves_csv_figure_and_notes(sweep_dir: Path, written: curves.Curves) -> None:
    with written.csv_path.open(newline="") as handle:
        reader = csv.DictReader(handle)
        assert tuple(reader.fieldnames or ()) == curves.CURVES_COLUMNS
        rows = list(reader)
    assert [(r["task"], r["algo"], r["timesteps"]) for r in rows] == [
        (ENV_ID, "a2c", "100"),
        (ENV_ID, "ppo", "100"),
        (ENV_ID, "ppo", "200"),
    ]
    assert float(rows[1]["success_iqm"]) == written.rows[1]["success_iqm"]
    figure = sweep_dir / curves.FIGURES_DIR / f"curve__{ENV_ID}.png"
    assert written.figures == [figure]
    assert figure.read_bytes().startswith(PNG_SIGNATURE)
    assert len(written.notes) == 1 and f"{ENV_ID}__ppo__9" in written.notes[0]
    assert "no curve.csv" in written.notes[0]


def test_curves_of_other_episodes_are_refused() -> None:
    one = {"timesteps": 1, "success_rate": 0.0, "median_cycles": 1.0, "split": "validation",
           "first_seed": 12345, "episodes": 3, "max_cycles": 40}  # fmt: skip
    with pytest.raises(ValueError, match="different episodes"):
        curves.aggregate([[one], [dict(one, episodes=4)]], reps=REPS)
    with pytest.raises(ValueError, match="at least one curve"):
        curves.aggregate([[], []], reps=REPS)


def test_the_module_draws_them_again(
    sweep_dir: Path, written: curves.Curves, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    figure = written.figures[0]
    figure.unlink()
    assert curves.main([str(sweep_dir), "--bootstrap-reps", str(REPS)]) == 0
    assert figure.read_bytes().startswith(PNG_SIGNATURE)
    out = capsys.readouterr().out
    assert "curves:" in out and "note:" in out
    with pytest.raises(SystemExit) as exc:
        curves.main([str(tmp_path / "missing")])
    assert exc.value.code == 2
    assert "is not a directory" in capsys.readouterr().err


def test_a_run_on_nlinkchain_v0_is_named_by_its_chain() -> None:
    assert curves.task_of(Args(n_links=3, action_mode="cyclic")) == "n3__cyclic__10deg"
    assert curves.task_of(Args(env_id=ENV_ID)) == ENV_ID
