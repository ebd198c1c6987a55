"""The size-generalising learned policy: one set of weights for a chain of any ``n``.

In cyclic mode an action turns the one joint ``j`` that the schedule names, so a policy that
sees only that joint's situation (and a few global quantities) has weights that do not depend
on ``n``. :class:`CyclicActor` is that policy:

* :func:`cyclic_joint_features` reads, from the raw cyclic observation of any ``n`` (its size
  ``3 n + 10`` gives ``n``), the named joint's quantities: the CCD angle ``phi`` of joint ``j``
  (the observation's last two entries), its lever ``|p_n - p_j|`` and target distance
  ``|t - p_j|`` (forward kinematics of the observed angles, unit links), its place in the chain
  ``j / (n - 1)``, the error on a log scale of the error limit, and how far a full step of
  joint ``j`` moves the end point compared with the error;
* a shared network (``trunk`` then ``head``, one output ``g``) maps them to the action
  ``a = c (1 + clip(g, -1, 1))`` where ``c = phi / max_step`` is CCD's own action (the env clips
  ``a`` to ``[-1, 1]``, as CCD clips its angle to the max step). With ``g = 0`` the policy is
  CCD; training learns where to turn further (over-relaxation, up to twice CCD's angle) or
  less (damping, down to not at all). The learned part is a gain on a known controller, a
  residual policy in the sense of Silver et al. (2018), "Residual Policy Learning": it starts
  from CCD's behaviour, keeps CCD's direction and its fixed point at the target, and what it
  learns is how far to depart from CCD's step.

The same module is the actor of the SB3 policy that trains it
(:class:`train.shared.SharedCyclicPolicy`) and the policy shipped with the package
(:func:`load_learned`): a ``state_dict`` file loaded with ``torch.load(weights_only=True)`` and
a JSON of its settings beside it (:mod:`baselines.learned_settings`), so loading runs no code
from the files; every setting, and the tensors' names, shapes and values, are checked before
an actor is built.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from baselines.learned_forward import LOG_SCALE, forward_rows
from baselines.learned_settings import (
    FEATURES_VERSION,
    LearnedSettings,
    UnsupportedSettingsError,
    read_settings,
)
from chain_env.constants import DEFAULT_ERROR_LIMIT, MAX_STEP_DEG_LIMIT, MIN_STEP_DEG
from chain_env.kinematics import validate_positive
from chain_env.observation import (
    ObservationLayout,
)

__all__ = [
    "FEATURES_VERSION",
    "LEARNED_DIR",
    "N_CYCLIC_FEATURES",
    "SETTINGS_FILE",
    "WEIGHTS_FILE",
    "CyclicActor",  # noqa: F822  (built on first access: importing needs no torch)
    "LearnedPolicy",
    "LearnedSettings",
    "UnsupportedSettingsError",
    "build_mlp",
    "cyclic_joint_features",
    "expected_shapes",
    "load_learned",
    "save_learned",
]

LEARNED_DIR = Path(__file__).parent / "data" / "learned"
"""Where the shipped policy lies: :data:`WEIGHTS_FILE` and :data:`SETTINGS_FILE`."""
WEIGHTS_FILE = "cyclic_shared.pt"
"""The actor's ``state_dict`` (tensors only; read with ``torch.load(weights_only=True)``)."""
SETTINGS_FILE = "cyclic_shared.json"
"""The policy's settings (:class:`LearnedSettings`) and how it was made."""
N_CYCLIC_FEATURES = 11
"""Inputs of the shared network (:func:`cyclic_joint_features`, without the CCD action)."""


