"""One loader of a PPO run of ``nlink-train ppo``: its model, its settings, its statistics.

A run directory holds ``config.json`` (:data:`RUN_CONFIG_FILE`: the run's arguments), the SB3
model ``model.zip`` (:data:`MODEL_FILE`) and, for ``--normalize`` runs, ``vecnormalize.pkl``
(:data:`VECNORM_FILE`). This module reads them for ``nlink-eval policies --ppo`` and for
:mod:`train.policy` (which adds the run's typed ``Args``), without importing :mod:`train`
(the harness sits below it) and importing stable-baselines3 only when a model is loaded:

* :func:`read_ppo_run`: the model's path and the run's :data:`RUN_SETTINGS`, checked, before
  anything is unpickled (:class:`PPORun`);
* :func:`load_model`: the SB3 ``PPO`` model of a ``model.zip`` (unpickled: only runs you trust);
* :func:`check_model_spaces`: the model's observation and action shapes against the settings;
* :func:`load_vecnormalize`: the ``VecNormalize`` statistics, through an unpickler that resolves
  only the classes they hold;
* :class:`PPOPolicy`: a model with its frozen statistics, acting on raw observations with SB3's
  ``predict`` signature.
"""

from __future__ import annotations

import json
import math
import pickle
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import numpy.typing as npt

from baselines.evaluation.lock import refuse_symlink_loop
from chain_env import task

__all__ = [
    "ALGORITHMS",
    "MODEL_FILE",
    "RUN_CONFIG_FILE",
    "RUN_SETTINGS",
    "VECNORM_FILE",
    "PPOPolicy",
    "PPORun",
    "check_model_spaces",
    "load_model",
    "load_vecnormalize",
    "read_ppo_run",
]

# The files of an ``nlink-train ppo`` run directory (train.config.CONFIG_FILE,
# train.policy.MODEL_FILE and VECNORM_FILE), named here so that the harness never imports train.
RUN_CONFIG_FILE = "config.json"
"""The run's record of its arguments, beside its ``model.zip``."""
MODEL_FILE = "model.zip"
"""The SB3 model in a run directory."""
VECNORM_FILE = "vecnormalize.pkl"
"""The ``VecNormalize`` statistics in a run directory (``--normalize`` runs only)."""

ALGORITHMS: tuple[str, ...] = ("ppo", "a2c", "sac", "td3")
"""The SB3 algorithms a run may hold (``train.algos.ALGOS``)."""
RUN_SETTINGS: tuple[str, ...] = ("n_links", "max_step_deg", "action_mode", "schedule")
"""The env settings a PPO run fixes (``config.json``'s ``args``), in the order they are named."""

_ACTION_MODES = ("joints", "cyclic")
_SCHEDULES = ("ccd", "iccd")


def _check_sb3_zip(path: Path) -> None:
    """Refuse a file that is not an SB3 model zip before any episode runs.

    An SB3 zip holds ``data`` (the model's settings, a JSON object) and ``policy.pth`` (the
    network's weights); without them ``PPO.load`` fails with an ``AssertionError``.

    Raises:
        ValueError: Naming the path and what is missing.
    """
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


@dataclass(frozen=True)
class PPORun:
    """A PPO model to evaluate, and the settings its run's ``config.json`` records.

    Attributes:
        model: The ``model.zip``.
        config: The ``config.json`` beside it, or ``None`` if there is none.
        settings: The run's :data:`RUN_SETTINGS` (empty without a ``config.json``).
        features: The run's policy input (``"kinematic"`` or ``"raw"``), or ``None``.
        algo: The SB3 algorithm that trained it (``config.json``'s ``"algo"``; ``"ppo"``
            without one).
        goal: Whether it was trained on a goal id (dict observations; :class:`PPOPolicy`
            builds them from the single env's).
    """

    model: Path
    config: Path | None = None
    settings: Mapping[str, Any] = field(default_factory=dict)
    features: str | None = None
    algo: str = "ppo"
    goal: bool = False


def _run_config_error(config: Path, message: str) -> ValueError:
    return ValueError(f"{str(config)!r} is not the config.json of a trained run: {message}")


