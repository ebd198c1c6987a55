"""Compile the kernels of ``nlink-eval paper`` into numba's on-disk cache, once.

numba compiles a kernel on its first call in a process and, with ``cache=True``, stores the
machine code beside the source (``__pycache__``), so later processes load it. On a fresh
installation nothing is stored yet, and the first ``nlink-eval paper`` would spend about 17 s
of a 2-core machine compiling. ``make install`` runs this module instead, so that compiling is
part of the installation, as building a C extension would be.

It runs the quick grid (``--quick``: n = 10, 20) with 2 targets per cell of the distribution
study into a temporary directory, which calls every kernel the full run calls, in the same
types; nothing else is kept. The cache stays valid until a source file changes.

    python -m baselines.evaluation.precompile
"""

from __future__ import annotations

import tempfile
import time

from baselines.evaluation.runner import run_paper

__all__ = ["main"]


def main() -> None:
    """Run the quick grid in a temporary directory and say how long it took."""
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="nlink-precompile-") as out:
        run_paper(out, quick=True, targets=2, progress=False)
    print(f"kernels of nlink-eval paper compiled or loaded in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
