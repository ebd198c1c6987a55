"""``baselines.learned``: one set of weights at any ``n``, its compiled forward pass, loading."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import pytest

import chain_env  # noqa: F401  (registers NLinkChain-v0)

torch = pytest.importorskip("torch")

from baselines.learned import (  # noqa: E402  (after the torch skip)
    FEATURES_VERSION,
    SETTINGS_FILE,
    WEIGHTS_FILE,
    CyclicActor,
    LearnedPolicy,
    LearnedSettings,
    UnsupportedSettingsError,
    load_learned,
    save_learned,
)

MAX_STEP_DEG = 10.0
NET_ARCH = (16, 16)


def _actor(head: str = "zero", seed: int = 0, max_step_deg: float = MAX_STEP_DEG) -> Any:
    """A small actor: a zero head (exactly CCD's action rule) or a random non-zero one."""
    torch.manual_seed(seed)
    actor = CyclicActor(list(NET_ARCH), "tanh", math.radians(max_step_deg))
    if head == "zero":
        torch.nn.init.zeros_(actor.head.weight)
        torch.nn.init.zeros_(actor.head.bias)
    else:
        # Small enough that many actions stay inside [-1, 1] (the clip hides nothing there).
        torch.nn.init.normal_(actor.head.weight, std=0.3)
        torch.nn.init.normal_(actor.head.bias, std=0.3)
    return actor


def _save(folder: Path, head: str = "zero", seed: int = 0, **settings: Any) -> tuple[Path, Any]:
    actor = _actor(head, seed)
    save_learned(actor, LearnedSettings(net_arch=NET_ARCH, **settings), folder)
    return folder, actor


def _observations(n_links: int, episodes: int = 4, steps: int = 40) -> np.ndarray:
    """Cyclic observations of real env states, far from and near the target.

    Random starts and targets; a few random actions, then CCD's own (``phi / max_step``), so
    that the CCD angle gets small and the actions fall inside the clip too.
    """
    env = gymnasium.make(
        "NLinkChain-v0", n_links=n_links, action_mode="cyclic", start="random", max_cycles=10**6
    )
    rng = np.random.default_rng(n_links)
    max_step = math.radians(MAX_STEP_DEG)
    rows = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=100 * n_links + episode)
        rows.append(obs)
        for step in range(steps):
            if step < 4:
                action = rng.uniform(-1.0, 1.0, size=(1,))
            else:
                action = np.array([math.atan2(obs[-1], obs[-2]) / max_step])
            obs, _, terminated, _, _ = env.step(action.astype(np.float32))
            rows.append(obs)
            if terminated:
                break
    env.close()
    return np.stack(rows)


@pytest.fixture
def zero_policy(tmp_path) -> LearnedPolicy:
    folder, _ = _save(tmp_path / "zero")
    return load_learned(MAX_STEP_DEG, folder)


# --- acting at any n --------------------------------------------------------------------------


def test_one_set_of_weights_acts_at_any_n(tmp_path) -> None:
    folder, _ = _save(tmp_path / "policy", head="random")
    policy = load_learned(MAX_STEP_DEG, folder)
    for n_links in (3, 10, 37):
        batch = _observations(n_links)
        actions, state = policy.predict(batch)
        assert state is None
        assert actions.shape == (len(batch), 1) and actions.dtype == np.float32
        assert np.all(np.abs(actions) <= 1.0)
        single, _ = policy.predict(batch[0])
        assert single.shape == (1,)
        np.testing.assert_array_equal(single, actions[0])  # row-wise: a batch of one agrees
        again, _ = policy.predict(batch.copy())
        np.testing.assert_array_equal(again, actions)  # deterministic
        policy.check(n_links, MAX_STEP_DEG, "cyclic")


@pytest.mark.parametrize("n_links", [2, 3, 10, 37])
def test_the_compiled_forward_pass_is_the_torch_actor(tmp_path, n_links) -> None:
    folder, actor = _save(tmp_path / "policy", head="random", seed=n_links)
    policy = load_learned(MAX_STEP_DEG, folder)
    batch = _observations(n_links)
    with torch.no_grad():
        expected = actor(torch.from_numpy(batch)).clamp(-1.0, 1.0).numpy()
    actions, _ = policy.predict(batch)
    np.testing.assert_allclose(actions, expected, atol=1e-4, rtol=0.0)
    # The comparison means something: actions inside the clip, and a head that moves them.
    assert np.sum(np.abs(expected) < 0.99) >= len(batch) // 4
    ccd = np.clip(np.arctan2(batch[:, -1], batch[:, -2]) / math.radians(MAX_STEP_DEG), -1, 1)
    assert np.max(np.abs(actions[:, 0] - ccd)) > 1e-2


