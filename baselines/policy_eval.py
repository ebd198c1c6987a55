"""``nlink-eval policies``: baseline policies (and a PPO model) on the same seeded episodes.

The episodes, their rows and the summary are those of :mod:`baselines.episodes`; this module
picks the policies, writes ``policies.csv`` and formats ``policies.md``.
"""

from __future__ import annotations

import csv
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from baselines.episodes import EPISODE_COLUMNS, run_episodes, summarize_by_policy
from chain_env.constants import DEFAULT_ERROR_LIMIT

__all__ = ["DEFAULT_POLICIES_OUT", "PPO_WARNING", "run_policies"]

DEFAULT_POLICIES_OUT = Path("results/policies")

PPO_WARNING = (
    "loading an SB3 model unpickles code from its zip file: load only models you trained "
    "yourself (SB3 #1831)"
)


def _baseline_policies(action_mode: str) -> list[tuple[str, Any, str]]:
    """``(name, class, schedule)`` of every baseline policy that drives ``action_mode``.

    CCD and iCCD first, then the comparator policies of :mod:`baselines.policies` whose
    ``modes`` include ``action_mode`` (JT and DLS move every joint: joints mode only).
    """
    from baselines import policies

    names = ["CCDPolicy", "ICCDPolicy"]
    names += [name for name in policies.__all__ if name not in names]
    found: list[tuple[str, Any, str]] = []
    for name in names:
        cls = getattr(policies, name)
        if action_mode in getattr(cls, "modes", ()):
            found.append((name, cls, str(getattr(cls, "schedule", "ccd"))))
    return found


def _policies_markdown(rows: Sequence[Mapping[str, Any]], settings: Mapping[str, Any]) -> str:
    from baselines.report import format_count, format_sig, markdown_table

    lines = [
        "# NLinkChain: policies on seeded episodes",
        "",
        ", ".join(f"{k} = {v}" for k, v in settings.items()),
        "",
        f"Success = error under {DEFAULT_ERROR_LIMIT:g} within the cap. Cycles are env steps "
        "(one joint moved in cyclic mode; every joint may move in joints mode); their median "
        "and 90th percentile are over the successful episodes only. Joint updates and final "
        "error are medians over all episodes.",
        "",
    ]
    body = [
        [
            str(row["policy"]),
            f"{row['successes']} / {row['episodes']} "
            f"({100.0 * row['successes'] / row['episodes']:.0f} %)",
            format_count(row["cycles_median"]),
            format_sig(row["cycles_p90"]),
            format_count(row["joint_updates_median"]),
            f"{row['final_error_median']:.4g}",
        ]
        for row in summarize_by_policy(rows)
    ]
    lines += markdown_table(
        [
            "policy",
            "success",
            "median cycles (successes)",
            "p90 cycles (successes)",
            "median joint updates",
            "median final error",
        ],
        body,
    )
    return "\n".join(lines) + "\n"


def _check_sb3_zip(path: Path) -> None:
    """Refuse a file that is not an SB3 model zip before any episode runs.

    An SB3 zip holds ``data`` (the model's settings, a JSON object) and ``policy.pth`` (the
    network's weights); without them ``PPO.load`` fails with an ``AssertionError``.

    Raises:
        ValueError: Naming the path and what is missing.
    """
    import json
    import zipfile

    what = f"PPO model {str(path)!r} is not a stable-baselines3 model zip"
    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
            missing = [name for name in ("data", "policy.pth") if name not in names]
            if missing:
                raise ValueError(f"{what}: it has no {' and no '.join(missing)}")
            try:
                data = json.loads(archive.read("data").decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError):
                data = None
            if not isinstance(data, dict):
                raise ValueError(f"{what}: its 'data' is not a JSON object")
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError) as exc:
        raise ValueError(f"{what}: {exc}") from None


