"""RL Zoo hyperparameter files: a run's :class:`~train.config.Args` as an RL Zoo entry and back.

The RL Zoo (``python -m rl_zoo3.train --algo ALGO --env ID --gym-packages chain_env -conf
FILE``) reads a yaml file whose top-level keys are env ids; each entry holds ``n_timesteps``,
``policy``, ``n_envs``, ``normalize``, the algorithm's keyword arguments under their SB3 names,
and Python expressions (strings) for ``policy_kwargs`` and ``replay_buffer_kwargs``
(``rl_zoo3.exp_manager.ExperimentManager`` evaluates them, with ``nn`` in scope).

* :func:`zoo_entry`: the entry that trains what ``nlink-train run`` trains with these
  arguments. Every hyperparameter the algorithm reads is written out (none left to SB3's
  defaults, which differ from the project's: the discount 0.8, networks of 128 128, the
  kinematic features). The kinematic features enter ``policy_kwargs`` as
  :class:`train.policy.KinematicFeatures`, spelled through ``__import__`` since the Zoo evaluates
  the string without the project in scope. On a goal id, SAC and TD3 replay through
  ``HerReplayBuffer``. The env's settings that the id does not already fix the same way go into
  ``env_kwargs``. No ``env_wrapper``: the suite ids carry their ``TimeLimit``, and
  ``NLinkChain-v0`` truncates itself. Settings the Zoo cannot express (a curriculum, a mix of n
  or steps, the shared policies) are refused. The seed, threads and evaluation are the Zoo's
  flags (``--seed``, ``--num-threads``, ``--eval-freq``), not entry keys.
* :func:`args_from_zoo`: the inverse, for the keys above. A key the entry leaves out takes
  SB3's default (what the Zoo would train with), an unknown key is refused by name.
* :func:`write_zoo_yaml`: a file of entries, written atomically.
* :func:`reference_entries` / :func:`write_reference_files`: ``train/hyperparams/<algo>.yml``,
  the entries of the reference table's runs; ``python -m train.zoo [--out DIR]`` rewrites them
  (``tests/train/test_zoo.py`` checks that the shipped files are what it writes).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from baselines.evaluation.table import write_atomic
from chain_env.constants import TRAINING_CYCLES_PER_LINK
from chain_env.registration import suite_id
from train.algos import ALGO_KWARGS, ALGOS, ON_POLICY, is_goal_id
from train.config import Args

__all__ = [
    "HYPERPARAMS_DIR",
    "KINEMATIC_EXTRACTOR",
    "REFERENCE_IDS",
    "REFERENCE_SETTINGS",
    "args_from_zoo",
    "main",
    "reference_entries",
    "write_reference_files",
    "write_zoo_yaml",
    "zoo_entry",
]

HYPERPARAMS_DIR = Path(__file__).with_name("hyperparams")
"""Where the shipped files ``<algo>.yml`` lie (package data of ``train``)."""

KINEMATIC_EXTRACTOR = "__import__('train.policy', fromlist=['KinematicFeatures']).KinematicFeatures"
"""``features_extractor_class`` of the kinematic features, as a Zoo ``policy_kwargs`` string
evaluates it (a builtin import: the Zoo's namespace has ``nn`` but not the project)."""

_JOINTS_N = (10, 20, 50)
_CYCLIC_N = (10, 20, 50, 100)
_GOAL_N = (10, 20)
_PLAIN_IDS: tuple[str, ...] = (
    *(suite_id(n, "joints") for n in _JOINTS_N),
    *(suite_id(n, "cyclic") for n in _CYCLIC_N),
)
_GOAL_IDS: tuple[str, ...] = tuple(suite_id(n, "joints", goal=True) for n in _GOAL_N)
REFERENCE_IDS: Mapping[str, tuple[str, ...]] = {algo: (*_PLAIN_IDS, *_GOAL_IDS) for algo in ALGOS}
"""The reference table's ids (docs/benchmark.md), for every algorithm: joints n = 10, 20, 50,
cyclic n = 10, 20, 50, 100, and the goal ids n = 10, 20 (SAC and TD3 with HER)."""
REFERENCE_SETTINGS: Mapping[str, Mapping[str, Any]] = {
    "ppo": {"total_timesteps": 100_000},
    "a2c": {"total_timesteps": 100_000},
    "sac": {"total_timesteps": 10_000, "num_envs": 4},
    "td3": {"total_timesteps": 10_000, "num_envs": 4},
}
"""The reference table's settings beside each algorithm's defaults: the budget of env steps of
its family (on-policy 100 000, off-policy 10 000 over 4 envs: one update per 4 transitions),
as the sweeps of docs/benchmark.md pass them."""

# Keys copied between an entry and the Args field of the same name: the constructor's own
# (the rest: _SPECIAL_KEYS). Their order is the entry's.
_DIRECT_KEYS = ALGO_KWARGS
_SPECIAL_KEYS = (
    "n_timesteps",
    "policy",
    "n_envs",
    "normalize",
    "learning_rate",
    "policy_kwargs",
    "env_kwargs",
    "replay_buffer_class",
    "replay_buffer_kwargs",
    "noise_type",
    "noise_std",
)
_ACTIVATIONS = {"tanh": "nn.Tanh", "relu": "nn.ReLU"}
_LINEAR_PREFIX = "lin_"  # the Zoo's linear schedule: "lin_0.001"
# SB3's own defaults of the policy keywords (stable_baselines3's policies), for an entry that
# leaves them out: net_arch, activation, log_std_init (None: TD3 has no Gaussian).
_SB3_POLICY_DEFAULTS: Mapping[str, tuple[tuple[int, ...], str, float | None]] = {
    "ppo": ((64, 64), "tanh", 0.0),
    "a2c": ((64, 64), "tanh", 0.0),
    "sac": ((256, 256), "relu", -3.0),
    "td3": ((400, 300), "relu", None),
}


def _check_algo(algo: str) -> None:
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")


def zoo_entry(args: Args) -> dict[str, Any]:
    """The RL Zoo entry (for ``args.env_id`` under ``args.algo``) training these arguments.

    Raises:
        ValueError: On a setting the Zoo cannot express (a curriculum, a mix of n or max steps,
            the shared policies), named.
    """
    unsupported = {
        "curriculum": args.curriculum != "none",
        "train_n_links": bool(args.train_n_links),
        "train_max_step_deg": bool(args.train_max_step_deg),
        "features": args.features == "shared",
    }
    for name, bad in unsupported.items():
        if bad:
            raise ValueError(
                f"{name}={getattr(args, name)!r} has no RL Zoo entry (the Zoo trains one env "
                "through SB3's own policies)"
            )
    algo = args.algo
    entry: dict[str, Any] = {
        "n_timesteps": args.total_timesteps,
        "policy": "MultiInputPolicy" if args.is_goal else "MlpPolicy",
        "n_envs": args.num_envs,
        "normalize": _normalize_value(args),
        "learning_rate": (
            f"{_LINEAR_PREFIX}{args.learning_rate!r}"
            if args.lr_schedule == "linear"
            else args.learning_rate
        ),
    }
    for key in _DIRECT_KEYS[algo]:
        value = getattr(args, key)
        if value is not None:  # target_kl none: never; SAC's ent_coef none: 'auto'
            entry[key] = value
    if algo == "td3" and args.action_noise_std:
        entry["noise_type"] = "normal"
        entry["noise_std"] = args.action_noise_std
    if args.is_goal and algo not in ON_POLICY:
        entry["replay_buffer_class"] = "HerReplayBuffer"
        entry["replay_buffer_kwargs"] = (
            f"dict(n_sampled_goal={args.n_sampled_goal}, "
            f"goal_selection_strategy={args.goal_selection_strategy!r})"
        )
    entry["policy_kwargs"] = _policy_kwargs_text(args)
    env_kwargs = _env_kwargs(args)
    if env_kwargs:
        entry["env_kwargs"] = env_kwargs
    return entry


def _normalize_value(args: Args) -> bool | str:
    if args.normalize == args.normalize_reward:
        return args.normalize
    return f"dict(norm_obs={args.normalize}, norm_reward={args.normalize_reward})"


def _policy_kwargs_text(args: Args) -> str:
    parts = [
        f"net_arch={list(args.net_arch)}",
        f"activation_fn={_ACTIVATIONS[args.activation]}",
    ]
    if args.log_std_init is not None:
        parts.append(f"log_std_init={args.log_std_init!r}")
    if args.features == "kinematic":
        parts.append(f"features_extractor_class={KINEMATIC_EXTRACTOR}")
        parts.append(f"features_extractor_kwargs=dict(n_links={args.n_links})")
    return f"dict({', '.join(parts)})"


@functools.cache
def _registered_settings(env_id: str) -> Mapping[str, Any]:
    """The env settings ``gymnasium.make(env_id)`` gives (its registered config)."""
    import gymnasium

    import chain_env  # noqa: F401  (registers the ids)

    env = gymnasium.make(env_id)
    try:
        return dataclasses.asdict(env.unwrapped.config)  # type: ignore[attr-defined]
    finally:
        env.close()


def _env_kwargs(args: Args) -> dict[str, Any]:
    wanted = args.env_kwargs(args.train_max_cycles, args.target, args.start)
    made = _registered_settings(args.env_id)
    return {key: value for key, value in wanted.items() if made.get(key) != value}


def write_zoo_yaml(path: str | Path, entries: Mapping[str, Args], header: str = "") -> None:
    """Write ``{env_id: zoo_entry(args)}`` as a Zoo yaml file (atomically).

    Args:
        path: The file to write (replaced whole).
        entries: The arguments per env id; each must train on that id.
        header: Comment lines (without ``#``) put above the entries.

    Raises:
        ValueError: On an entry whose arguments train another id, or that :func:`zoo_entry`
            refuses.
    """
    data: dict[str, Any] = {}
    for env_id, args in entries.items():
        if args.env_id != env_id:
            raise ValueError(f"entry {env_id!r} holds arguments of env_id={args.env_id!r}")
        data[env_id] = zoo_entry(args)
    lines = "".join(f"# {line}".rstrip() + "\n" for line in header.splitlines())
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=False, width=4096)
    write_atomic(path, lines + text)


