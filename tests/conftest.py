"""Shared test configuration: a derandomised hypothesis profile and a headless matplotlib."""

from __future__ import annotations

import os

# Before anything imports matplotlib: render_mode="human" must not need a display in CI.
os.environ.setdefault("MPLBACKEND", "Agg")

from hypothesis import settings

# Derandomised so that a failure reproduces on every machine (numpy's own CI profile).
settings.register_profile("ci", derandomize=True, deadline=None, database=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
