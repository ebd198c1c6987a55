"""The paper's claims against our numbers: verdicts on rows with a known answer, real solves."""

from __future__ import annotations

import dataclasses
import re

import pytest

from baselines.evaluation.grid import Grid
from baselines.evaluation.report import PAPER_SECTION4, build_report
from baselines.evaluation.results_csv import ResultRow
from tests.evaluation.report_text import cells, section

GRID = Grid(
    n_values=(10, 20),
    steps=(1.0, 100.0),
    indices=(1,),
    comparators=(),
    shape_n=4,
    shape_steps=(1.0, 90.0, 180.0),
)
STRAIGHT = (0.3, 0.2, 0.1, 0.0)
FOLDED = {1.0: (0.0, 0.0, 0.0, 0.0), 90.0: (0.5, 1.0, -1.0, 0.5), 180.0: (3.0, -2.0, 1.0, 0.0)}
VERDICT = re.compile(r"(our cycles|our position updates|our wall time): \*\*([a-z ]+)\*\* "
                     r"\((\d+) CCD, (\d+) iCCD, (\d+) ties of (\d+) cells")  # fmt: skip


def _row(method, task, step, n, cycles, *, reached=True, bend=1.0, q=None) -> ResultRow:
    return ResultRow(
        method=method, task=task, index=GRID.shape_index if task == "shape" else 1,
        max_step_deg=step, n_links=n, reached=reached, cycles=cycles,
        final_error=0.005 if reached else 0.5, time_s=cycles * 1e-7, joint_updates=cycles,
        position_updates=cycles * n // 2, total_bend=bend, max_bend=bend / 2, crossings=0, q=q,
    )  # fmt: skip


def _rows(winner: str, *, tie: bool = False) -> list[ResultRow]:
    """Points and paths where ``winner`` costs a third of the other (or the same, ``tie``).

    Shape study: the loser's final shapes change with the step while the winner's stay the
    same; CCD bends more at the large steps when it wins, less when it loses. CCD reaches at
    1° only when it wins (as in the paper), at every step when it loses; iCCD always reaches.
    """
    rows = []
    for method in ("ccd", "iccd"):
        cycles = 100 if tie or method == winner else 300
        rows += [
            _row(method, task, step, n, cycles)
            for task in ("point", "path")
            for step in GRID.steps
            for n in GRID.n_values
        ]
        for step in GRID.shape_steps:
            q = STRAIGHT if method == winner else FOLDED[step]
            large = step != GRID.shape_steps[0]
            bend = 1.0 + 2.0 * large if winner == "ccd" else 3.0 - 2.0 * large
            reached = method == "iccd" or winner == "iccd" or not large
            rows.append(_row(method, "shape", step, GRID.shape_n, 500, reached=reached,
                             bend=bend, q=q))  # fmt: skip
    return rows


def _verdicts(text: str, claim: int) -> dict[str, tuple[str, int, int, int, int]]:
    found = VERDICT.findall(section(text, f"### Claim {claim}:"))
    return {name: (word, *map(int, counts)) for name, word, *counts in found}


def _words(text: str, claim: int) -> list[str]:
    return re.findall(r"\*\*([a-z ]+)\*\*", section(text, f"### Claim {claim}:"))


@pytest.mark.parametrize("winner", ["ccd", "iccd"])
def test_claims_get_the_verdict_the_rows_imply(winner):
    text = build_report(_rows(winner), GRID)
    cells_per_task = len(GRID.steps) * len(GRID.n_values)  # one point, two steps, two sizes
    ccd_wins = winner == "ccd"
    # Claim 1 (CCD for points) and claim 2 (iCCD for paths), in each of our cost measures.
    for claim, claimed in ((1, "ccd"), (2, "iccd")):
        verdicts = _verdicts(text, claim)
        assert set(verdicts) == {"our cycles", "our position updates", "our wall time"}
        word = "confirms" if claimed == winner else "refutes"
        wins = (cells_per_task, 0) if ccd_wins else (0, cells_per_task)
        assert set(verdicts.values()) == {(word, *wins, 0, cells_per_task)}, claim
    # Claim 3: iCCD's shapes do not change with the step (when iCCD "wins" the shape study).
    assert _words(text, 3) == ["confirms" if winner == "iccd" else "refutes"]
    assert "iCCD reached at every step: yes" in section(text, "### Claim 3:")
    # Claim 4: CCD bends more at the large steps.
    assert _words(text, 4) == ["confirms" if ccd_wins else "refutes"]
    # Claim 5: reached / not reached against the paper's section-4 counts.
    table = cells(text, "### Claim 5:")
    assert table[("CCD", "1°")][-1] == "agrees (reached)"
    for step in ("90°", "180°"):
        assert table[("CCD", step)][-1] == (
            "agrees (not reached)" if ccd_wins else "disagrees: we reached"
        )
        assert table[("iCCD", step)][-1] == "agrees (reached)"
    assert table[("iCCD", "1°")][1:3] == ["500", f"{500 / 32500:.2f}"]


def test_equal_costs_leave_claims_1_and_2_undecided_and_no_rows_give_no_data():
    text = build_report(_rows("ccd", tie=True), GRID)
    for claim in (1, 2):
        assert set(_verdicts(text, claim).values()) == {("undecided", 0, 0, 4, 4)}
    empty = build_report([], GRID)
    for claim in (1, 2):
        assert set(_verdicts(empty, claim).values()) == {("no data", 0, 0, 0, 0)}
    # The paper's own times decide the "paper time" measure whatever our rows say.
    paper = re.compile(r"paper time \(MATLAB\): \*\*([a-z ]+)\*\* \([^)]*\)")
    assert (
        paper.findall(text)
        == paper.findall(empty)
        == paper.findall(build_report(_rows("iccd"), GRID))
    )
    assert "No data: the shape study is incomplete." in section(empty, "### Claim 3:")