def args_from_zoo(env_id: str, entry: Mapping[str, Any], algo: str, **fields: Any) -> Args:
    """The :class:`Args` of a Zoo entry: what ``rl_zoo3.train --algo algo`` would train.

    Args:
        env_id: The entry's env id.
        entry: The entry (a mapping, as ``yaml.safe_load`` gives it).
        algo: The algorithm the entry is for.
        **fields: Further :class:`Args` fields (seed, out_dir, ...), not entry keys.

    Returns:
        The arguments; a key the entry leaves out takes SB3's default (the Zoo's), except
        ``n_timesteps`` and ``policy``, which the Zoo needs.

    Raises:
        ValueError: On an unknown key (named), a value this project cannot train (named), a
            missing ``n_timesteps`` or ``policy``.
    """
    _check_algo(algo)
    if not isinstance(entry, Mapping):
        raise ValueError(f"the entry of {env_id!r} must be a mapping, got {type(entry).__name__}")
    direct = _DIRECT_KEYS[algo]
    unknown = sorted(str(key) for key in entry if key not in direct and key not in _SPECIAL_KEYS)
    if unknown:
        raise ValueError(f"unknown key(s) in the {algo} entry of {env_id!r}: {', '.join(unknown)}")
    for key in ("n_timesteps", "policy"):
        if key not in entry:
            raise ValueError(f"the {algo} entry of {env_id!r} lacks {key!r}")
    out: dict[str, Any] = {"algo": algo, "env_id": env_id}
    sb3 = _sb3_defaults(algo)
    for key in direct:
        out[key] = entry.get(key, sb3.get(key))
    if algo == "sac" and out.get("ent_coef") == "auto":
        out["ent_coef"] = None
    out["total_timesteps"] = _whole(entry["n_timesteps"], "n_timesteps")
    out["num_envs"] = _whole(entry.get("n_envs", 1), "n_envs")
    out["normalize"], out["normalize_reward"] = _read_normalize(entry.get("normalize", False))
    out.update(_read_learning_rate(entry.get("learning_rate", sb3["learning_rate"])))
    out.update(_read_policy(env_id, entry["policy"]))
    out.update(_read_policy_kwargs(algo, entry.get("policy_kwargs", "dict()")))
    out.update(_read_noise(algo, entry))
    out.update(_read_replay_buffer(env_id, algo, entry))
    out.update(_read_env_kwargs(env_id, entry.get("env_kwargs", {})))
    extractor_n = out.pop("_extractor_n_links", None)
    overlap = sorted(set(fields) & set(out))
    if overlap:
        raise ValueError(f"fields set by the entry cannot be passed again: {', '.join(overlap)}")
    args = Args(**out, **fields)
    if extractor_n is not None and extractor_n != args.n_links:
        raise ValueError(
            f"features_extractor_kwargs of {env_id!r}: n_links={extractor_n!r}, "
            f"the env has {args.n_links}"
        )
    return args


