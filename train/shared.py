"""SB3 side of the size-generalising cyclic policy (``nlink-train ppo --features shared``).

The learned policy (:mod:`baselines.learned`) turns the named joint by ``c (1 + g)``, CCD's
action ``c`` times a learned gain. PPO learns the gain itself:

* :class:`CCDGainVecEnv` wraps the training ``VecEnv`` so that the agent's action is the gain
  ``g`` in ``[-1, 1]``, turned into the env's action ``clip(c (1 + g), -1, 1)`` with ``c`` read
  from the last observation, as the shipped policy reads it. PPO's Gaussian noise is then noise
  on the gain, proportional to CCD's step: near the target the exploring agent still moves by
  hundredths of a degree, where additive noise on the angle would throw it off.
* :class:`SharedCyclicPolicy` is SB3's ``ActorCriticPolicy`` with
  :class:`CyclicJointFeatures` (the named joint's features,
  :func:`baselines.learned.cyclic_joint_features`) and nothing of size ``n``: its actor MLP is
  the shipped ``trunk``, its ``action_net`` the ``head`` (SB3 starts it near zero, so the
  untrained mean gain is 0: CCD).
* :func:`export_actor` copies the actor into a :class:`baselines.learned.CyclicActor`, which
  acts on chains of any length in the plain env; :func:`export_run` writes the shipped files.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from torch import nn

from baselines.learned import (
    N_CYCLIC_FEATURES,
    LearnedSettings,
    cyclic_joint_features,
    n_links_of_cyclic_observation,
    save_learned,
)
from chain_env.constants import DEFAULT_ERROR_LIMIT

__all__ = [
    "LEARNED_SUBDIR",
    "CCDGainVecEnv",
    "CyclicJointFeatures",
    "SharedCyclicPolicy",
    "export_actor",
    "export_run",
]

LEARNED_SUBDIR = "learned"
"""Where a ``--features shared`` run keeps its exported actor (the shipped-policy files)."""


class CCDGainVecEnv(VecEnvWrapper):
    """The agent acts with a gain ``g`` on CCD's step: env action ``clip(c (1 + g), -1, 1)``.

    ``c = phi / max_step`` is CCD's action, ``phi`` the angle of the last observation's two CCD
    entries (cos, sin of ``p_n - p_j -> t - p_j``), exactly what
    :class:`baselines.learned.CyclicActor` computes from the same float32 observation. The
    gain is clipped to ``[-1, 1]`` first. Observations, rewards and infos pass unchanged.
    """

    def __init__(self, venv: VecEnv, max_step: float) -> None:
        super().__init__(venv)
        self.n_links = n_links_of_cyclic_observation(int(venv.observation_space.shape[0]))
        self.max_step = float(max_step)
        self._ccd = np.zeros((venv.num_envs, 1), dtype=np.float32)

    def _remember(self, obs: np.ndarray) -> None:
        n = self.n_links
        # float32 as the policy's torch features compute it, then widened for the product.
        phi = np.arctan2(obs[:, 3 * n + 9], obs[:, 3 * n + 8]).astype(np.float32)
        self._ccd = (phi / np.float32(self.max_step))[:, None]

    def reset(self) -> Any:
        """Reset the wrapped env and remember CCD's action for the first step."""
        obs = self.venv.reset()
        self._remember(obs)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Send ``clip(c (1 + clip(g)), -1, 1)`` for the gains ``actions``."""
        gain = np.clip(np.asarray(actions, dtype=np.float32).reshape(-1, 1), -1.0, 1.0)
        self.venv.step_async(np.clip(self._ccd * (1.0 + gain), -1.0, 1.0))

    def step_wait(self) -> Any:
        """Step, and remember CCD's action in the new (or, after an end, reset) observation."""
        obs, rewards, dones, infos = self.venv.step_wait()
        self._remember(obs)
        return obs, rewards, dones, infos


class CyclicJointFeatures(BaseFeaturesExtractor):
    """The named joint's features for the shared policy (no parameters, any ``n``)."""

    def __init__(
        self,
        observation_space: gymnasium.spaces.Box,
        max_step: float,
        error_limit: float = DEFAULT_ERROR_LIMIT,
    ) -> None:
        n_links_of_cyclic_observation(int(observation_space.shape[0]))  # a cyclic observation
        super().__init__(observation_space, features_dim=N_CYCLIC_FEATURES)
        self.max_step = float(max_step)
        self.error_limit = float(error_limit)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        """``(batch, N_CYCLIC_FEATURES)``."""
        return cyclic_joint_features(observations, self.max_step, self.error_limit)[1]


class SharedCyclicPolicy(ActorCriticPolicy):
    """PPO's actor-critic on the named joint's features; its action is CCD's gain.

    Extra keyword arguments: ``max_step`` [rad] and ``error_limit`` (the env's), for
    :class:`CyclicJointFeatures`. Train it on a :class:`CCDGainVecEnv`.
    """

    def __init__(
        self,
        observation_space: gymnasium.spaces.Space,
        action_space: gymnasium.spaces.Space,
        lr_schedule: Any,
        *args: Any,
        max_step: float = math.radians(10.0),
        error_limit: float = DEFAULT_ERROR_LIMIT,
        **kwargs: Any,
    ) -> None:
        if not isinstance(action_space, gymnasium.spaces.Box) or action_space.shape != (1,):
            raise ValueError(
                f"the shared policy acts in cyclic mode (1 action), got {action_space}"
            )
        kwargs["features_extractor_class"] = CyclicJointFeatures
        kwargs["features_extractor_kwargs"] = {"max_step": max_step, "error_limit": error_limit}
        super().__init__(observation_space, action_space, lr_schedule, *args, **kwargs)


def export_actor(policy: SharedCyclicPolicy) -> Any:
    """The policy's actor as a :class:`baselines.learned.CyclicActor` (weights copied)."""
    from baselines.learned import CyclicActor

    extractor = policy.features_extractor
    pi_net = policy.mlp_extractor.policy_net
    arch = [m.out_features for m in pi_net if isinstance(m, nn.Linear)]
    activation = "relu" if any(isinstance(m, nn.ReLU) for m in pi_net) else "tanh"
    actor = CyclicActor(arch, activation, extractor.max_step, extractor.error_limit)
    actor.trunk.load_state_dict(pi_net.state_dict())
    actor.head.load_state_dict(policy.action_net.state_dict())
    return actor.eval()


def export_run(
    policy: SharedCyclicPolicy,
    directory: str | Path,
    *,
    schedule: str,
    max_step_deg: tuple[float, ...],
    provenance: dict[str, Any],
) -> Path:
    """Write ``policy``'s actor into ``directory`` as the shipped files (``save_learned``)."""
    actor = export_actor(policy)
    arch = tuple(m.out_features for m in actor.trunk if isinstance(m, nn.Linear))
    activation = "relu" if any(isinstance(m, nn.ReLU) for m in actor.trunk) else "tanh"
    settings = LearnedSettings(
        schedule=schedule,
        max_step_deg=max_step_deg,
        error_limit=actor.error_limit,
        net_arch=arch,
        activation=activation,
        provenance=provenance,
    )
    return save_learned(actor, settings, directory)
