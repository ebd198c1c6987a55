"""baselines.evaluation.precompile: the install step that fills numba's cache runs the quick grid
and keeps nothing."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest

from baselines.evaluation import precompile


def leftovers() -> set[Path]:
    return set(Path(tempfile.gettempdir()).glob("nlink-precompile-*"))


@pytest.mark.slow
def test_it_runs_the_quick_grid_and_leaves_no_directory(capsys, monkeypatch):
    calls = []
    real = precompile.run_paper

    def recording(out, **kwargs):
        calls.append(kwargs)
        run = real(out, **kwargs)
        assert (Path(out) / "results.csv").is_file()  # a real run, into the temporary directory
        return run

    monkeypatch.setattr(precompile, "run_paper", recording)
    before = leftovers()
    precompile.main()
    assert calls == [{"quick": True, "targets": 2, "progress": False}]
    assert leftovers() == before
    assert capsys.readouterr().out.startswith("kernels of nlink-eval paper compiled or loaded in ")