def _whole(value: Any, key: str) -> int:
    # yaml reads "1e6" written with !!float as a float: the Zoo does int() too.
    if isinstance(value, bool) or not isinstance(value, int | float) or value != int(value):
        raise ValueError(f"{key} must be a whole number, got {value!r}")
    return int(value)


@functools.cache
def _sb3_defaults(algo: str) -> Mapping[str, Any]:
    import stable_baselines3

    cls = getattr(stable_baselines3, algo.upper())
    return {
        name: param.default
        for name, param in inspect.signature(cls.__init__).parameters.items()
        if param.default is not inspect.Parameter.empty
    }


def _read_normalize(value: Any) -> tuple[bool, bool]:
    if isinstance(value, bool):
        return value, value
    if isinstance(value, str):
        kwargs = _call_kwargs(value, "normalize")
        extra = sorted(set(kwargs) - {"norm_obs", "norm_reward"})
        if extra:
            raise ValueError(f"normalize: unsupported keyword(s) {', '.join(extra)}")
        obs, reward = kwargs.get("norm_obs", True), kwargs.get("norm_reward", True)
        if isinstance(obs, bool) and isinstance(reward, bool):
            return obs, reward
    raise ValueError(f"normalize must be a bool or 'dict(norm_obs=.., norm_reward=..)': {value!r}")


