"""Compare two ``results.csv`` files of ``nlink-eval paper``: every column but ``time_s``.

    python benchmarks/compare_results.py BEFORE/results.csv AFTER/results.csv

Rows are matched by their key (method, task, index, max step, n); prints the row counts and
the number of differing values (up to 10 of them), and exits 1 if there is any.
"""

from __future__ import annotations

import csv
import sys

KEY = ("method", "task", "index", "max_step_deg", "n_links")


def load(path: str) -> tuple[dict[tuple[str, ...], dict[str, str]], list[str]]:
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        rows = {tuple(row[k] for k in KEY): row for row in reader}
        return rows, list(reader.fieldnames or [])


def main(before_path: str, after_path: str) -> int:
    before, before_columns = load(before_path)
    after, after_columns = load(after_path)
    print(f"rows {len(before)} {len(after)}")
    if before_columns != after_columns:
        print(f"columns differ: {before_columns} != {after_columns}")
        return 1
    if set(before) != set(after):
        print(f"keys differ: {sorted(set(before) ^ set(after))[:10]}")
        return 1
    differences = [
        (key, column, before[key][column], after[key][column])
        for key in before
        for column in before_columns
        if column != "time_s" and before[key][column] != after[key][column]
    ]
    for difference in differences[:10]:
        print("differs:", *difference)
    print(f"differences: {len(differences)}")
    return 1 if differences else 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