def test_a_zero_head_is_ccds_action_rule(zero_policy) -> None:
    for n_links in (3, 10, 37):
        batch = _observations(n_links)
        actions, _ = zero_policy.predict(batch)
        phi = np.arctan2(batch[:, -1].astype(np.float64), batch[:, -2].astype(np.float64))
        ccd = np.clip(phi / math.radians(MAX_STEP_DEG), -1.0, 1.0)
        np.testing.assert_allclose(actions[:, 0], ccd, atol=1e-6, rtol=0.0)


def test_a_zero_head_reaches_the_targets_ccd_reaches(zero_policy) -> None:
    from baselines import CCDPolicy
    from baselines.evaluation.episodes import run_episodes, run_episodes_lockstep

    kwargs = {"n_links": 4, "max_step_deg": MAX_STEP_DEG, "action_mode": "cyclic",
              "schedule": "ccd"}  # fmt: skip
    learned = run_episodes_lockstep(zero_policy, kwargs, 5, 7, 2000, name="Learned")
    ccd = run_episodes(CCDPolicy, kwargs, 5, 7, 2000)
    assert any(row["success"] for row in ccd)
    for mine, theirs in zip(learned, ccd, strict=True):
        assert (mine["target_x"], mine["target_y"]) == (theirs["target_x"], theirs["target_y"])
        assert mine["success"] == theirs["success"]
        if theirs["success"]:
            # The same rule from float32 observations: the same path up to rounding.
            assert abs(mine["cycles"] - theirs["cycles"]) <= max(2, theirs["cycles"] // 10)


def test_predict_refuses_what_it_was_not_made_for(tmp_path) -> None:
    folder, _ = _save(tmp_path / "policy", min_links=2, max_links=20)
    policy = load_learned(MAX_STEP_DEG, folder)
    joints = np.zeros((2, 3 * 10 + 8), dtype=np.float32)  # 3 n + 8: a joints-mode observation
    with pytest.raises(ValueError, match="joints-mode observation"):
        policy.predict(joints)
    with pytest.raises(UnsupportedSettingsError, match=r"n_links 2\.\.20, got 21"):
        policy.predict(np.zeros((1, 3 * 21 + 10), dtype=np.float32))
    with pytest.raises(ValueError, match="1-D or 2-D"):
        policy.predict(np.zeros((1, 1, 40), dtype=np.float32))
    with pytest.raises(UnsupportedSettingsError, match="'cyclic' mode, not 'joints'"):
        policy.check(10, MAX_STEP_DEG, "joints")
    with pytest.raises(UnsupportedSettingsError, match=r"n_links 2\.\.20, got 1"):
        policy.check(1, MAX_STEP_DEG)
    with pytest.raises(UnsupportedSettingsError, match="max_step_deg 10, got 5"):
        policy.check(10, 5.0)


# --- loading ----------------------------------------------------------------------------------


def test_a_saved_policy_loads_with_its_settings(tmp_path) -> None:
    folder, _ = _save(tmp_path / "policy", schedule="iccd", max_step_deg=(5.0, 10.0),
                      provenance={"seed": 3})  # fmt: skip
    assert sorted(p.name for p in folder.iterdir()) == sorted([SETTINGS_FILE, WEIGHTS_FILE])
    policy = load_learned(5.0, folder)
    assert policy.settings.schedule == "iccd" and policy.max_step_deg == 5.0
    assert policy.settings.net_arch == NET_ARCH and policy.settings.provenance == {"seed": 3}
    assert policy.settings.features_version == FEATURES_VERSION
    with pytest.raises(UnsupportedSettingsError, match="acts at max_step_deg 5"):
        policy.check(10, 10.0)  # supported, but this object is bound to 5 degrees


def _edit_settings(folder: Path, **changes: Any) -> None:
    path = folder / SETTINGS_FILE
    data = json.loads(path.read_text(encoding="utf-8"))
    data.update(changes)
    path.write_text(json.dumps(data), encoding="utf-8")


@pytest.mark.parametrize(
    ("spoil", "words"),
    [
        (lambda f: (f / SETTINGS_FILE).unlink(), f"no learned policy file .*{SETTINGS_FILE}"),
        (lambda f: (f / WEIGHTS_FILE).unlink(), f"no learned policy file .*{WEIGHTS_FILE}"),
        (lambda f: (f / SETTINGS_FILE).write_text("{not json", encoding="utf-8"),
         "is not readable JSON"),
        (lambda f: (f / SETTINGS_FILE).write_text("[1, 2]", encoding="utf-8"),
         "expected a JSON object, got list"),
        (lambda f: _edit_settings(f, dropout=0.1), r"unknown entries \['dropout'\]"),
        (lambda f: _edit_settings(f, features_version=FEATURES_VERSION + 1),
         f"features_version {FEATURES_VERSION + 1} is not this package's {FEATURES_VERSION}"),
        (lambda f: _edit_settings(f, min_links="two"), "min_links must be an integer"),
        (lambda f: _edit_settings(f, action_mode="joints"), "action_mode 'joints' is not"),
        (lambda f: _edit_settings(f, net_arch=[8, 8]), "does not fit the settings"),
        (lambda f: (f / WEIGHTS_FILE).write_bytes(b"not a torch file"),
         "is not a tensors-only state dict"),
    ],
)  # fmt: skip
def test_load_learned_refuses_bad_files(tmp_path, spoil, words) -> None:
    folder, _ = _save(tmp_path / "policy")
    spoil(folder)
    with pytest.raises(ValueError, match=words) as exc:
        load_learned(MAX_STEP_DEG, folder)
    assert str(folder) in str(exc.value)


def test_load_learned_refuses_weights_of_the_wrong_shape(tmp_path) -> None:
    folder, actor = _save(tmp_path / "policy")
    state = torch.load(folder / WEIGHTS_FILE, weights_only=True)
    outputs, inputs = actor.head.weight.shape
    state["head.weight"] = torch.zeros(outputs, inputs - 1)  # one hidden unit short
    torch.save(state, folder / WEIGHTS_FILE)
    with pytest.raises(ValueError, match=r"(?s)does not fit the settings.*head\.weight"):
        load_learned(MAX_STEP_DEG, folder)


def test_load_learned_refuses_an_unsupported_max_step(tmp_path) -> None:
    folder, _ = _save(tmp_path / "policy")
    with pytest.raises(UnsupportedSettingsError, match="supports max_step_deg 10, got 5"):
        load_learned(5.0, folder)
    with pytest.raises(ValueError, match="no learned policy file"):
        load_learned(MAX_STEP_DEG, tmp_path / "nowhere")


TRAP_CALLS: list[str] = []


def _trap(marker: str) -> dict[str, Any]:
    """What a malicious pickle would run: it records the call and leaves a file behind."""
    TRAP_CALLS.append(marker)
    Path(marker).touch()
    return {}


class _Trap:
    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self) -> tuple[Any, tuple[str]]:
        return _trap, (self.marker,)


