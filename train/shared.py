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

import dataclasses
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
    build_mlp,
    cyclic_joint_features,
    save_learned,
)
from chain_env.constants import DEFAULT_ERROR_LIMIT
from chain_env.observation import ObservationLayout

__all__ = [
    "LEARNED_SUBDIR",
    "N_JOINT_FEATURES",
    "CCDGainVecEnv",
    "CyclicJointFeatures",
    "JointsFeatures",
    "PooledJointsExtractor",
    "SharedCyclicPolicy",
    "SharedJointsPolicy",
    "export_actor",
    "export_run",
    "joints_features",
    "joints_policy_at",
    "ship_run",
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
        self._layout = ObservationLayout.from_size(venv.observation_space.shape[0], cyclic=True)
        self.n_links = self._layout.n_links
        self.max_step = float(max_step)
        self._ccd = np.zeros((venv.num_envs, 1), dtype=np.float32)

    def _remember(self, obs: np.ndarray) -> None:
        cos_sin = self._layout.ccd_angle.start
        # float32 as the policy's torch features compute it, then widened for the product.
        phi = np.arctan2(obs[:, cos_sin + 1], obs[:, cos_sin]).astype(np.float32)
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
        ObservationLayout.from_size(observation_space.shape[0], cyclic=True)  # or ValueError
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
        self.max_step = float(max_step)
        self.error_limit = float(error_limit)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        # SB3 rebuilds a saved policy from these: keep the features' settings among them.
        data = super()._get_constructor_parameters()
        data.update(max_step=self.max_step, error_limit=self.error_limit)
        return data


def export_actor(
    policy: ActorCriticPolicy, max_step: float | None = None, error_limit: float | None = None
) -> Any:
    """The policy's actor as a :class:`baselines.learned.CyclicActor` (weights copied).

    ``max_step`` [rad] and ``error_limit`` default to the policy's features extractor's; a
    policy fed precomputed features (:mod:`train.mixed`) has none and passes them.
    """
    from baselines.learned import CyclicActor

    extractor = policy.features_extractor
    max_step = extractor.max_step if max_step is None else max_step
    error_limit = extractor.error_limit if error_limit is None else error_limit
    pi_net = policy.mlp_extractor.policy_net
    arch = [m.out_features for m in pi_net if isinstance(m, nn.Linear)]
    activation = "relu" if any(isinstance(m, nn.ReLU) for m in pi_net) else "tanh"
    actor = CyclicActor(arch, activation, max_step, error_limit)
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
    error_limit: float | None = None,
) -> Path:
    """Write ``policy``'s actor into ``directory`` as the shipped files (``save_learned``).

    ``error_limit``: as :func:`export_actor`'s (``None``: the features extractor's).
    """
    actor = export_actor(policy, math.radians(max_step_deg[0]), error_limit)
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


def ship_run(run_dir: str | Path, directory: str | Path | None = None) -> Path:
    """Copy a trained cyclic shared run's exported policy as the shipped files.

    The weights are copied as they are; the settings get as provenance the run's directory
    name, its ``Args`` (``config.json``), what it was chosen on (``selection``: its
    ``validation.csv``, the validation split's episodes, :mod:`train.selection`) and its
    evaluation (``evaluation``: ``eval.csv``, the reported split's, every length it was
    evaluated at), so the shipped JSON says how the policy was made, chosen and what it reached.

    Args:
        run_dir: A run of ``nlink-train ppo --features shared --action-mode cyclic``.
        directory: Where to write; ``None``: the package's ``baselines/data/learned/``.

    Raises:
        ValueError: If ``run_dir`` holds no trained cyclic shared run with its exported policy,
            or no ``validation.csv`` to record its selection by
            (:class:`train.selection.SelectionError`, naming the file; nothing written).
    """
    import csv
    import json
    import shutil

    from baselines.learned import LEARNED_DIR, SETTINGS_FILE, WEIGHTS_FILE, load_learned
    from train.eval_table import VALIDATION_CSV
    from train.selection import read_validation

    run = Path(run_dir)
    try:
        config = json.loads((run / "config.json").read_text(encoding="utf-8"))
        args = config["args"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{str(run)!r} holds no run's config.json ({exc})") from None
    if config.get("status") != "trained" or args.get("features") != "shared":
        raise ValueError(f"{str(run)!r} is not a trained run of features 'shared'")
    source = run / LEARNED_SUBDIR
    policy = load_learned(args["max_step_deg"], source)  # refuses malformed files
    read_validation(run)  # a run is shipped on its validation numbers: refuse one without
    with (run / VALIDATION_CSV).open(newline="", encoding="utf-8") as handle:
        chosen_on = list(csv.DictReader(handle))
    evaluation = []
    if (run / "eval.csv").is_file():
        with (run / "eval.csv").open(newline="", encoding="utf-8") as handle:
            evaluation = list(csv.DictReader(handle))
    target = LEARNED_DIR if directory is None else Path(directory)
    target.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source / WEIGHTS_FILE, target / WEIGHTS_FILE)
    provenance = dict(policy.settings.provenance)
    provenance.update(run=run.name, args=args, timesteps=config.get("timesteps"))
    provenance["selection"] = {"file": VALIDATION_CSV, "split": "validation", "rows": chosen_on}
    provenance["evaluation"] = evaluation
    settings = dataclasses.replace(policy.settings, provenance=provenance)
    text = json.dumps(settings.to_json(), indent=2, sort_keys=True) + "\n"
    (target / SETTINGS_FILE).write_text(text, encoding="utf-8")
    return target


