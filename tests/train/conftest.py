"""Shared fixtures of the ``train/`` tests: a training budget that runs in about a second."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
import torch

from train.config import Args
from train.config_cli import parse_args

torch.set_num_threads(1)

# One rollout of 2 envs x 64 steps, one epoch, a 16x16 network.
TINY = [
    "--n-links", "3",
    "--total-timesteps", "128",
    "--num-envs", "2",
    "--n-steps", "64",
    "--batch-size", "64",
    "--n-epochs", "1",
    "--net-arch", "16", "16",
]  # fmt: skip


@pytest.fixture
def tiny_argv() -> list[str]:
    """The flags of the tiny budget (a fresh list)."""
    return list(TINY)


@pytest.fixture
def tiny_args() -> Callable[..., Args]:
    """``tiny_args(out_dir, *extra)``: the tiny budget's :class:`Args`, no evaluation."""

    def make(out_dir: Path, *extra: str) -> Args:
        return parse_args([*TINY, "--out-dir", str(out_dir), "--eval-episodes", "0", *extra])

    return make
