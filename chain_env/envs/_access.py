"""``SubEnvAccess``: Gymnasium's per-sub-env ``get_attr`` / ``call`` / ``set_attr``.

They give :class:`~gymnasium.vector.SyncVectorEnv`'s results for the native vector env, into
which the class is mixed (:class:`~chain_env.envs.vector.NLinkChainVectorEnv`, which provides
``render`` and ``_require_reset``); clients such as skrl's render path call these on any
Gymnasium vector env.
"""

from __future__ import annotations

from typing import Any

__all__ = ["PER_ENV_ATTRIBUTES", "SubEnvAccess"]

# Read-only properties that hold one value per sub-env (first axis ``num_envs``); the SB3
# adapter splits them by sub-env in ``get_attr`` too.
PER_ENV_ATTRIBUTES: tuple[str, ...] = (
    "q",
    "target",
    "end_point",
    "error",
    "cycles",
    "joint_updates",
    "next_joint",
)


class SubEnvAccess:
    """``get_attr``, ``call`` and ``set_attr`` of a batched env (see the module docstring)."""

    num_envs: int
    _rngs: list[Any]
    render: Any
    _require_reset: Any

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """The attribute ``name`` of every sub-env, as ``SyncVectorEnv.get_attr`` gives it.

        Per-sub-env state (:data:`PER_ENV_ATTRIBUTES`: ``q``, ``target``, ``error``, ...) is
        split by sub-env; ``observation_space`` and ``action_space`` are a single env's;
        ``np_random`` is each sub-env's generator; any other attribute (the settings,
        ``config``, ``render_mode``, ``metadata``) is shared, repeated ``num_envs`` times.

        Raises:
            AttributeError: If no sub-env has the attribute.
        """
        if name in PER_ENV_ATTRIBUTES:
            value = getattr(self, name)
            if value is None:
                return (None,) * self.num_envs
            return tuple(
                value[k].item() if value.ndim == 1 else value[k] for k in range(len(value))
            )
        if name == "observation_space":
            return (self.single_observation_space,) * self.num_envs
        if name == "action_space":
            return (self.single_action_space,) * self.num_envs
        if name == "np_random":
            self._require_reset()
            return tuple(self._rngs)
        if name.startswith("_") or not hasattr(self, name):
            raise AttributeError(f"the sub-envs of NLinkChainVectorEnv have no attribute {name!r}")
        return (getattr(self, name),) * self.num_envs

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """Call ``name`` on every sub-env, as ``SyncVectorEnv.call`` does.

        ``call("render")`` gives one ``rgb_array`` frame per sub-env (``None`` each without a
        render mode); an attribute that is not a method gives :meth:`get_attr`'s values.

        Raises:
            AttributeError: If the sub-envs have no such attribute, or the method cannot be
                called per sub-env of the batched env (``step``, ``reset``: use the vector
                env's own).
        """
        if name == "render":
            if args or kwargs:
                raise ValueError("render takes no arguments")
            frames = self.render()
            return (None,) * self.num_envs if frames is None else frames
        values = self.get_attr(name)
        if callable(values[0]):
            raise AttributeError(
                f"NLinkChainVectorEnv cannot call {name!r} per sub-env (the sub-envs are stepped "
                "and reset together: use the vector env's own methods)"
            )
        return values

    def set_attr(self, name: str, values: Any) -> None:
        """Set ``name`` on every sub-env, as ``SyncVectorEnv.set_attr`` does: refused here.

        The sub-envs share one validated :class:`~chain_env.config.ChainConfig` and one
        compiled state, so no attribute can differ per sub-env; build a new vector env with the
        settings wanted (``gymnasium.make_vec(id, num_envs, config=config.replace(...))``).

        Raises:
            ValueError: If ``values`` is a list or tuple whose length is not ``num_envs``, and
                otherwise because no attribute can be set.
        """
        if isinstance(values, (list, tuple)) and len(values) != self.num_envs:
            raise ValueError(
                f"values must be one value or {self.num_envs} (one per sub-env), got "
                f"{len(values)} values for {name!r}"
            )
        raise ValueError(
            f"NLinkChainVectorEnv cannot set {name!r}: its sub-envs share one validated config "
            "and one compiled state; build a new vector env with the settings you want"
        )