# ---------------------------------------------------------------------------------------------
# Joints mode: every joint moves, one shared network per joint, joints see each other by pooling
# ---------------------------------------------------------------------------------------------

N_JOINT_FEATURES = 14
"""Per-joint inputs of the joints-mode shared policy (:func:`joints_features`)."""


def joints_features(obs: torch.Tensor, error_limit: float = DEFAULT_ERROR_LIMIT) -> torch.Tensor:
    """Per-joint features ``(batch, n, N_JOINT_FEATURES)`` of joints-mode observations of any n.

    For joint ``i`` (unit links, lengths over ``L``): the lever ``u = p_n - p_i`` and the target
    direction ``w = t - p_i`` (2 each), cos and sin of CCD's angle from ``u`` to ``w`` (``(1,
    0)`` where either is zero), the Jacobian-transpose terms ``cross(u, d)`` and ``cross(u,
    f)`` for the offset ``d`` and fine offset ``f``, its place ``i / (n - 1)``; and, the same
    for every joint, ``d``, ``f`` and ``log(e / eps) / 5``.
    """
    layout = ObservationLayout.from_size(obs.shape[-1], cyclic=False)
    n = layout.n_links
    theta = torch.cumsum(torch.atan2(obs[:, layout.sin], obs[:, layout.cos]), dim=1)
    links = torch.stack((torch.cos(theta), torch.sin(theta)), dim=-1) / n
    joints = torch.cumsum(links, dim=1) - links  # p_0 .. p_{n-1} over L
    end = obs[:, None, layout.end]
    target = obs[:, None, layout.target]
    offset = obs[:, layout.offset]
    fine = obs[:, layout.fine]
    u = end - joints
    w = target - joints
    cross = u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0]
    dot = (u * w).sum(dim=-1)
    norm = torch.sqrt(cross * cross + dot * dot)
    zero = norm <= 1e-12
    safe = torch.where(zero, torch.ones_like(norm), norm)
    ccd_cos = torch.where(zero, torch.ones_like(norm), dot / safe)
    ccd_sin = torch.where(zero, torch.zeros_like(norm), cross / safe)
    jt_coarse = u[..., 0] * offset[:, None, 1] - u[..., 1] * offset[:, None, 0]
    jt_fine = u[..., 0] * fine[:, None, 1] - u[..., 1] * fine[:, None, 0]
    place = torch.arange(n, dtype=obs.dtype) / max(n - 1, 1)
    error = torch.linalg.vector_norm(offset, dim=1)
    log_error = torch.log(torch.clamp(error / (error_limit / n), min=1e-12)) / 5.0
    batch = obs.shape[0]
    per_joint = torch.stack(
        (ccd_cos, ccd_sin, jt_coarse * n, jt_fine, place.expand(batch, n)), dim=-1
    )
    shared = torch.cat((offset, fine, log_error[:, None]), dim=1)[:, None, :].expand(batch, n, 5)
    return torch.cat((u * n / max(n, 1), w, per_joint, shared), dim=-1)


class JointsFeatures(BaseFeaturesExtractor):
    """:func:`joints_features`, flattened to ``(batch, n * N_JOINT_FEATURES)`` for SB3."""

    def __init__(
        self, observation_space: gymnasium.spaces.Box, error_limit: float = DEFAULT_ERROR_LIMIT
    ) -> None:
        n = ObservationLayout.from_size(observation_space.shape[0], cyclic=False).n_links
        super().__init__(observation_space, features_dim=n * N_JOINT_FEATURES)
        self.error_limit = float(error_limit)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        """The per-joint features, flattened joint after joint."""
        return joints_features(observations, self.error_limit).flatten(1)


