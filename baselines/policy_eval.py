"""``nlink-eval policies``: baseline policies (and a PPO model) on the same seeded episodes."""

from __future__ import annotations

import csv
import math
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

DEFAULT_POLICIES_OUT = Path("results/policies")


class Predictor(Protocol):
    """Anything with SB3's ``predict`` (a trained model or a baseline policy)."""

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = False,
    ) -> tuple[Any, Any]:
        """Return ``(action, next_state)``."""
        ...


def _make_agent(policy: Any, env: Any) -> Any:
    # A class (CCDPolicy) or any other callable without ``predict`` is a factory taking the
    # env, since the baseline policies read the env's exact state; anything else is used as is.
    if isinstance(policy, type) or (callable(policy) and not hasattr(policy, "predict")):
        return policy(env)
    if not hasattr(policy, "predict"):
        raise ValueError(
            f"policy must have a predict method or build one from the env, got {policy!r}"
        )
    return policy


def evaluate_policy(
    policy: Predictor | Callable[[Any], Predictor],
    env_kwargs: Mapping[str, Any],
    episodes: int,
    seed: int,
    max_cycles: int | None,
    *,
    name: str | None = None,
) -> list[dict[str, Any]]:
    """Run ``policy`` on ``episodes`` seeded episodes of ``NLinkChain-v0``.

    Episode ``e`` starts with ``reset(seed=seed + e)`` (random targets unless ``env_kwargs``
    fixes one), so every policy given the same ``env_kwargs`` and ``seed`` sees the same
    episodes. It runs until the env terminates (reached) or truncates at ``max_cycles`` env
    steps (cycles in cyclic mode; steps moving every joint in joints mode).

    Args:
        policy: An object with SB3's ``predict(obs, state, episode_start, deterministic)``, or a
            factory called once with the env (e.g. the class ``CCDPolicy``).
        env_kwargs: Keyword arguments of ``gymnasium.make("NLinkChain-v0", ...)``, without
            ``max_cycles``.
        episodes: Number of episodes, >= 1.
        seed: Seed of the first episode.
        max_cycles: The cap in env steps; ``None`` for the env's default ``10000 n``.
        name: The ``policy`` column; default the class name of the policy.

    Returns:
        One dict per episode: ``policy``, ``episode``, ``seed``, ``success``, ``cycles``,
        ``joint_updates``, ``final_error``, ``episode_return``, ``time_s``, ``target_x``,
        ``target_y``, and the env settings ``n_links``, ``max_step_deg``, ``action_mode``,
        ``schedule``, ``max_cycles``.

    Raises:
        ValueError: On ``episodes < 1``, a non-integer ``seed``, ``max_cycles`` in
            ``env_kwargs`` or a bad ``policy``.
    """
    import gymnasium

    import chain_env  # noqa: F401  (registers NLinkChain-v0)

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if "max_cycles" in env_kwargs:
        raise ValueError("pass the cap as max_cycles, not in env_kwargs")
    kwargs = dict(env_kwargs)
    if max_cycles is not None:
        kwargs["max_cycles"] = max_cycles
    env = gymnasium.make("NLinkChain-v0", **kwargs)
    try:
        agent = _make_agent(policy, env)
        label = name or type(agent).__name__
        base = env.unwrapped
        cap = base.max_cycles
        episodes_out: list[dict[str, Any]] = []
        for episode in range(episodes):
            obs, info = env.reset(seed=seed + episode)
            target = base.target
            state = None
            episode_start = np.ones((1,), dtype=bool)
            terminated = truncated = False
            total = 0.0
            steps = 0
            start = time.perf_counter()
            # The env truncates itself at its cap; the step count is a guard for one that does not.
            while not (terminated or truncated) and steps < cap:
                action, state = agent.predict(
                    obs, state=state, episode_start=episode_start, deterministic=True
                )
                episode_start = np.zeros((1,), dtype=bool)
                obs, reward, terminated, truncated, info = env.step(action)
                total += float(reward)
                steps += 1
            episodes_out.append(
                {
                    "policy": label,
                    "episode": episode,
                    "seed": seed + episode,
                    "success": bool(info["is_success"]),
                    "cycles": int(info["cycles"]),
                    "joint_updates": int(info["joint_updates"]),
                    "final_error": float(info["error"]),
                    "episode_return": total,
                    "time_s": time.perf_counter() - start,
                    "target_x": float(target[0]),
                    "target_y": float(target[1]),
                    "n_links": int(base.n_links),
                    "max_step_deg": math.degrees(base.max_step),
                    "action_mode": str(base.action_mode),
                    "schedule": str(base.schedule),
                    "max_cycles": int(cap),
                }
            )
        return episodes_out
    finally:
        env.close()