def _read_run_settings(config: Path) -> tuple[dict[str, Any], str | None, str, bool]:
    """The :data:`RUN_SETTINGS`, ``features``, algorithm and goal flag of a ``config.json``."""
    try:
        saved = json.loads(config.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _run_config_error(config, f"it cannot be read as JSON ({exc})") from None
    if not isinstance(saved, dict) or not isinstance(saved.get("args"), dict):
        raise _run_config_error(config, "it holds no 'args' object")
    status = saved.get("status", "trained")
    if status != "trained":
        raise _run_config_error(config, f"its status is {status!r}, not 'trained'")
    args = saved["args"]
    if args.get("normalize") is True:
        raise _run_config_error(
            config,
            "the run normalised its observations (normalize true), and the model acts wrongly "
            "without its VecNormalize statistics; evaluate it with "
            "train.evaluate.evaluate_run(run_dir), which restores them",
        )
    if args.get("features") == "shared" and args.get("action_mode") == "cyclic":
        raise _run_config_error(
            config,
            "its model acts with a gain on CCD's step, not with the env's action (features "
            "'shared', cyclic mode); evaluate its exported policy with --learned-dir "
            f"{str(config.parent / 'learned')!r}",
        )
    n_links = args.get("n_links")
    if isinstance(n_links, bool) or not isinstance(n_links, int) or n_links < 1:
        raise _run_config_error(config, f"args.n_links must be an integer >= 1, got {n_links!r}")
    step = args.get("max_step_deg")
    if (
        isinstance(step, bool)
        or not isinstance(step, (int, float))
        or not math.isfinite(step)
        or step <= 0
    ):
        raise _run_config_error(config, f"args.max_step_deg must be a number > 0, got {step!r}")
    for name, choices in (("action_mode", _ACTION_MODES), ("schedule", _SCHEDULES)):
        if args.get(name) not in choices:
            raise _run_config_error(
                config, f"args.{name} must be one of {choices}, got {args.get(name)!r}"
            )
    features = args.get("features")
    algo = saved.get("algo", "ppo")
    if algo not in ALGORITHMS:
        raise _run_config_error(config, f"its algo must be one of {ALGORITHMS}, got {algo!r}")
    goal = str(args.get("env_id", "")).startswith("NLinkChainGoal")
    settings = {
        "n_links": n_links,
        "max_step_deg": float(step),
        "action_mode": args["action_mode"],
        "schedule": args["schedule"],
    }
    return settings, features if isinstance(features, str) else None, algo, goal


def read_ppo_run(path: str | Path) -> PPORun:
    """The PPO model at ``path`` (a run directory or a ``model.zip``) and its run's settings.

    The settings are those of the ``config.json`` beside the model, when there is one. Nothing
    is unpickled.

    Raises:
        ValueError: If there is no model file or the path is a symlink loop; if a
            ``vecnormalize.pkl`` lies beside it (the zip alone would see unnormalised
            observations), a file or not; if the file is not an SB3 model
            zip; or if the ``config.json`` beside it is not that of a trained run (unreadable,
            without valid settings, a status other than ``"trained"``, or ``normalize``).
    """
    given = Path(path)
    refuse_symlink_loop(given, "PPO model")
    model = given / MODEL_FILE if given.is_dir() else given
    refuse_symlink_loop(model, "PPO model")
    if not model.is_file():
        if given.is_dir():
            raise ValueError(f"PPO run directory {str(given)!r} holds no {MODEL_FILE}")
        raise ValueError(f"PPO model {str(given)!r} is not a file")
    statistics = model.parent / VECNORM_FILE
    refuse_symlink_loop(statistics, "the VecNormalize statistics")
    if statistics.is_file():
        # The zip alone would see unnormalised observations and be evaluated wrongly.
        raise ValueError(
            f"PPO model {str(model)!r} was trained with VecNormalize (vecnormalize.pkl beside "
            "it); evaluate it with train.evaluate.evaluate_run(run_dir), which restores the "
            "statistics"
        )
    if statistics.exists():
        raise ValueError(
            f"{str(statistics)!r} beside the PPO model is not a file: the run's VecNormalize "
            "statistics cannot be read, and the model is not evaluated without them"
        )
    _check_sb3_zip(model)
    config = model.parent / RUN_CONFIG_FILE
    refuse_symlink_loop(config, "the run's config")
    if not config.is_file():
        return PPORun(model)
    settings, features, algo, goal = _read_run_settings(config)
    return PPORun(model, config, settings, features, algo, goal)


def check_model_spaces(model: Any, path: str | Path, n_links: int, action_mode: str) -> None:
    """Refuse a model that cannot act in the env of ``n_links`` and ``action_mode``.

    Raises:
        ValueError: If the model's observation or action shape is not that env's, naming both.
    """
    cyclic = action_mode == "cyclic"
    expected = ((task.observation_size(n_links, cyclic),), (1,) if cyclic else (n_links,))
    found = (
        getattr(model.observation_space, "shape", None),
        getattr(model.action_space, "shape", None),
    )
    if found != expected:
        raise ValueError(
            f"PPO model {str(path)!r} acts on observations of shape {found[0]} with actions of "
            f"shape {found[1]}, but n_links {n_links} in action mode {action_mode!r} gives "
            f"{expected[0]} and {expected[1]}: give the settings it was trained with"
        )


def load_model(path: str | Path, algo: str = "ppo") -> Any:
    """The SB3 model of a ``model.zip`` trained by ``algo`` (PPO, A2C, SAC, TD3), on the CPU.

    The pickled schedules and an off-policy model's replay-buffer settings are replaced (acting
    needs neither), so the unpickling is kept to the policy class SB3 itself stores. The zip is
    still unpickled (``cloudpickle``): load only models you trained yourself (SB3 #1831).

    Raises:
        ValueError: If ``algo`` is not one of :data:`ALGORITHMS`, or SB3 cannot load the zip (it
            asserts on one it cannot use), naming the path.
    """
    import stable_baselines3

    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {ALGORITHMS}, got {algo!r}")
    algorithm = getattr(stable_baselines3, algo.upper())
    replaced: dict[str, Any] = {
        "learning_rate": 0.0,
        "lr_schedule": lambda _: 0.0,
        "clip_range": 0.2,
    }
    if algo in ("sac", "td3"):
        # Acting needs no replay buffer: a one-transition plain one, so that neither the
        # buffer's memory is reserved nor HerReplayBuffer asks for the training env.
        replaced.update({"replay_buffer_class": None, "replay_buffer_kwargs": {}, "buffer_size": 1})
    try:
        return algorithm.load(str(path), device="cpu", custom_objects=replaced)
    except Exception as exc:
        raise ValueError(
            f"{algo.upper()} model {str(path)!r} could not be loaded: {exc!r}"
        ) from None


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
    refuse_symlink_loop(stats, "vecnormalize")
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


class PPOPolicy:
    """A trained SB3 model (PPO, A2C, SAC, TD3) with its statistics, acting on env observations.

    The observations are ``NLinkChain-v0``'s.
    A model of a goal id (dict observations: ``observation``, ``achieved_goal``,
    ``desired_goal``) acts on the single env's flat observation too: its dict is cut from it as
    ``NLinkChainGoal-v0`` cuts its own (:func:`chain_env.envs.goal.goal_observation_indices`),
    so that the evaluation runs every model in the same env; ``env_kwargs`` must then name
    ``n_links`` and ``action_mode``.

    ``predict`` follows SB3's signature (``(actions, state)``), so the evaluation treats it like
    any other policy. Observations are normalised with the statistics frozen at the end of
    training, exactly as ``VecNormalize`` did during training. ``args`` and ``env_kwargs`` say
    which env it was trained in, when :func:`train.policy.load_policy` found the run's
    ``config.json``:
    ``gymnasium.make("NLinkChain-v0", **policy.env_kwargs)`` is an env it acts in.
    """

    def __init__(
        self,
        model: Any,
        vecnormalize: Any | None = None,
        *,
        args: Any = None,
        env_kwargs: Mapping[str, Any] | None = None,
    ) -> None:
        self.model = model
        self.vecnormalize = vecnormalize
        #: The run's ``train.config.Args`` (its ``config.json``), or ``None``.
        self.args = args
        #: The env settings the model acts in (:data:`ENV_SETTINGS`): the run's, else those
        #: given to ``train.policy.load_policy`` (possibly none).
        self.env_kwargs: dict[str, Any] = dict(env_kwargs or {})
        if vecnormalize is not None:
            vecnormalize.training = False
            vecnormalize.norm_reward = False
        self._goal_rows: dict[str, Any] | None = None
        if isinstance(model.observation_space, gymnasium.spaces.Dict):
            self._goal_rows = _goal_rows(self.env_kwargs)

    @property
    def observation_space(self) -> gymnasium.spaces.Space:
        """The space of the observations ``predict`` takes (a goal model's: the flat one)."""
        if self._goal_rows is not None:
            return self._goal_rows["flat"]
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
        obs = self.normalize(raw).reshape(-1, *shape)
        batch: Any = torch.as_tensor(obs)
        if self._goal_rows is not None:
            batch = {key: batch[:, rows] for key, rows in self._goal_rows["keys"].items()}
        with torch.no_grad():
            actions = self.model.policy._predict(batch, deterministic=deterministic).numpy()
        space = self.action_space
        actions = np.clip(actions.reshape(-1, *space.shape), space.low, space.high)
        return (actions[0] if single else actions), None


def _goal_rows(env_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The flat observation space and the rows of each key of a goal model's observation."""
    from chain_env.envs.goal import goal_observation_indices
    from chain_env.observation import ObservationLayout

    if "n_links" not in env_kwargs or "action_mode" not in env_kwargs:
        raise ValueError(
            "a goal model (dict observations) acts on the single env's observation cut as "
            "NLinkChainGoal-v0 cuts it, which needs env_kwargs with n_links and action_mode, "
            f"got {sorted(env_kwargs)}"
        )
    cyclic = env_kwargs["action_mode"] == "cyclic"
    layout = ObservationLayout(int(env_kwargs["n_links"]), cyclic)
    low, high = layout.bounds()
    keys = {
        "observation": _torch_index(goal_observation_indices(layout.n_links, cyclic)),
        "achieved_goal": _torch_index(np.arange(layout.end.start, layout.end.stop)),
        "desired_goal": _torch_index(np.arange(layout.target.start, layout.target.stop)),
    }
    return {"flat": gymnasium.spaces.Box(low, high, dtype=np.float32), "keys": keys}


def _torch_index(rows: npt.NDArray[np.int64]) -> Any:
    """``rows`` as a torch index tensor."""
    import torch

    return torch.as_tensor(rows, dtype=torch.long)