def _read_learning_rate(value: Any) -> dict[str, Any]:
    if isinstance(value, str) and value.startswith(_LINEAR_PREFIX):
        try:
            return {"learning_rate": float(value[len(_LINEAR_PREFIX) :]), "lr_schedule": "linear"}
        except ValueError:
            pass
    elif isinstance(value, int | float) and not isinstance(value, bool):
        return {"learning_rate": float(value), "lr_schedule": "constant"}
    raise ValueError(f"learning_rate must be a number or 'lin_<number>', got {value!r}")


def _read_policy(env_id: str, policy: Any) -> dict[str, Any]:
    expected = "MultiInputPolicy" if is_goal_id(env_id) else "MlpPolicy"
    if policy != expected:
        raise ValueError(f"policy of {env_id!r} must be {expected!r}, got {policy!r}")
    return {}


def _read_policy_kwargs(algo: str, text: Any) -> dict[str, Any]:
    if not isinstance(text, str):
        raise ValueError(f"policy_kwargs must be a 'dict(...)' string, got {text!r}")
    kwargs = _call_kwargs(text, "policy_kwargs")
    arch, activation, log_std = _SB3_POLICY_DEFAULTS[algo]
    out: dict[str, Any] = {"features": "raw"}
    for key, value in kwargs.items():
        if key == "net_arch":
            out["net_arch"] = _read_net_arch(value)
        elif key == "activation_fn":
            names = {v: k for k, v in _ACTIVATIONS.items()}
            if value not in names:
                raise ValueError(f"activation_fn must be one of {sorted(names)}, got {value}")
            out["activation"] = names[value]
        elif key == "log_std_init" and log_std is not None:
            out["log_std_init"] = _number(value, key)
        elif key == "features_extractor_class" and value == _expression(KINEMATIC_EXTRACTOR):
            out["features"] = "kinematic"
        elif (
            key == "features_extractor_kwargs"
            and isinstance(value, dict)
            and set(value) == {"n_links"}
        ):
            out["_extractor_n_links"] = value["n_links"]
        else:
            raise ValueError(f"policy_kwargs: unsupported {key}={value}")
    if "_extractor_n_links" in out and out["features"] != "kinematic":
        raise ValueError("policy_kwargs: features_extractor_kwargs without the kinematic class")
    if out["features"] == "kinematic" and "_extractor_n_links" not in out:
        raise ValueError("policy_kwargs: the kinematic features need features_extractor_kwargs")
    out.setdefault("net_arch", arch)
    out.setdefault("activation", activation)
    if log_std is not None:
        out.setdefault("log_std_init", log_std)
    return out


