"""``nlink-eval`` in a child process that Ctrl-C can interrupt, for the interrupt tests.

A terminal's shell starts a job with Ctrl-C at its default. pytest itself may run with SIGINT
ignored (a non-interactive shell starts background jobs so: ``make test &``, some CI runners),
and an ignored signal stays ignored across exec, so a plain child could not be interrupted at
all; the child restores Python's handler before the CLI runs, as a terminal's job has it.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

CHILD = (
    "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "from baselines.evaluation.cli import main; sys.exit(main(sys.argv[1:]))"
)


def start_cli(argv: Sequence[str]) -> subprocess.Popen[str]:
    """``nlink-eval ARGV`` in its own session (a signal to its group reaches no test process)."""
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, *argv],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env={**os.environ, "OPENBLAS_NUM_THREADS": "1"},
    )