def cyclic_joint_features(
    obs: Any, max_step: float, error_limit: float = DEFAULT_ERROR_LIMIT
) -> tuple[Any, Any]:
    """CCD's action and the named joint's features, from raw cyclic observations of any ``n``.

    Unit links are assumed (the paper's chains: ``L = n``), as the observation's lengths are
    divided by ``L``.

    Args:
        obs: A float tensor ``(batch, 3 n + 10)`` of ``NLinkChain-v0`` cyclic observations.
        max_step: The env's max step [rad].
        error_limit: The env's error limit (absolute length).

    Returns:
        ``(ccd_action, features)``: tensors ``(batch, 1)`` (``phi / max_step``, unclipped) and
        ``(batch, N_CYCLIC_FEATURES)``: the CCD action clipped to ``[-1, 1]``, ``phi / pi``,
        ``cos phi``, ``sin phi``, ``j / (n - 1)`` (0 for ``n = 1``), the lever ``|p_n - p_j| / L``,
        the target distance ``|t - p_j| / L``, the error ``e / L``, ``log(e / eps) / 5``,
        ``log(r max_step / e) / 5`` clipped to ``[-2, 2]`` (how many full steps of joint ``j``
        the error is, on a log scale) and the fine offset's norm over ``sqrt 2``.
    """
    import torch

    layout = ObservationLayout.from_size(obs.shape[-1], cyclic=True)
    n = layout.n_links
    cos_q, sin_q = obs[:, layout.cos], obs[:, layout.sin]
    end = obs[:, layout.end]
    target = obs[:, layout.target]
    offset = obs[:, layout.offset]
    fine = obs[:, layout.fine]
    joint = obs[:, layout.next_joint].argmax(dim=1)
    ccd_cos, ccd_sin = obs[:, layout.ccd_angle.start], obs[:, layout.ccd_angle.start + 1]

    theta = torch.cumsum(torch.atan2(sin_q, cos_q), dim=1)
    links = torch.stack((torch.cos(theta), torch.sin(theta)), dim=-1) / n
    # p_j = sum of the links below j: the exclusive cumulative sum, gathered at j.
    below = torch.cumsum(links, dim=1) - links
    p_j = below[torch.arange(obs.shape[0]), joint]
    lever = torch.linalg.vector_norm(end - p_j, dim=1)
    reach = torch.linalg.vector_norm(target - p_j, dim=1)
    error = torch.linalg.vector_norm(offset, dim=1)

    phi = torch.atan2(ccd_sin, ccd_cos)
    ccd_action = phi / max_step
    tiny = 1e-12
    eps_over_l = error_limit / n
    log_error = torch.log(torch.clamp(error / eps_over_l, min=tiny)) / LOG_SCALE
    step_ratio = torch.log(torch.clamp(lever * max_step, min=tiny) / torch.clamp(error, min=tiny))
    place = joint.to(obs.dtype) / max(n - 1, 1)
    features = torch.stack(
        (
            torch.clamp(ccd_action, -1.0, 1.0),
            phi / math.pi,
            ccd_cos,
            ccd_sin,
            place,
            lever,
            reach,
            error,
            log_error,
            torch.clamp(step_ratio / LOG_SCALE, -2.0, 2.0),
            torch.linalg.vector_norm(fine, dim=1) / math.sqrt(2.0),
        ),
        dim=1,
    )
    return ccd_action[:, None], features


def build_mlp(sizes: Sequence[int], activation: str | type) -> Any:
    """``Linear, activation`` pairs through ``sizes`` (an ``nn.Sequential``, as SB3 builds).

    ``activation`` is ``"tanh"``, ``"relu"`` or a torch module class.
    """
    import itertools

    from torch import nn

    act = (
        {"tanh": nn.Tanh, "relu": nn.ReLU}[activation]
        if isinstance(activation, str)
        else activation
    )
    layers: list[Any] = []
    for fan_in, fan_out in itertools.pairwise(sizes):
        layers += [nn.Linear(fan_in, fan_out), act()]
    return nn.Sequential(*layers)


def _actor_class() -> type:
    """:class:`CyclicActor`, defined on first use so that importing this module needs no torch."""
    global _ACTOR
    if _ACTOR is not None:
        return _ACTOR
    import torch
    from torch import nn

    class _CyclicActor(nn.Module):
        """The shared network on the named joint's features (see the module docstring).

        ``forward(obs)`` gives the mean action ``(batch, 1)``, unclipped; ``trunk`` and ``head``
        are the SB3 policy's ``mlp_extractor.policy_net`` and ``action_net``.
        """

        def __init__(
            self,
            net_arch: Sequence[int],
            activation: str,
            max_step: float,
            error_limit: float = DEFAULT_ERROR_LIMIT,
        ) -> None:
            super().__init__()
            self.trunk = build_mlp([N_CYCLIC_FEATURES, *net_arch], activation)
            self.head = nn.Linear(int(net_arch[-1]) if net_arch else N_CYCLIC_FEATURES, 1)
            self.max_step = float(max_step)
            self.error_limit = float(error_limit)

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            ccd_action, features = cyclic_joint_features(obs, self.max_step, self.error_limit)
            return residual_action(ccd_action, self.head(self.trunk(features)))

    _ACTOR = _CyclicActor
    return _ACTOR


_ACTOR: type | None = None


def residual_action(ccd_action: Any, gain: Any) -> Any:
    """``a = c (1 + clip(g, -1, 1))``: CCD's action ``c`` and the network's gain ``g``."""
    return ccd_action * (1.0 + gain.clamp(-1.0, 1.0))


