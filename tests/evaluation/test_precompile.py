"""baselines.evaluation.precompile: the install step that fills numba's cache runs the quick grid
and every env kind, and keeps nothing."""

from __future__ import annotations

import tempfile
from pathlib import Path

from baselines.evaluation import precompile
from baselines.evaluation.grid import Grid

ONE_SOLVE = Grid(n_values=(4,), steps=(10.0,), indices=(1,), comparators=(), shape_n=4,
                 shape_steps=())  # fmt: skip


def leftovers() -> set[Path]:
    return set(Path(tempfile.gettempdir()).glob("nlink-precompile-*"))


def test_it_runs_the_quick_grid_and_leaves_no_directory(capsys, monkeypatch):
    calls = []
    real = precompile.run_paper

    def recording(out, **kwargs):
        calls.append(kwargs)
        # It asks for the quick grid (checked below); a one-solve grid stands in for it here.
        run = real(out, **kwargs, grid=ONE_SOLVE)
        assert (Path(out) / "results.csv").is_file()  # a real run, into the temporary directory
        return run

    monkeypatch.setattr(precompile, "run_paper", recording)
    before = leftovers()
    precompile.main()
    assert calls == [{"quick": True, "targets": 2, "progress": False}]
    assert leftovers() == before
    out = capsys.readouterr().out
    assert out.startswith("kernels compiled or loaded in "), out
    assert "nlink-eval paper" in out and "the environments" in out
