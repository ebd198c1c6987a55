"""The paper's own numbers: its Tables 1-4 (:func:`load_paper_times`) and its section-4 counts.

The tables are package data, ``baselines/data/paper_times.csv`` (the paper's Tables 1-4, one
row per cell: its MATLAB time, 0 where it did not reach).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from importlib import resources

from baselines.evaluation.results_csv import KEY_COLUMNS, Key, make_key

__all__ = [
    "PAPER_COLUMNS",
    "PAPER_SECTION4",
    "PAPER_TABLES",
    "SECTION4_CCD_CYCLES",
    "SECTION4_ICCD_CYCLES",
    "SECTION4_INDEX",
    "SECTION4_N",
    "PaperTime",
    "load_paper_times",
]

PAPER_COLUMNS: tuple[str, ...] = (*KEY_COLUMNS, "time_s", "reached")
"""The header of ``baselines/data/paper_times.csv``."""

PAPER_TABLES: tuple[tuple[int, str, str, str], ...] = (
    (1, "ccd", "point", "Times for calculation desired point in the method CCD"),
    (2, "ccd", "path", "Times for calculation desired point on the path in the method CCD"),
    (3, "iccd", "point", "Times for calculation desired point with iCCD method"),
    (4, "iccd", "path", "Times for calculation desired point on the path with iCCD method"),
)
"""``(number, method, task, caption)`` of the paper's Tables 1-4."""

SECTION4_N = 100
SECTION4_INDEX = 2
SECTION4_CCD_CYCLES = 8207
SECTION4_ICCD_CYCLES = 32500
PAPER_SECTION4: dict[tuple[str, float], int | None] = {
    ("ccd", 1.0): SECTION4_CCD_CYCLES,
    ("ccd", 90.0): None,
    ("ccd", 180.0): None,
    ("iccd", 1.0): SECTION4_ICCD_CYCLES,
    ("iccd", 90.0): SECTION4_ICCD_CYCLES,
    ("iccd", 180.0): SECTION4_ICCD_CYCLES,
}
"""The cycles of the paper's section 4 (n = :data:`SECTION4_N`, point :data:`SECTION4_INDEX`).

CCD reached in 8207 cycles at 1° and not at all at 90° and 180°; iCCD reached "for about
32 500 cycles" at all three steps. ``None`` = not reached.
"""


@dataclass(frozen=True)
class PaperTime:
    """One cell of the paper's Tables 1-4.

    Attributes:
        method: ``"ccd"`` or ``"iccd"``.
        task: ``"point"`` or ``"path"``.
        index: Point or path number, 1-3.
        max_step_deg: 1, 10 or 100.
        n_links: 10, 20, ..., 100.
        time_s: The paper's MATLAB time [s]; 0 where not reached.
        reached: ``time_s > 0``.
    """

    method: str
    task: str
    index: int
    max_step_deg: float
    n_links: int
    time_s: float
    reached: bool

    @property
    def key(self) -> Key:
        """``(method, task, index, max_step_deg, n_links)``."""
        return make_key(self.method, self.task, self.index, self.max_step_deg, self.n_links)


def load_paper_times() -> tuple[PaperTime, ...]:
    """The paper's 360 measured times (Tables 1-4), from the package data.

    Raises:
        ValueError: If the data file is malformed (a wrong header, or a ``reached`` flag that
            contradicts its time: the paper writes 0 for "not reached").
    """
    source = resources.files("baselines").joinpath("data", "paper_times.csv")
    reader = csv.DictReader(io.StringIO(source.read_text(encoding="utf-8"), newline=""))
    if tuple(reader.fieldnames or ()) != PAPER_COLUMNS:
        raise ValueError(f"paper_times.csv header {reader.fieldnames} != {list(PAPER_COLUMNS)}")
    cells: list[PaperTime] = []
    for line, record in enumerate(reader, start=2):
        time_s = float(record["time_s"])
        reached = {"yes": True, "no": False}.get(record["reached"])
        if reached is None or reached != (time_s > 0.0):
            raise ValueError(
                f"paper_times.csv line {line}: reached={record['reached']!r} with "
                f"time_s={time_s} (the paper writes 0 for not reached)"
            )
        cells.append(
            PaperTime(
                method=record["method"],
                task=record["task"],
                index=int(record["index"]),
                max_step_deg=float(record["max_step_deg"]),
                n_links=int(record["n_links"]),
                time_s=time_s,
                reached=reached,
            )
        )
    return tuple(cells)
