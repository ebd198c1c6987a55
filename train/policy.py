"""The trained PPO policy: its input features, acting on raw observations, loading a run.

* :class:`KinematicFeatures`: the SB3 features extractor of ``--features kinematic`` (the
  observation plus per-joint chain geometry), inside the policy so ``model.zip`` alone acts on
  raw env observations;
* :class:`PPOPolicy`: a trained model with its frozen observation statistics, with SB3's
  ``predict`` signature on one observation or a batch (the harness's one loader of a PPO run,
  :mod:`baselines.evaluation.ppo_run`, defines it and :func:`load_vecnormalize`; both are
  importable from here);
* :func:`load_policy`: a :class:`PPOPolicy` from the paths the caller gives (the model, and
  the ``VecNormalize`` statistics only when passed: :func:`load_vecnormalize`).

**Warning:** SB3's ``model.zip`` is unpickled on load (SB3 stores the policy class with
``cloudpickle``), so loading one runs code chosen by whoever wrote the file: load only runs you
trust. ``vecnormalize.pkl`` is read only when its path is given, with an unpickler restricted
to the classes the statistics hold.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from baselines.evaluation.ppo_run import (
    MODEL_FILE,
    VECNORM_FILE,
    PPOPolicy,
    check_model_spaces,
    load_model,
    load_vecnormalize,
)
from chain_env import task
from chain_env.observation import ObservationLayout
from train.config import CONFIG_FILE
from train.config_cli import read_run_args

__all__ = [  # PPOPolicy, load_vecnormalize and the file names: from baselines.evaluation.ppo_run
    "ENV_SETTINGS",
    "MODEL_FILE",
    "VECNORM_FILE",
    "KinematicFeatures",
    "PPOPolicy",
    "load_policy",
    "load_vecnormalize",
]

ENV_SETTINGS: tuple[str, ...] = (
    "n_links",
    "max_step_deg",
    "action_mode",
    "schedule",
    "reward_type",
)
"""The env settings of a run (:class:`~train.config.Args` fields): :attr:`PPOPolicy.env_kwargs`."""


class KinematicFeatures(BaseFeaturesExtractor):
    """Policy input ``features="kinematic"``: the observation plus per-joint chain geometry.

    A plain MLP learns joints mode slowly because the direction in which each joint moves the
    end point depends on the joint positions ``p_i``, a product of the observed ``cos q`` and
    ``sin q`` over the joints below. This extractor recomputes them (forward kinematics of the
    observed angles, link lengths known to the agent as to CCD) inside the policy and appends,
    for every joint ``i``, with ``u = (p_n - p_i) / L``, ``w = (t - p_i) / L`` and the observed
    offsets ``d = (t - p_n) / L`` and fine offset ``f``:

    * ``u`` (2 values): the lever of joint ``i``;
    * ``cos, sin`` of the angle from ``u`` to ``w`` (the CCD direction of joint ``i``; ``(1, 0)``
      where ``u`` or ``w`` is zero);
    * ``cross(u, d)`` and ``cross(u, f)``: the Jacobian-transpose direction ``dq_i`` that
      reduces the error, coarse and fine.

    It lives inside the SB3 policy, so ``model.zip`` alone acts on raw env observations (any
    evaluator that calls ``model.predict(obs)`` gets it). It needs the raw observation, hence no
    ``VecNormalize`` of the observations.
    """

    def __init__(
        self,
        observation_space: gymnasium.spaces.Box,
        n_links: int,
        link_lengths: Sequence[float] | None = None,
    ) -> None:
        import torch

        obs_dim = int(observation_space.shape[0])
        n = int(n_links)
        if obs_dim not in (task.observation_size(n, False), task.observation_size(n, True)):
            raise ValueError(
                f"observation of size {obs_dim} does not match n_links={n} in either mode"
            )
        super().__init__(observation_space, features_dim=obs_dim + 6 * n)
        lengths = np.ones(n) if link_lengths is None else np.asarray(link_lengths, float)
        self.n_links = n
        self.register_buffer(
            "scaled_lengths", torch.as_tensor(lengths / lengths.sum(), dtype=torch.float32)
        )

    def forward(self, observations: Any) -> Any:
        """Features of a batch of raw observations, shape ``(batch, obs_dim + 6 n)``."""
        import torch

        rows = ObservationLayout(self.n_links, cyclic=False)  # the rows both modes share
        obs = observations
        theta = torch.cumsum(torch.atan2(obs[:, rows.sin], obs[:, rows.cos]), dim=1)
        links = self.scaled_lengths[:, None] * torch.stack(
            (torch.cos(theta), torch.sin(theta)), dim=-1
        )
        tips = torch.cumsum(links, dim=1)  # p_1 .. p_n over L
        joints = tips - links  # p_0 .. p_{n-1} over L
        u = tips[:, -1:, :] - joints
        w = obs[:, None, rows.target] - joints
        coarse = obs[:, None, rows.offset]
        fine = obs[:, None, rows.fine]

        def cross(a: Any, b: Any) -> Any:
            return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]

        c = cross(u, w)
        d = (u * w).sum(dim=-1)
        norm = torch.sqrt(c * c + d * d)
        zero = norm <= 1e-12
        safe = torch.where(zero, torch.ones_like(norm), norm)
        ccd_cos = torch.where(zero, torch.ones_like(norm), d / safe)
        ccd_sin = torch.where(zero, torch.zeros_like(norm), c / safe)
        return torch.cat(
            (obs, u.flatten(1), ccd_cos, ccd_sin, cross(u, coarse), cross(u, fine)), dim=1
        )


def load_policy(
    path: str | Path,
    vecnormalize: str | Path | None = None,
    *,
    n_links: int | None = None,
    max_step_deg: float | None = None,
    action_mode: str | None = None,
    schedule: str | None = None,
) -> PPOPolicy:
    """Load a trained PPO policy from paths the caller gives, with its run's env settings.

    When a ``config.json`` lies beside the model (a run directory of ``nlink-train ppo``), the
    policy knows the run: :attr:`PPOPolicy.args` is its :class:`~train.config.Args` and
    :attr:`PPOPolicy.env_kwargs` its env settings (:data:`ENV_SETTINGS`). A setting passed here
    must then equal the run's; without a ``config.json`` the settings passed are the
    ``env_kwargs``. Either way the model's observation and action shapes are checked against
    them where ``n_links`` and ``action_mode`` are known.

    Args:
        path: The ``model.zip``, or the run directory holding it.
        vecnormalize: The run's ``vecnormalize.pkl`` (observation statistics) for a model
            trained with ``--normalize`` (or ``--normalize-reward``); ``None`` loads none.
            The statistics are read only from this path, never found on their own
            (:func:`load_vecnormalize`). :func:`train.evaluate.evaluate_run` passes the run's
            file when its ``config.json`` says the run normalised.
        n_links: The chain the policy is for; ``None``: the run's.
        max_step_deg: Its max step [deg]; ``None``: the run's.
        action_mode: ``"joints"`` or ``"cyclic"``; ``None``: the run's.
        schedule: The cyclic schedule; ``None``: the run's.

    Warning:
        SB3 model zips are unpickled (``cloudpickle``): loading one runs code chosen by
        whoever wrote it. Load only files you trust. The network weights themselves are read
        by SB3 with ``torch.load(weights_only=True)``; the statistics through a restricted
        unpickler (:func:`load_vecnormalize`).

    Raises:
        ValueError: If no model file is found at ``path``; if a setting passed differs from
            the run's ``config.json`` (naming it and both values), or that file is not a run's;
            if ``vecnormalize`` is ``None`` but a ``vecnormalize.pkl`` lies beside the model
            (the model would act on unnormalised observations: pass its path, which is checked
            before anything is unpickled); if ``vecnormalize`` does not hold statistics; or if
            the model's observation or action shape does not fit the settings. All but the
            last are raised before anything is unpickled.
    """
    p = Path(path)
    model_path = p / MODEL_FILE if p.is_dir() else p
    if not model_path.is_file():
        raise ValueError(f"no PPO model at {str(path)!r} (expected a model.zip or its run dir)")
    given = {
        "n_links": n_links,
        "max_step_deg": max_step_deg,
        "action_mode": action_mode,
        "schedule": schedule,
    }
    given = {name: value for name, value in given.items() if value is not None}
    args = None
    config = model_path.parent / CONFIG_FILE
    if config.is_file():
        args = read_run_args(model_path.parent)
        conflicts = [
            f"{name}={value!r} conflicts with the run's {name}={getattr(args, name)!r}"
            for name, value in given.items()
            if value != getattr(args, name)
        ]
        if conflicts:
            raise ValueError(f"{'; '.join(conflicts)} (in {str(config)!r})")
        env_kwargs = {name: getattr(args, name) for name in ENV_SETTINGS}
    else:
        env_kwargs = given
    sibling = model_path.parent / VECNORM_FILE
    if vecnormalize is None and sibling.is_file():
        raise ValueError(
            f"{str(sibling)!r} lies beside the model: it was trained with VecNormalize and "
            f"acts wrongly without it; pass load_policy(..., vecnormalize={str(sibling)!r}) "
            "if you trust the file"
        )
    statistics = None if vecnormalize is None else load_vecnormalize(vecnormalize)
    model = load_model(model_path, "ppo" if args is None else args.algo)
    goal = args is not None and args.is_goal
    if "n_links" in env_kwargs and "action_mode" in env_kwargs and not goal:
        check_model_spaces(model, model_path, env_kwargs["n_links"], env_kwargs["action_mode"])
    return PPOPolicy(model, statistics, args=args, env_kwargs=env_kwargs)
