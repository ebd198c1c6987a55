"""SB3 side of the size-generalising cyclic policy (``nlink-train ppo --features shared``).

:class:`SharedCyclicPolicy` is an ``ActorCriticPolicy`` whose actor is
:class:`baselines.learned.CyclicActor` piece for piece: the features extractor computes CCD's
action and the named joint's features (:func:`baselines.learned.cyclic_joint_features`), the
actor's MLP is the ``trunk``, ``action_net`` the two-output ``head``, and the Gaussian's mean
is the residual action ``c (1 + g) + b``. The critic has its own MLP on the same features. No
weight depends on ``n``: :func:`export_actor` copies the actor into a :class:`CyclicActor`
that acts on chains of any length, and :func:`export_run` writes it as the shipped files.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium
import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from baselines.learned import (
    N_CYCLIC_FEATURES,
    LearnedSettings,
    build_mlp,
    cyclic_joint_features,
    n_links_of_cyclic_observation,
    residual_action,
    save_learned,
)
from chain_env.constants import DEFAULT_ERROR_LIMIT

__all__ = [
    "LEARNED_SUBDIR",
    "CyclicJointFeatures",
    "ResidualExtractor",
    "SharedCyclicPolicy",
    "export_actor",
    "export_run",
]


LEARNED_SUBDIR = "learned"
"""Where a ``--features shared`` run keeps its exported actor (the shipped-policy files)."""


class CyclicJointFeatures(BaseFeaturesExtractor):
    """CCD's action (column 0) and the named joint's features, for the shared policy.

    No parameters and nothing of size ``n``: the same extractor reads cyclic observations of
    any length.
    """

    def __init__(
        self,
        observation_space: gymnasium.spaces.Box,
        max_step: float,
        error_limit: float = DEFAULT_ERROR_LIMIT,
    ) -> None:
        n_links_of_cyclic_observation(int(observation_space.shape[0]))  # a cyclic observation
        super().__init__(observation_space, features_dim=1 + N_CYCLIC_FEATURES)
        self.max_step = float(max_step)
        self.error_limit = float(error_limit)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        """``(batch, 1 + N_CYCLIC_FEATURES)``: CCD's action, then the network's inputs."""
        ccd_action, features = cyclic_joint_features(observations, self.max_step, self.error_limit)
        return torch.cat((ccd_action, features), dim=1)


class ResidualExtractor(nn.Module):
    """SB3's ``mlp_extractor`` for the shared policy: CCD's action rides along the actor latent.

    ``forward_actor`` returns ``(trunk(features), ccd_action)`` concatenated, so that
    :meth:`SharedCyclicPolicy._get_action_dist_from_latent` can form the residual mean; the
    critic sees the features only.
    """

    def __init__(
        self, feature_dim: int, pi: list[int], vf: list[int], activation_fn: type[nn.Module]
    ) -> None:
        super().__init__()
        inputs = feature_dim - 1
        self.policy_net = build_mlp([inputs, *pi], activation_fn)
        self.value_net = build_mlp([inputs, *vf], activation_fn)
        self.latent_dim_pi = (pi[-1] if pi else inputs) + 1
        self.latent_dim_vf = vf[-1] if vf else inputs

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Actor and critic latents."""
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        """``trunk(features)`` with CCD's action appended as the last column."""
        return torch.cat((self.policy_net(features[:, 1:]), features[:, :1]), dim=1)

    def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
        """The critic's latent."""
        return self.value_net(features[:, 1:])


class SharedCyclicPolicy(ActorCriticPolicy):
    """PPO's actor-critic with the residual, size-independent actor of cyclic mode.

    Extra keyword arguments: ``max_step`` [rad] and ``error_limit`` (the env's), passed to
    :class:`CyclicJointFeatures`. ``net_arch`` is a list (shared sizes) or ``{"pi", "vf"}``.
    The head starts near zero (orthogonal, gain 0.01), so the untrained policy's mean action is
    CCD's.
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

    def _build_mlp_extractor(self) -> None:
        arch = self.net_arch
        if isinstance(arch, dict):
            pi, vf = list(arch.get("pi", [])), list(arch.get("vf", []))
        else:
            pi = vf = list(arch)
        self.mlp_extractor = ResidualExtractor(self.features_dim, pi, vf, self.activation_fn)

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        hidden = self.mlp_extractor.latent_dim_pi - 1
        self.action_net = nn.Linear(hidden, 2)
        nn.init.orthogonal_(self.action_net.weight, gain=0.01)
        nn.init.zeros_(self.action_net.bias)
        # The optimizer must hold the new head's parameters, not the replaced one's.
        self.optimizer = self.optimizer_class(
            self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )

    def _get_action_dist_from_latent(self, latent_pi: torch.Tensor) -> Any:
        mean = residual_action(latent_pi[:, -1:], self.action_net(latent_pi[:, :-1]))
        return self.action_dist.proba_distribution(mean, self.log_std)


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
