"""The trained PPO policy: its input features, acting on raw observations, loading a run.

* :class:`KinematicFeatures`: the SB3 features extractor of ``--features kinematic`` (the
  observation plus per-joint chain geometry), inside the policy so ``model.zip`` alone acts on
  raw env observations;
* :class:`PPOPolicy`: a trained model with its frozen observation statistics, with SB3's
  ``predict`` signature on one observation or a batch;
* :func:`load_policy`: a :class:`PPOPolicy` from the paths the caller gives (the model, and
  the ``VecNormalize`` statistics only when passed: :func:`load_vecnormalize`).

**Warning:** SB3's ``model.zip`` is unpickled on load (SB3 stores the policy class with
``cloudpickle``), so loading one runs code chosen by whoever wrote the file: load only runs you
trust. ``vecnormalize.pkl`` is read only when its path is given, with an unpickler restricted
to the classes the statistics hold.
"""

from __future__ import annotations

import pickle
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import numpy.typing as npt
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from baselines.evaluation.policy_eval import check_model_spaces
from chain_env import task
from train.config import CONFIG_FILE, Args, read_run_args

__all__ = [
    "ENV_SETTINGS",
    "MODEL_FILE",
    "VECNORM_FILE",
    "KinematicFeatures",
    "PPOPolicy",
    "load_policy",
    "load_vecnormalize",
]

MODEL_FILE = "model.zip"
"""The SB3 model in a run directory."""
VECNORM_FILE = "vecnormalize.pkl"
"""The ``VecNormalize`` statistics in a run directory (``--normalize`` runs only)."""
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

        n = self.n_links
        obs = observations
        theta = torch.cumsum(torch.atan2(obs[:, n : 2 * n], obs[:, :n]), dim=1)
        links = self.scaled_lengths[:, None] * torch.stack(
            (torch.cos(theta), torch.sin(theta)), dim=-1
        )
        tips = torch.cumsum(links, dim=1)  # p_1 .. p_n over L
        joints = tips - links  # p_0 .. p_{n-1} over L
        u = tips[:, -1:, :] - joints
        w = obs[:, None, 2 * n + 2 : 2 * n + 4] - joints
        coarse = obs[:, None, 2 * n + 4 : 2 * n + 6]
        fine = obs[:, None, 2 * n + 6 : 2 * n + 8]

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