def test_a_pickle_in_the_weights_file_is_refused_without_running(tmp_path) -> None:
    folder, _ = _save(tmp_path / "policy")
    marker = tmp_path / "trap-ran"
    state = torch.load(folder / WEIGHTS_FILE, weights_only=True)
    state["head.bias"] = _Trap(marker)
    torch.save(state, folder / WEIGHTS_FILE)
    TRAP_CALLS.clear()
    with pytest.raises(ValueError, match="is not a tensors-only state dict") as exc:
        load_learned(MAX_STEP_DEG, folder)
    assert str(folder / WEIGHTS_FILE) in str(exc.value)
    assert TRAP_CALLS == [] and not marker.exists()
    # The trap is real: an unrestricted load runs it.
    torch.load(folder / WEIGHTS_FILE, weights_only=False)
    assert TRAP_CALLS == [str(marker)] and marker.exists()


# --- the shipped policy -----------------------------------------------------------------------


def test_shipped_policy_loads() -> None:
    # Fails until the package ships baselines/data/learned/cyclic_shared.{json,pt}.
    policy = load_learned()
    assert policy.settings.action_mode == "cyclic"
    for n_links in (10, 100):
        policy.check(n_links, 10.0)
        env = gymnasium.make("NLinkChain-v0", n_links=n_links, action_mode="cyclic",
                             schedule=policy.settings.schedule)  # fmt: skip
        obs, _ = env.reset(seed=n_links)
        action, _ = policy.predict(obs)
        assert action.shape == (1,) and np.isfinite(action).all() and abs(action[0]) <= 1.0
        obs, *_ = env.step(action)
        assert policy.predict(np.stack([obs, obs]))[0].shape == (2, 1)
        env.close()