def _read_net_arch(value: Any) -> tuple[int, ...]:
    if isinstance(value, dict):  # dict(pi=[...], vf=[...]) / (pi, qf): one arch for both
        archs = list(value.values())
        if set(value) not in ({"pi", "vf"}, {"pi", "qf"}) or archs[0] != archs[1]:
            raise ValueError(f"net_arch: the networks must share one architecture, got {value}")
        value = archs[0]
    if not isinstance(value, list | tuple) or not all(
        isinstance(size, int) and not isinstance(size, bool) for size in value
    ):
        raise ValueError(f"net_arch must be a list of layer sizes, got {value}")
    return tuple(value)


def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{key} must be a number, got {value!r}")
    return float(value)


def _read_noise(algo: str, entry: Mapping[str, Any]) -> dict[str, Any]:
    noise_type, std = entry.get("noise_type"), entry.get("noise_std")
    if algo != "td3":
        if noise_type is not None or std is not None:
            raise ValueError(f"noise_type and noise_std are TD3's, not {algo}'s")
        return {}
    if noise_type is None:  # the Zoo adds no noise then (SB3's TD3 default: none)
        return {"action_noise_std": 0.0}
    if noise_type != "normal":
        raise ValueError(f"noise_type must be 'normal' (Gaussian), got {noise_type!r}")
    return {"action_noise_std": _number(std, "noise_std")}


def _read_replay_buffer(env_id: str, algo: str, entry: Mapping[str, Any]) -> dict[str, Any]:
    cls, kwargs = entry.get("replay_buffer_class"), entry.get("replay_buffer_kwargs")
    her = is_goal_id(env_id) and algo not in ON_POLICY  # the project's runs: HER exactly there
    if cls is None:
        if her:
            raise ValueError(f"{algo} on {env_id!r} needs replay_buffer_class HerReplayBuffer")
        if kwargs is not None:
            raise ValueError("replay_buffer_kwargs without replay_buffer_class")
        return {}
    if cls != "HerReplayBuffer" or not her:
        raise ValueError(
            f"replay_buffer_class: {cls!r} on {env_id!r} under {algo} (only HerReplayBuffer, "
            "for SAC and TD3 on a goal id)"
        )
    values = _call_kwargs(kwargs if kwargs is not None else "dict()", "replay_buffer_kwargs")
    extra = sorted(set(values) - {"n_sampled_goal", "goal_selection_strategy"})
    if extra:
        raise ValueError(f"replay_buffer_kwargs: unsupported keyword(s) {', '.join(extra)}")
    # HerReplayBuffer's own defaults for a keyword left out.
    return {
        "n_sampled_goal": values.get("n_sampled_goal", 4),
        "goal_selection_strategy": values.get("goal_selection_strategy", "future"),
    }


