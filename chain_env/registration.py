"""Every id ``chain_env`` registers with Gymnasium: the two configurable ids and the suite.

* ``NLinkChain-v0``: the configurable task; with no arguments, the paper's cap of ``10000 n``
  cycles (the benchmark's evaluation episode) and no ``TimeLimit``.
* ``NLinkChainGoal-v0``: the same dynamics with dict observations for HER; short episodes of
  :data:`GOAL_EPISODE_STEPS` steps by default (as Gymnasium-Robotics' reach tasks).
* :data:`SUITE_IDS`: ``NLinkChain-n{N}-{mode}-v0`` for ``N`` in :data:`SUITE_LINKS` and both
  action modes, at 10°: fixed settings and a trainable horizon in the spec's
  ``max_episode_steps`` (:func:`suite_horizon`), so that clients that take only an id (SB3 given
  a string, CleanRL's ``--env-id``, the RL Zoo without ``env_kwargs``) see episodes end.
* :data:`GOAL_SUITE_IDS`: ``NLinkChainGoal-n{N}-joints-v0``, the goal env at the same sizes in
  joints mode, :data:`GOAL_EPISODE_STEPS` steps.

A suite episode is a training episode; the benchmark's evaluation is the paper's: success is
``error < 0.01`` within ``10000 n`` cycles, the cap of ``NLinkChain-v0`` (and of
``nlink-eval policies``). The README's suite table says the same.
"""

from __future__ import annotations

import gymnasium

from chain_env.constants import GOAL_EPISODE_STEPS, MAX_CYCLES_PER_LINK, TRAINING_CYCLES_PER_LINK

__all__ = [
    "ENV_IDS",
    "GOAL_EPISODE_STEPS",
    "GOAL_SUITE_IDS",
    "SUITE_IDS",
    "SUITE_LINKS",
    "SUITE_MAX_STEP_DEG",
    "SUITE_MODES",
    "eval_cap",
    "register_all",
    "suite_horizon",
    "suite_id",
]

ENV_IDS: tuple[str, ...] = ("NLinkChain-v0", "NLinkChainGoal-v0")
SUITE_LINKS: tuple[int, ...] = (10, 20, 50, 100)
SUITE_MODES: tuple[str, ...] = ("joints", "cyclic")
SUITE_MAX_STEP_DEG = 10.0

# A joints-mode step moves every joint, so 50 n steps leave time for the final approach; a
# cyclic step moves one joint, and CCD's p90 at n = 10 is about 180 n cycles (docs/ppo.md), so
# cyclic mode gets twice as long: chain_env.constants.TRAINING_CYCLES_PER_LINK, the horizons
# nlink-train ppo trains with by default.


def suite_horizon(n_links: int, action_mode: str) -> int:
    """The suite's episode length (``max_episode_steps``) for ``n_links`` and the mode."""
    return TRAINING_CYCLES_PER_LINK[action_mode] * n_links


def eval_cap(n_links: int) -> int:
    """The benchmark's evaluation cap for ``n_links`` (the paper's ``10000 n``)."""
    return MAX_CYCLES_PER_LINK * n_links


def suite_id(n_links: int, action_mode: str, goal: bool = False) -> str:
    """The registered id of a suite task, e.g. ``suite_id(10, "cyclic")``."""
    return f"NLinkChain{'Goal' if goal else ''}-n{n_links}-{action_mode}-v0"


SUITE_IDS: tuple[str, ...] = tuple(suite_id(n, m) for n in SUITE_LINKS for m in SUITE_MODES)
GOAL_SUITE_IDS: tuple[str, ...] = tuple(suite_id(n, "joints", goal=True) for n in SUITE_LINKS)


def register_all() -> None:
    """Register every id (called once, by ``import chain_env``)."""
    # The entry points wrap the env in EnvChecker: Gymnasium's passive checker without a bug
    # that a refused first reset triggers (chain_env.envs.checker).
    gymnasium.register(
        id="NLinkChain-v0",
        entry_point="chain_env.envs.checker:make_nlink_chain",
        vector_entry_point="chain_env.envs.vector:NLinkChainVectorEnv",
        # The env truncates itself at max_cycles, which depends on n_links: no TimeLimit.
        max_episode_steps=None,
        disable_env_checker=True,
    )
    gymnasium.register(
        id="NLinkChainGoal-v0",
        entry_point="chain_env.envs.checker:make_nlink_chain_goal",
        max_episode_steps=GOAL_EPISODE_STEPS,
        disable_env_checker=True,
    )
    for n in SUITE_LINKS:
        for mode in SUITE_MODES:
            horizon = suite_horizon(n, mode)
            kwargs = {"n_links": n, "action_mode": mode, "max_step_deg": SUITE_MAX_STEP_DEG}
            gymnasium.register(
                id=suite_id(n, mode),
                entry_point="chain_env.envs.checker:make_nlink_chain",
                vector_entry_point="chain_env.envs.vector:NLinkChainVectorEnv",
                max_episode_steps=horizon,
                kwargs={**kwargs, "max_cycles": horizon},
                disable_env_checker=True,
            )
        gymnasium.register(
            id=suite_id(n, "joints", goal=True),
            entry_point="chain_env.envs.checker:make_nlink_chain_goal",
            max_episode_steps=GOAL_EPISODE_STEPS,
            kwargs={"n_links": n, "max_step_deg": SUITE_MAX_STEP_DEG},
            disable_env_checker=True,
        )