POLICY_COLUMNS: tuple[str, ...] = (
    "policy",
    "episode",
    "seed",
    "success",
    "cycles",
    "joint_updates",
    "final_error",
    "episode_return",
    "time_s",
    "target_x",
    "target_y",
    "n_links",
    "max_step_deg",
    "action_mode",
    "schedule",
    "max_cycles",
)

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


def _percentile(values: Sequence[float], q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=np.float64), q)) if values else math.nan


def _policies_markdown(rows: Sequence[Mapping[str, Any]], settings: Mapping[str, Any]) -> str:
    from baselines.report import format_count, format_sig, markdown_table

    lines = [
        "# NLinkChain: policies on seeded episodes",
        "",
        ", ".join(f"{k} = {v}" for k, v in settings.items()),
        "",
        "Success = error under 0.01 within the cap. Cycles are env steps (one joint moved in "
        "cyclic mode; every joint may move in joints mode); their median and 90th percentile "
        "are over the successful episodes only. Joint updates and final error are medians over "
        "all episodes.",
        "",
    ]
    body = []
    names = list(dict.fromkeys(str(r["policy"]) for r in rows))
    for name in names:
        mine = [r for r in rows if r["policy"] == name]
        ok = [r for r in mine if r["success"]]
        cycles = [float(r["cycles"]) for r in ok]
        body.append(
            [
                name,
                f"{len(ok)} / {len(mine)} ({100.0 * len(ok) / len(mine):.0f} %)",
                format_count(_percentile(cycles, 50)),
                format_sig(_percentile(cycles, 90)),
                format_count(_percentile([float(r["joint_updates"]) for r in mine], 50)),
                f"{_percentile([float(r['final_error']) for r in mine], 50):.4g}",
            ]
        )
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
        ValueError: On bad arguments, or a PPO file that does not exist.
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
            "evaluate it with train.ppo.evaluate_run(run_dir), which restores the statistics"
        )
    if ppo_schedule not in ("ccd", "iccd"):
        raise ValueError(f"ppo_schedule must be 'ccd' or 'iccd', got {ppo_schedule!r}")
    base_kwargs = {"n_links": n_links, "max_step_deg": max_step_deg, "action_mode": action_mode}
    cyclic = action_mode == "cyclic"
    rows: list[dict[str, Any]] = []
    for name, factory, schedule in _baseline_policies(action_mode):
        # The schedule only means something in cyclic mode (the env warns otherwise).
        kwargs = dict(base_kwargs, schedule=schedule) if cyclic else base_kwargs
        rows += evaluate_policy(factory, kwargs, episodes, seed, max_cycles, name=name)
    if ppo is not None:
        warnings.warn(PPO_WARNING, stacklevel=2)
        from stable_baselines3 import PPO

        model = PPO.load(str(ppo), device="cpu")
        kwargs = dict(base_kwargs, schedule=ppo_schedule) if cyclic else base_kwargs
        rows += evaluate_policy(model, kwargs, episodes, seed, max_cycles, name="PPO")
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "policies.csv"
    with csv_path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=POLICY_COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row[k] for k in POLICY_COLUMNS})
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