def test_report_states_every_claim_with_a_verdict(tiny_grid, tiny_rows):
    text = build_report(tiny_rows, tiny_grid)
    for claim in range(1, 6):
        assert f"### Claim {claim}:" in text
    claims = text[text.index("## The paper's claims") : text.index("## Comparators")]
    assert len(re.findall(r"\*\*(confirms|refutes|undecided)\*\*", claims)) >= 10
    assert "position updates" in claims and "wall time" in claims
    assert "The paper's times follow our **" in claims
    # Section 4's counts: the paper's numbers beside ours, one row per method and step.
    section4 = cells(text, "### Claim 5:")
    assert len(section4) == len(PAPER_SECTION4)
    assert section4[("CCD", "1°")][0] == "8207"
    assert section4[("CCD", "90°")][0] == "not reached"
    assert section4[("iCCD", "180°")][0] == "32500"


# --- the explanatory paragraphs follow the numbers they state ------------------------------


def _paragraph(text: str, claim: int, start: str) -> str:
    body = section(text, f"### Claim {claim}:")
    return next(line for line in body.splitlines() if line.startswith(start))


def _priced(rows, per_cycle, time_per=None):
    """``rows`` with ``per_cycle[method]`` position updates per cycle (and times from them)."""
    out = []
    for row in rows:
        factor = per_cycle.get(row.method)
        if factor is None or row.task == "shape":
            out.append(row)
            continue
        updates = int(row.cycles * factor(row.n_links))
        time_s = row.time_s if time_per is None else updates * time_per
        out.append(dataclasses.replace(row, position_updates=updates, time_s=time_s))
    return out


def _paper_verdict(text: str, claim: int) -> str:
    return re.search(r"paper time \(MATLAB\): \*\*([a-z ]+)\*\*", section(
        text, f"### Claim {claim}:"))[1]  # fmt: skip


def test_the_reason_paragraphs_change_with_the_verdicts():
    ccd, iccd = build_report(_rows("ccd"), GRID), build_report(_rows("iccd"), GRID)
    for claim, claimed in ((1, "ccd"), (2, "iccd")):
        for text, winner in ((ccd, "ccd"), (iccd, "iccd")):
            ours = "confirms" if winner == claimed else "refutes"
            reason = _paragraph(text, claim, "Reason:")
            assert f'Our position updates give the verdict of our cycles ("{ours}")' in reason
            assert f'Our wall time gives the verdict of our cycles too ("{ours}")' in reason
            paper = _paper_verdict(text, claim)
            if paper == ours:
                assert f'The paper\'s times give the same verdict ("{paper}")' in reason
            else:
                assert f'The paper\'s times give "{paper}" where our cycles, our position ' \
                       f'updates and our wall time give "{ours}"' in reason  # fmt: skip
            # Equal position updates per cycle (n / 2 for both): no discount is claimed.
            assert "prices their cycles alike" in reason and "discount" not in reason
        assert _paragraph(ccd, claim, "Reason:") != _paragraph(iccd, claim, "Reason:")


def test_the_reason_paragraph_states_the_price_and_a_turned_verdict():
    # iCCD takes 3 times the cycles, but at 1 position update each against CCD's n: the cost
    # model turns the verdict of claim 1, and our wall time follows the position updates.
    rows = _priced(_rows("ccd"), {"ccd": lambda n: n, "iccd": lambda n: 1}, time_per=1e-9)
    text = build_report(rows, GRID)
    reason = _paragraph(text, 1, "Reason:")
    assert "discounts iCCD's cycles by a factor of 0.07" in reason  # 1 / 15 on n = 10, 20
    assert 'the verdict turns from "confirms" by our cycles to "refutes" by our position' in reason
    assert 'Our wall time gives "refutes" where our cycles give "confirms", although' in reason
    # And a price the other way round: iCCD's cycles dearer under the model.
    dear = _priced(_rows("ccd"), {"ccd": lambda n: 1, "iccd": lambda n: n})
    assert "prices iCCD's cycles 15.00 times as high as CCD's" in _paragraph(
        build_report(dear, GRID), 1, "Reason:")  # fmt: skip
    # Where the times come from: our wall times follow the position updates here.
    times = section(text, "### Where the times come from")
    assert "Our wall times follow our **position updates**" in times
    assert "although they come from the compiled kernel" in times
    assert "Our wall times follow our **cycles**" in section(
        build_report(_rows("ccd"), GRID), "### Where the times come from")  # fmt: skip


def test_the_why_paragraph_of_claim_3_follows_its_verdict_and_the_grids_steps():
    confirmed = section(build_report(_rows("iccd"), GRID), "### Claim 3:")
    refuted = section(build_report(_rows("ccd"), GRID), "### Claim 3:")
    assert "\nWhy: iCCD's first passes move only the last links" in confirmed
    assert "Why:" not in refuted
    assert "but here iCCD's final shapes differ from step to step no less than CCD's" in refuted
    # The bends it states are the rows' (bend 1 rad = 57°, 3 rad = 172°).
    assert "Total bend of the final chains: CCD 57° at 1°, 172° at 90° and 172° at 180°" in refuted
    # The steps are the grid's, not 90° and 180° written into the text.
    steps = (1.0, 45.0, 135.0)
    grid = dataclasses.replace(GRID, shape_steps=steps)
    rows = [dataclasses.replace(r, max_step_deg=steps[GRID.shape_steps.index(r.max_step_deg)])
            if r.task == "shape" else r for r in _rows("iccd")]  # fmt: skip
    why = section(build_report(rows, grid), "### Claim 3:")
    assert "at 45° and" in why and "90°" not in why and "180°" not in why