class PPOPolicy:
    """A trained PPO model with its observation statistics, acting on raw env observations.

    ``predict`` follows SB3's signature (``(actions, state)``), so the evaluation treats it like
    any other policy. Observations are normalised with the statistics frozen at the end of
    training, exactly as ``VecNormalize`` did during training. ``args`` and ``env_kwargs`` say
    which env it was trained in, when :func:`load_policy` found the run's ``config.json``:
    ``gymnasium.make("NLinkChain-v0", **policy.env_kwargs)`` is an env it acts in.
    """

    def __init__(
        self,
        model: Any,
        vecnormalize: Any | None = None,
        *,
        args: Args | None = None,
        env_kwargs: Mapping[str, Any] | None = None,
    ) -> None:
        self.model = model
        self.vecnormalize = vecnormalize
        #: The run's :class:`~train.config.Args` (its ``config.json``), or ``None``.
        self.args = args
        #: The env settings the model acts in (:data:`ENV_SETTINGS`): the run's, else those
        #: given to :func:`load_policy` (possibly none).
        self.env_kwargs: dict[str, Any] = dict(env_kwargs or {})
        if vecnormalize is not None:
            vecnormalize.training = False
            vecnormalize.norm_reward = False

    @property
    def observation_space(self) -> gymnasium.spaces.Space:
        """The observation space the model was trained on."""
        return self.model.observation_space

    @property
    def action_space(self) -> gymnasium.spaces.Space:
        """The action space the model was trained on."""
        return self.model.action_space

    def normalize(self, observation: npt.ArrayLike) -> npt.NDArray[np.float32]:
        """Observations as the network saw them in training."""
        obs = np.asarray(observation, dtype=np.float32)
        if self.vecnormalize is None or not self.vecnormalize.norm_obs:
            return obs
        return self.vecnormalize.normalize_obs(obs)

    def predict(
        self,
        observation: npt.ArrayLike,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[npt.NDArray[np.float32], Any]:
        """Actions for one raw observation or a batch; deterministic by default.

        The same computation as SB3's ``model.predict`` (the policy's ``_predict``, then a clip
        to the action bounds) without its per-call conversions, which dominate the cost of an
        evaluation that calls it once per cycle. ``state`` and ``episode_start`` are accepted
        for SB3's signature and ignored (the policy has no memory).
        """
        import torch

        raw = np.asarray(observation, dtype=np.float32)
        shape = self.observation_space.shape
        single = raw.shape == shape
        if not single and raw.shape[1:] != shape:
            raise ValueError(
                f"observation must have shape {shape} or (batch, *{shape}), got {raw.shape}"
            )
        obs = self.normalize(raw)
        with torch.no_grad():
            batch = torch.as_tensor(obs.reshape(-1, *shape))
            actions = self.model.policy._predict(batch, deterministic=deterministic).numpy()
        space = self.action_space
        actions = np.clip(actions.reshape(-1, *space.shape), space.low, space.high)
        return (actions[0] if single else actions), None


# What a VecNormalize pickle holds (SB3 2.x, gymnasium 1.x, numpy 1.x and 2.x): the only
# globals the statistics' unpickler resolves.
_STATISTICS_GLOBALS = frozenset(
    {
        ("stable_baselines3.common.vec_env.vec_normalize", "VecNormalize"),
        ("stable_baselines3.common.running_mean_std", "RunningMeanStd"),
        ("gymnasium.spaces.box", "Box"),
        ("numpy", "dtype"),
        ("numpy", "ndarray"),
        ("numpy.core.multiarray", "_reconstruct"),
        ("numpy.core.multiarray", "scalar"),
        ("numpy._core.multiarray", "_reconstruct"),
        ("numpy._core.multiarray", "scalar"),
        ("numpy.random._pickle", "__bit_generator_ctor"),
        ("numpy.random._pickle", "__generator_ctor"),
        ("numpy.random._pickle", "__randomstate_ctor"),
        ("numpy.random._pcg64", "PCG64"),
        ("numpy.random._mt19937", "MT19937"),
        ("numpy.random.bit_generator", "SeedSequence"),
        ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence"),
    }
)


class _StatisticsUnpickler(pickle.Unpickler):
    """Unpickle ``VecNormalize`` statistics, resolving only :data:`_STATISTICS_GLOBALS`."""

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) not in _STATISTICS_GLOBALS:
            raise pickle.UnpicklingError(
                f"{module}.{name} is not part of VecNormalize statistics; refused"
            )
        return super().find_class(module, name)


def load_vecnormalize(path: str | Path) -> Any:
    """The ``VecNormalize`` statistics in ``path`` (a ``vecnormalize.pkl``), frozen for acting.

    The file is unpickled with an unpickler that resolves only the classes such statistics hold
    (SB3's ``VecNormalize`` and ``RunningMeanStd``, gymnasium's ``Box``, numpy arrays, dtypes
    and random generators); any other global in the file is refused before it is imported.

    Raises:
        ValueError: If ``path`` is not a file, or does not hold ``VecNormalize`` statistics
            (an unreadable pickle or one that names other classes).
    """
    from stable_baselines3.common.vec_env import VecNormalize

    stats = Path(path)
    if not stats.is_file():
        raise ValueError(f"vecnormalize {str(path)!r} is not a file")
    try:
        with stats.open("rb") as fh:
            loaded = _StatisticsUnpickler(fh).load()
    except Exception as exc:  # a malformed pickle raises almost anything
        raise ValueError(
            f"vecnormalize {str(path)!r} does not hold VecNormalize statistics: {exc}"
        ) from exc
    if not isinstance(loaded, VecNormalize):
        raise ValueError(f"vecnormalize {str(path)!r} does not hold VecNormalize statistics")
    return loaded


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
    from stable_baselines3 import PPO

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
    # custom_objects replaces the pickled schedules: acting needs neither, and it keeps the
    # unpickling to the policy class SB3 itself stores.
    model = PPO.load(
        model_path,
        device="cpu",
        custom_objects={"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": 0.2},
    )
    if "n_links" in env_kwargs and "action_mode" in env_kwargs:
        check_model_spaces(model, model_path, env_kwargs["n_links"], env_kwargs["action_mode"])
    return PPOPolicy(model, statistics, args=args, env_kwargs=env_kwargs)
