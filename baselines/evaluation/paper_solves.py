"""The solves of ``nlink-eval paper``'s grid: one solve of a key, and ``results.csv`` started.

:func:`solve_key` runs the solve one key of a :class:`~baselines.evaluation.grid.Grid` names
(in the runner's process or a pool worker: it imports the solvers there, and warms each method
up once per process); :func:`prepare_results` starts ``results.csv`` fresh or resumed
(:meth:`baselines.evaluation.table.Table.resume` with the grid's settings).
"""

from __future__ import annotations

from pathlib import Path

from baselines.evaluation.grid import PAPER_GRID, Grid
from baselines.evaluation.results_csv import RESULTS, Key, ResultRow

__all__ = ["prepare_results", "solve_key", "start_results"]

# ---------------------------------------------------------------------------------------------
# One solve (runs in the worker processes)
# ---------------------------------------------------------------------------------------------

_warm: set[str] = set()


def _warm_up(method: str) -> None:
    # The first call of a method in a process compiles (or loads) its numba code; a throwaway
    # solve keeps that out of the first timed row even for solvers that time their own setup.
    if method in _warm:
        return
    from baselines.solve import solve

    solve(method, 2, (1.0, 1.0), 10.0)
    _warm.add(method)


def solve_key(key: Key, grid: Grid = PAPER_GRID) -> ResultRow:
    """Run the solve that ``key = (method, task, index, max_step_deg, n_links)`` names.

    Tasks ``"point"`` and ``"shape"`` call :func:`baselines.solve.solve` on paper point
    ``index``, ``"path"`` calls :func:`baselines.solve.solve_path` on paper path ``index``; all
    under ``grid``'s settings (by default the contract's, ``docs/semantics.md``: the error
    limit :data:`~chain_env.constants.DEFAULT_ERROR_LIMIT`, a cap of
    :data:`~chain_env.constants.MAX_CYCLES_PER_LINK` ``* n`` per solve or waypoint, waypoints
    every :data:`~chain_env.constants.DEFAULT_PATH_SPACING` link lengths). Shape rows keep
    their final ``q``.

    Raises:
        ValueError: On an unknown task (and whatever the solver raises on bad input).
    """
    method, task, index, step, n_links = key
    # Imported in the worker: the report and the CLI code do not depend on the solvers.
    from baselines.solve import solve, solve_path

    settings = {"error_limit": grid.error_limit, "max_cycles": grid.cap(n_links)}
    _warm_up(method)
    if task == "path":
        result = solve_path(method, n_links, index, step, spacing=grid.path_spacing, **settings)
    elif task in ("point", "shape"):
        result = solve(method, n_links, index, step, **settings)
    else:
        raise ValueError(f"task must be 'point', 'path' or 'shape', got {task!r}")
    return ResultRow.from_result(task, index, step, result, keep_q=task == "shape")


# ---------------------------------------------------------------------------------------------
# results.csv: fresh or resumed
# ---------------------------------------------------------------------------------------------


def _stale(row: ResultRow, grid: Grid) -> str | None:
    """Why a row of one of ``grid``'s keys was not run under the grid's settings, if it was not."""
    if row.error_limit != grid.error_limit:
        return f"error limit {row.error_limit!r}, the grid's is {grid.error_limit!r}"
    if row.max_cycles != grid.cap(row.n_links):
        return f"cap {row.max_cycles}, the grid's is {grid.cap(row.n_links)}"
    return None


def start_results(
    path: Path, resume: bool, grid: Grid | None
) -> tuple[dict[Key, ResultRow], list[str]]:
    """:func:`prepare_results`, with one note per line dropped (``"line 7: ..."``)."""
    grid_keys = set(grid.keys()) if grid is not None else set()

    def stale(row: ResultRow) -> str | None:
        return _stale(row, grid) if grid is not None and row.key in grid_keys else None

    resumed = RESULTS.resume(path, resume, stale=stale)
    return resumed.rows, resumed.notes  # type: ignore[return-value]


def prepare_results(
    path: str | Path, resume: bool, grid: Grid | None = None
) -> tuple[dict[Key, ResultRow], int]:
    """Start ``results.csv``: fresh (replacing any old file) or resumed.

    With ``resume`` the rows of an existing file are kept when they parse and are possible
    (:func:`baselines.evaluation.results_csv.scan_results`; the first of duplicate keys), and, with
    a ``grid``, when a row of one of its keys ran under its settings (error limit and cap). Every
    other line is dropped, so that its solve is run again; the file is rewritten with the kept
    rows so that new rows append cleanly.

    Returns:
        The kept rows by key and the number of lines dropped.

    Raises:
        ValueError: If ``path`` is a directory, or (with ``resume``) an existing file is not
            one that ``nlink-eval`` wrote.
    """
    kept, notes = start_results(Path(path), resume, grid)
    return kept, len(notes)