def run_policies(
    n_links: int,
    max_step_deg: float,
    episodes: int,
    seed: int,
    *,
    action_mode: str = "cyclic",
    ppo: str | Path | None = None,
    ppo_schedule: str = "ccd",
    out: str | Path = DEFAULT_POLICIES_OUT,
    max_cycles: int | None = None,
) -> tuple[Path, Path, list[dict[str, Any]]]:
    """Evaluate the baseline policies (and a PPO model) on the same seeded episodes.

    In cyclic mode each cyclic policy runs in an env with its own schedule (CCD in a ``ccd``
    env, iCCD in an ``iccd`` env); the episodes (targets) are the same since the schedule draws
    nothing from the RNG. A PPO model runs in an env with this command's settings (in cyclic
    mode with ``ppo_schedule``, the schedule it was trained with).

    Args:
        n_links: Links of the chain.
        max_step_deg: Max step [deg].
        episodes: Episodes per policy.
        seed: Episode ``e`` resets with ``seed + e``.
        action_mode: ``"cyclic"`` or ``"joints"``.
        ppo: Path of an SB3 PPO ``.zip`` (unpickled: only a model you trained), or ``None``.
        ppo_schedule: Schedule of the PPO model's env in cyclic mode.
        out: Output directory.
        max_cycles: Cap in env steps; ``None`` for ``10000 * n_links``.

    Returns:
        The paths of ``policies.csv`` and ``policies.md`` and the rows.

    Raises:
        ValueError: On bad arguments, a PPO file that does not exist or is not an SB3 model
            zip, or an output directory that cannot be written (all before any episode).
    """
    out_dir = Path(out)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"out {str(out_dir)!r} exists and is not a directory")
    if action_mode not in ("joints", "cyclic"):
        raise ValueError(f"action_mode must be 'joints' or 'cyclic', got {action_mode!r}")
    if ppo is not None and not Path(ppo).is_file():
        raise ValueError(f"PPO model {str(ppo)!r} is not a file")
    if ppo is not None and (Path(ppo).parent / "vecnormalize.pkl").is_file():
        # The zip alone would see unnormalised observations and be evaluated wrongly.
        raise ValueError(
            f"PPO model {str(ppo)!r} was trained with VecNormalize (vecnormalize.pkl beside it); "
            "evaluate it with train.evaluate.evaluate_run(run_dir), which restores the statistics"
        )
    if ppo_schedule not in ("ccd", "iccd"):
        raise ValueError(f"ppo_schedule must be 'ccd' or 'iccd', got {ppo_schedule!r}")
    if ppo is not None:
        _check_sb3_zip(Path(ppo))
    # The output is checked (created and written to) before the episodes, not after them.
    from baselines.runner import prepare_output_dir

    prepare_output_dir(out_dir, files=("policies.csv", "policies.md"))
    base_kwargs = {"n_links": n_links, "max_step_deg": max_step_deg, "action_mode": action_mode}
    cyclic = action_mode == "cyclic"
    rows: list[dict[str, Any]] = []
    for name, factory, schedule in _baseline_policies(action_mode):
        # The schedule only means something in cyclic mode (the env warns otherwise).
        kwargs = dict(base_kwargs, schedule=schedule) if cyclic else base_kwargs
        rows += run_episodes(factory, kwargs, episodes, seed, max_cycles, name=name)
    if ppo is not None:
        warnings.warn(PPO_WARNING, stacklevel=2)
        from stable_baselines3 import PPO

        try:
            model = PPO.load(str(ppo), device="cpu")
        except Exception as exc:  # SB3 asserts on a zip it cannot use
            raise ValueError(f"PPO model {str(ppo)!r} could not be loaded: {exc!r}") from None
        kwargs = dict(base_kwargs, schedule=ppo_schedule) if cyclic else base_kwargs
        rows += run_episodes(model, kwargs, episodes, seed, max_cycles, name="PPO")
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "policies.csv"
    with csv_path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=EPISODE_COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row[k] for k in EPISODE_COLUMNS})
    settings = {
        "n_links": n_links,
        "max step": f"{max_step_deg:g}°",
        "action mode": action_mode,
        "episodes": episodes,
        "seeds": f"{seed}..{seed + episodes - 1}",
        "cap": rows[0]["max_cycles"] if rows else max_cycles,
    }
    md_path = out_dir / "policies.md"
    md_path.write_text(_policies_markdown(rows, settings), encoding="utf-8")
    return csv_path, md_path, rows