def __getattr__(name: str) -> Any:
    if name == "CyclicActor":
        return _actor_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class LearnedPolicy:
    """The shipped policy bound to one max step, with SB3's ``predict`` on any ``n``.

    ``predict`` takes one raw cyclic observation or a batch (all of one ``n``) and returns the
    deterministic actions clipped to ``[-1, 1]``, one batched forward pass per call (the
    lockstep evaluation's unit), on one torch thread's worth of work.
    """

    def __init__(self, actor: Any, settings: LearnedSettings, max_step_deg: float) -> None:
        self.actor = actor.eval()
        self.settings = settings
        self.max_step_deg = float(max_step_deg)
        layers = [*actor.trunk, actor.head]
        linear = [m for m in layers if hasattr(m, "weight")]
        self._sizes = np.array(
            [linear[0].in_features, *(m.out_features for m in linear)], dtype=np.int64
        )
        self._params = np.concatenate(
            [
                np.concatenate(
                    (m.weight.detach().double().numpy().T.ravel(), m.bias.detach().double().numpy())
                )
                for m in linear
            ]
        )
        self._relu = settings.activation == "relu"

    @property
    def network(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], bool]:
        """``(params, sizes, relu)``: the flat network of :mod:`baselines.learned_forward`."""
        return self._params, self._sizes, self._relu

    def check(self, n_links: int, max_step_deg: float, action_mode: str = "cyclic") -> None:
        """:meth:`LearnedSettings.check`, and the max step this object was bound to."""
        self.settings.check(n_links, max_step_deg, action_mode)
        if not math.isclose(float(max_step_deg), self.max_step_deg):
            raise UnsupportedSettingsError(
                f"this policy object acts at max_step_deg {self.max_step_deg:g}, "
                f"got {max_step_deg!r}: load_learned(max_step_deg={max_step_deg!r})"
            )

    def predict(
        self,
        observation: npt.ArrayLike,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[npt.NDArray[np.float32], None]:
        """Actions ``(1,)`` for one observation ``(3 n + 10,)``, or ``(batch, 1)`` for a batch.

        ``state``, ``episode_start`` and ``deterministic`` are SB3's signature; the policy has
        no memory and no noise.

        Raises:
            ValueError: If the observation is not a cyclic observation of a supported ``n``.
        """
        obs = np.ascontiguousarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        batch = obs.reshape(1, -1) if single else obs
        if batch.ndim != 2:
            raise ValueError(f"observation must be 1-D or 2-D, got shape {obs.shape}")
        n = ObservationLayout.from_size(batch.shape[1], cyclic=True).n_links
        self.settings.check(n, self.max_step_deg)
        mean = forward_rows(
            batch,
            self._params,
            self._sizes,
            self._relu,
            math.radians(self.max_step_deg),
            self.settings.error_limit,
            n,
        )
        actions = np.clip(mean, -1.0, 1.0).astype(np.float32)[:, None]
        return (actions[0] if single else actions), None


def _build_actor(settings: LearnedSettings, max_step_deg: float) -> Any:
    return _actor_class()(
        settings.net_arch,
        settings.activation,
        math.radians(max_step_deg),
        settings.error_limit,
    )


def expected_shapes(net_arch: Sequence[int]) -> dict[str, tuple[int, ...]]:
    """The ``state_dict`` of a :class:`CyclicActor` of ``net_arch``: each tensor's name and shape.

    ``trunk.{2 k}`` is the ``k``-th hidden ``Linear`` (:func:`build_mlp` puts an activation
    between them), ``head`` the gain's; weights are ``(out, in)``, as torch stores them.
    """
    import itertools

    shapes: dict[str, tuple[int, ...]] = {}
    sizes = [N_CYCLIC_FEATURES, *(int(width) for width in net_arch)]
    for k, (fan_in, fan_out) in enumerate(itertools.pairwise(sizes)):
        shapes[f"trunk.{2 * k}.weight"] = (fan_out, fan_in)
        shapes[f"trunk.{2 * k}.bias"] = (fan_out,)
    shapes["head.weight"] = (1, sizes[-1])
    shapes["head.bias"] = (1,)
    return shapes


def _read_state(weights_path: Path, settings_path: Path, settings: LearnedSettings) -> Any:
    """The weights file's tensors, checked against ``settings`` before any actor is built.

    The file's size is bounded by what ``net_arch`` needs (float64 and the pickle's frame
    allowed for), so a small settings file cannot make torch read gigabytes; then the state
    must be a mapping of exactly the tensors :func:`expected_shapes` names, of floating point,
    of those shapes, all finite.
    """
    import torch

    shapes = expected_shapes(settings.net_arch)
    where = f"{str(weights_path)!r} does not fit the settings in {str(settings_path)!r}"
    params = sum(math.prod(shape) for shape in shapes.values())
    limit = 8 * params + (1 << 20)
    try:
        size = weights_path.stat().st_size
    except OSError as exc:
        shown = repr(str(weights_path))
        raise ValueError(f"cannot read the learned policy file {shown}: {exc}") from None
    if size > limit:
        raise ValueError(
            f"{where}: it is {size} bytes, more than the {limit} that net_arch "
            f"{list(settings.net_arch)} needs"
        )
    try:
        state = torch.load(weights_path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises UnpicklingError, RuntimeError, EOFError, ...
        raise ValueError(
            f"{str(weights_path)!r} is not a tensors-only state dict: {str(exc)[:300]}"
        ) from None
    if not isinstance(state, Mapping):
        raise ValueError(
            f"{str(weights_path)!r} is not a tensors-only state dict: it holds a "
            f"{type(state).__name__}"
        )
    missing = [name for name in shapes if name not in state]
    unexpected = [str(name)[:40] for name in state if name not in shapes]
    if missing or unexpected:
        raise ValueError(
            f"{where}: net_arch {list(settings.net_arch)} needs other tensors (missing "
            f"{missing[:4]}, unexpected {unexpected[:4]}, of {len(state)})"
        )
    for name, shape in shapes.items():
        tensor = state[name]
        if not isinstance(tensor, torch.Tensor) or tensor.layout != torch.strided:
            raise ValueError(f"{where}: {name} is not a dense tensor ({type(tensor).__name__})")
        if not tensor.is_floating_point():
            raise ValueError(f"{where}: {name} is of dtype {tensor.dtype}, not floating point")
        if tuple(tensor.shape) != shape:
            raise ValueError(
                f"{where}: {name} has shape {tuple(tensor.shape)}, net_arch "
                f"{list(settings.net_arch)} needs {shape}"
            )
        if not bool(torch.isfinite(tensor).all()):
            raise ValueError(f"{str(weights_path)!r}: {name} holds NaN or infinite values")
    return state


def load_learned(max_step_deg: float = 10.0, directory: str | Path | None = None) -> LearnedPolicy:
    """The shipped learned policy (or one saved by :func:`save_learned`) at ``max_step_deg``.

    Reads :data:`SETTINGS_FILE` (JSON, every field checked:
    :func:`baselines.learned_settings.read_settings`) and :data:`WEIGHTS_FILE` with
    ``torch.load(weights_only=True)``: tensors only, no unpickling of code; their names, shapes
    and values are checked against the settings before the actor is built.

    Args:
        max_step_deg: The env's max step [deg]; must be one the policy supports.
        directory: Where the two files lie; ``None``: the package's :data:`LEARNED_DIR`.

    Raises:
        UnsupportedSettingsError: If the policy does not support ``max_step_deg``.
        ValueError: If ``max_step_deg`` is not a max step, a file is missing or malformed
            (naming the file, and the field and its value), or the weights do not fit the
            settings or are not finite.
    """
    validate_positive("max_step_deg", max_step_deg, MIN_STEP_DEG, MAX_STEP_DEG_LIMIT)
    folder = LEARNED_DIR if directory is None else Path(directory)
    settings_path, weights_path = folder / SETTINGS_FILE, folder / WEIGHTS_FILE
    for path in (settings_path, weights_path):
        if not path.is_file():
            raise ValueError(f"no learned policy file {str(path)!r}")
    settings = read_settings(settings_path)
    if not any(math.isclose(float(max_step_deg), v) for v in settings.max_step_deg):
        settings.check(settings.min_links, max_step_deg)
    state = _read_state(weights_path, settings_path, settings)
    actor = _build_actor(settings, max_step_deg)
    try:
        actor.load_state_dict(state)
    except (RuntimeError, TypeError, AttributeError) as exc:
        raise ValueError(
            f"{str(weights_path)!r} does not fit the settings in {str(settings_path)!r}: "
            f"{str(exc)[:300]}"
        ) from None
    return LearnedPolicy(actor, settings, max_step_deg)


def save_learned(actor: Any, settings: LearnedSettings, directory: str | Path) -> Path:
    """Write ``actor``'s ``state_dict`` and ``settings`` into ``directory``; returns it.

    The weights are saved as plain tensors (contiguous, detached, on the CPU), so that
    :func:`load_learned` reads them with ``weights_only=True``.
    """
    import torch

    folder = Path(directory)
    folder.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous().clone() for k, v in actor.state_dict().items()}
    torch.save(state, folder / WEIGHTS_FILE)
    text = json.dumps(settings.to_json(), indent=2, sort_keys=True) + "\n"
    (folder / SETTINGS_FILE).write_text(text, encoding="utf-8")
    return folder
