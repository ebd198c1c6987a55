"""Reading the Markdown of ``report.md`` back in the report's tests."""

from __future__ import annotations


def section(report: str, heading: str) -> str:
    """The text from the first heading containing ``heading`` to the next heading."""
    start = report.index(heading)
    end = len(report)
    for marker in ("\n### ", "\n## "):
        found = report.find(marker, start + 1)
        if found != -1:
            end = min(end, found)
    return report[start:end]


def cells(report: str, heading: str) -> dict[tuple[str, str], list[str]]:
    """(row label, sub-row) -> cells of the table under the first heading containing ``heading``."""
    start = report.index(heading)
    lines = report[start:].splitlines()
    table = []
    for line in lines[1:]:
        if line.startswith("### ") or line.startswith("## "):
            break
        if line.startswith("|") and not line.startswith("|---"):
            table.append([c.strip() for c in line.strip("|").split("|")])
    found: dict[tuple[str, str], list[str]] = {}
    label = ""
    for row in table[1:]:
        label = row[0] or label
        found[(label, row[1])] = row[2:]
    return found