class PooledJointsExtractor(nn.Module):
    """Per-joint encoder shared by every joint, a mean over joints, per-joint actor latents.

    ``e_i = encoder(x_i)``, ``c = mean_i e_i``; the actor's latent of joint ``i`` is
    ``actor(e_i, c)`` (so each joint sees the others through ``c``), the critic's is
    ``critic(c)``. Every weight is shared over joints, none depends on ``n``.
    """

    def __init__(self, hidden: list[int], activation_fn: type[nn.Module]) -> None:
        super().__init__()
        width = hidden[-1]
        self.encoder = build_mlp([N_JOINT_FEATURES, *hidden], activation_fn)
        self.actor = build_mlp([2 * width, width], activation_fn)
        self.critic = build_mlp([width, width], activation_fn)
        self.width = width
        self.latent_dim_pi = width  # per joint; the per-joint action head reads it
        self.latent_dim_vf = width

    def _encode(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = features.reshape(features.shape[0], -1, N_JOINT_FEATURES)
        e = self.encoder(x)
        return e, e.mean(dim=1)

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Actor latents ``(batch, n, width)`` and critic latent ``(batch, width)``."""
        e, context = self._encode(features)
        return self._actor(e, context), self.critic(context)

    def _actor(self, e: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        return self.actor(torch.cat((e, context[:, None, :].expand_as(e)), dim=-1))

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        """Actor latents ``(batch, n, width)``."""
        e, context = self._encode(features)
        return self._actor(e, context)

    def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
        """Critic latent ``(batch, width)``."""
        return self.critic(self._encode(features)[1])


class _PerJointHead(nn.Module):
    """One linear map from a joint's latent to its action, the same for every joint."""

    def __init__(self, width: int) -> None:
        super().__init__()
        self.linear = nn.Linear(width, 1)

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        return self.linear(latent).squeeze(-1)


class SharedJointsPolicy(ActorCriticPolicy):
    """PPO's actor-critic for joints mode whose weights do not depend on ``n``.

    Per-joint features (:func:`joints_features`), :class:`PooledJointsExtractor`, a per-joint
    linear action head and one log standard deviation shared by every joint. The same state
    dict loads into the policy of any ``n`` (:func:`joints_policy_at`). ``net_arch`` is the
    encoder's hidden sizes (a list, or ``{"pi": [...]}``).
    """

    def __init__(
        self,
        observation_space: gymnasium.spaces.Space,
        action_space: gymnasium.spaces.Space,
        lr_schedule: Any,
        *args: Any,
        error_limit: float = DEFAULT_ERROR_LIMIT,
        **kwargs: Any,
    ) -> None:
        n = ObservationLayout.from_size(observation_space.shape[0], cyclic=False).n_links
        if not isinstance(action_space, gymnasium.spaces.Box) or action_space.shape != (n,):
            raise ValueError(
                f"a joints-mode policy of n = {n} acts with {n} actions, got {action_space}"
            )
        kwargs["features_extractor_class"] = JointsFeatures
        kwargs["features_extractor_kwargs"] = {"error_limit": error_limit}
        super().__init__(observation_space, action_space, lr_schedule, *args, **kwargs)
        self.error_limit = float(error_limit)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        # SB3 rebuilds a saved policy (and joints_policy_at another n) from these.
        data = super()._get_constructor_parameters()
        data.update(error_limit=self.error_limit)
        return data

    def _build_mlp_extractor(self) -> None:
        arch = self.net_arch
        hidden = list(arch.get("pi", [64, 64])) if isinstance(arch, dict) else list(arch)
        self.mlp_extractor = PooledJointsExtractor(hidden, self.activation_fn)

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        self.action_net = _PerJointHead(self.mlp_extractor.width)
        nn.init.orthogonal_(self.action_net.linear.weight, gain=0.01)
        nn.init.zeros_(self.action_net.linear.bias)
        self.log_std = nn.Parameter(torch.full((1,), float(self.log_std_init)))
        # The optimizer must hold the replaced head and log std, not the originals.
        self.optimizer = self.optimizer_class(
            self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )


def joints_policy_at(policy: SharedJointsPolicy, n_links: int) -> SharedJointsPolicy:
    """``policy``'s weights in a policy for chains of ``n_links`` (its spaces, same weights)."""
    low, high = ObservationLayout(n_links, cyclic=False).bounds()
    obs_space = gymnasium.spaces.Box(low, high, dtype=np.float32)
    act_space = gymnasium.spaces.Box(-1.0, 1.0, (n_links,), dtype=np.float32)
    kwargs = dict(policy._get_constructor_parameters())
    for name in ("observation_space", "action_space", "lr_schedule"):
        kwargs.pop(name, None)
    other = type(policy)(obs_space, act_space, lambda _: 0.0, **kwargs)
    other.load_state_dict(policy.state_dict())
    return other.eval()