def _read_env_kwargs(env_id: str, kwargs: Any) -> dict[str, Any]:
    if not isinstance(kwargs, Mapping):
        raise ValueError(f"env_kwargs must be a mapping, got {kwargs!r}")
    fields = {"n_links", "max_step_deg", "action_mode", "schedule", "reward_type", "target"}
    fields |= {"start", "max_cycles"}
    extra = sorted(str(key) for key in kwargs if key not in fields)
    if extra:
        raise ValueError(f"env_kwargs: unsupported setting(s) {', '.join(extra)}")
    made = _registered_settings(env_id)
    out: dict[str, Any] = {}
    # Args resolves these itself from the id (refusing another value): pass what the entry sets.
    for key in ("schedule", "reward_type", "target", "start"):
        out[key] = kwargs.get(key, made[key])
    for key in ("n_links", "max_step_deg", "action_mode"):
        if key in kwargs:
            out[key] = kwargs[key]
    if "max_cycles" in kwargs:
        n = kwargs.get("n_links", made["n_links"])
        cycles = kwargs["max_cycles"]
        if not isinstance(cycles, int) or cycles % n:
            raise ValueError(f"env_kwargs: max_cycles={cycles!r} is no multiple of n_links={n}")
        mode = kwargs.get("action_mode", made["action_mode"])
        if cycles // n != TRAINING_CYCLES_PER_LINK[mode]:  # the default horizon stays None
            out["train_cycles_per_link"] = cycles // n
    return out


def _expression(text: str) -> str:
    return ast.unparse(ast.parse(text, mode="eval").body)


def _call_kwargs(text: str, key: str) -> dict[str, Any]:
    """The keywords of a ``dict(...)`` expression, read without evaluating it."""
    try:
        node = ast.parse(text.strip(), mode="eval").body
    except SyntaxError as exc:
        raise ValueError(f"{key} is no Python expression: {text!r}") from exc
    return _literal_call(node, key)


def _literal_call(node: ast.expr, key: str) -> dict[str, Any]:
    if not (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Name)
        and node.func.id == "dict"
        and not node.args
    ):
        raise ValueError(f"{key} must be a dict(name=value, ...) call, got {ast.unparse(node)!r}")
    return {kw.arg: _literal(kw.value, f"{key}.{kw.arg}") for kw in node.keywords if kw.arg}


def _literal(node: ast.expr, key: str) -> Any:
    # Numbers, strings, lists and nested dict(...) as values; a name or attribute (nn.Tanh, the
    # extractor) as its source text, compared by the caller.
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict":
        return _literal_call(node, key)
    if isinstance(node, ast.List | ast.Tuple):
        return [_literal(item, key) for item in node.elts]
    if isinstance(node, ast.Attribute | ast.Name) and not (
        isinstance(node, ast.Name) and node.id in ("True", "False", "None")
    ):
        return ast.unparse(node)
    if isinstance(node, ast.Call):
        return ast.unparse(node)
    try:
        return ast.literal_eval(node)
    except ValueError as exc:
        raise ValueError(f"{key}: unsupported value {ast.unparse(node)!r}") from exc


def reference_entries(algo: str) -> dict[str, Args]:
    """The arguments of the reference table's runs of ``algo``, per env id (:data:`REFERENCE_IDS`).

    Each id at the algorithm's defaults and the table's budget (:data:`REFERENCE_SETTINGS`).
    """
    _check_algo(algo)
    extra = REFERENCE_SETTINGS[algo]
    return {env_id: Args(algo=algo, env_id=env_id, **extra) for env_id in REFERENCE_IDS[algo]}


def write_reference_files(out_dir: str | Path = HYPERPARAMS_DIR) -> list[Path]:
    """Write ``<algo>.yml`` for every algorithm into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for algo in ALGOS:
        path = out / f"{algo}.yml"
        header = (
            f"RL Zoo hyperparameters of {algo.upper()} on the NLinkChain suite: the reference\n"
            "table's runs (docs/benchmark.md). Generated by `python -m train.zoo`: do not edit.\n"
            f"python -m rl_zoo3.train --algo {algo} --env ID --gym-packages chain_env "
            f"-conf train/hyperparams/{path.name}"
        )
        write_zoo_yaml(path, reference_entries(algo), header=header)
        paths.append(path)
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.zoo [--out DIR]``: write the reference files (default: the shipped)."""
    parser = argparse.ArgumentParser(
        prog="python -m train.zoo",
        description="Write the RL Zoo hyperparameter files <algo>.yml of the reference table.",
    )
    parser.add_argument("--out", default=str(HYPERPARAMS_DIR), help="directory to write into")
    ns = parser.parse_args(argv)
    for path in write_reference_files(ns.out):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
