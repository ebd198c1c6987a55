"""Fuzzing the learned-policy files: mutated copies of the shipped ones are refused, by name.

Each case copies ``baselines/data/learned/`` into a temporary directory, spoils one thing
(a field of ``cyclic_shared.json``, its text, or the tensors of ``cyclic_shared.pt``) and loads
it: the load raises ``ValueError`` naming the file, the field and the value, in a message of a
few hundred characters at most, before any actor is built (a trap replaces the builder), and
never another exception. A property test draws arbitrary JSON values for the fields.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

torch = pytest.importorskip("torch")

from baselines import learned  # noqa: E402  (after the torch skip)
from baselines.learned import (  # noqa: E402
    LEARNED_DIR,
    SETTINGS_FILE,
    WEIGHTS_FILE,
    LearnedSettings,
    UnsupportedSettingsError,
    load_learned,
)
from baselines.learned_settings import (  # noqa: E402
    MAX_HIDDEN_SIZE,
    MAX_PROVENANCE_BYTES,
    MAX_SETTINGS_BYTES,
)
from chain_env.constants import MAX_LINKS  # noqa: E402

SHIPPED = json.loads((LEARNED_DIR / SETTINGS_FILE).read_text(encoding="utf-8"))
LONGEST = 500  # characters of a refusal: a file's name, the field, a value cut short


def _copy(folder: Path) -> Path:
    shutil.copytree(LEARNED_DIR, folder)
    return folder


@pytest.fixture
def policy(tmp_path) -> Path:
    """A copy of the shipped policy's two files."""
    return _copy(tmp_path / "policy")


@pytest.fixture
def no_actor(monkeypatch) -> None:
    """Building an actor fails the test: a refusal must come before any torch allocation."""

    def trap(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("an actor was built from a file that should have been refused")

    monkeypatch.setattr(learned, "_build_actor", trap)


def _write(folder: Path, **changes: Any) -> Path:
    path = folder / SETTINGS_FILE
    path.write_text(json.dumps({**SHIPPED, **changes}, indent=2), encoding="utf-8")
    return path


def _refusal(folder: Path, *words: str, file: str = SETTINGS_FILE) -> str:
    """Load ``folder``, expect a ``ValueError`` naming ``file`` and ``words``; its message."""
    with pytest.raises(ValueError) as info:
        load_learned(10.0, folder)
    message = str(info.value)
    assert str(folder / file) in message, message
    for word in words:
        assert word in message, message
    assert len(message) < LONGEST and "\n" not in message, message
    return message


# --- one field at a time: (field, value, how the message shows it) --------------------------
# (A wrong type for the integers and the features version, an action mode other than "cyclic"
# and text that is not UTF-8 were refused already: tests/baselines/test_learned.py.)

MUTATIONS: list[tuple[str, Any, str]] = [
    ("activation", "sigmoid", "'sigmoid'"),
    ("activation", "TANH", "'TANH'"),
    ("activation", 1, "got 1"),
    ("activation", None, "None"),
    ("activation", ["tanh"], "['tanh']"),
    ("net_arch", [-1, 64], "got -1"),
    ("net_arch", [0, 64], "got 0"),
    ("net_arch", [1e6, 1e6], "1000000.0"),
    ("net_arch", [64.7, 64.2], "64.7"),
    ("net_arch", [64.0, 64.0], "64.0"),
    ("net_arch", [20000, 20000], "20000"),
    ("net_arch", [True, 64], "True"),
    ("net_arch", [64, "64"], "'64'"),
    ("net_arch", [], "[]"),
    ("net_arch", [64] * 17, "[64, 64"),
    ("net_arch", "64", "'64'"),
    ("net_arch", 64, "got 64"),
    ("net_arch", None, "None"),
    ("net_arch", [[64], [64]], "[64]"),
    ("net_arch", [32, 32], "[32, 32]"),  # well formed, but not the weights' shapes
    ("net_arch", [64, 64, 64], "[64, 64, 64]"),
    ("error_limit", "0.01", "'0.01'"),
    ("error_limit", 0, "got 0"),
    ("error_limit", -1, "got -1"),
    ("error_limit", True, "True"),
    ("error_limit", [0.01], "[0.01]"),
    ("error_limit", 1e-20, "1e-20"),
    ("error_limit", 5.0, "5.0"),  # not below the shortest chain (min_links 1: L = 1)
    ("error_limit", None, "None"),
    ("max_step_deg", "10", "'10'"),
    ("max_step_deg", 10.0, "got 10.0"),
    ("max_step_deg", [], "[]"),
    ("max_step_deg", [0], "got 0"),
    ("max_step_deg", [-10], "-10"),
    ("max_step_deg", [361], "361"),
    ("max_step_deg", ["10"], "'10'"),
    ("max_step_deg", [True], "True"),
    ("max_step_deg", [[10]], "[10]"),
    ("max_step_deg", [10] * 65, "[10, 10"),
    ("min_links", -5, "-5"),
    ("min_links", 0, "got 0"),
    ("min_links", 10**30, str(10**30)),
    ("min_links", 2000, "2000"),  # above max_links 1000
    ("max_links", 10**30, str(10**30)),
    ("max_links", MAX_LINKS + 1, str(MAX_LINKS + 1)),
    ("max_links", 0, "got 0"),
    ("schedule", "bogus", "'bogus'"),
    ("schedule", "CCD", "'CCD'"),
    ("schedule", 1, "got 1"),
    ("schedule", None, "None"),
    ("provenance", "hello", "'hello'"),
    ("provenance", [1, 2], "[1, 2]"),
    ("provenance", None, "None"),
    ("provenance", 7, "got 7"),
    ("provenance", {"log": "x" * MAX_PROVENANCE_BYTES}, "bytes"),
    ("provenance", {"deep": json.loads("[" * 40 + "]" * 40)}, "deeper"),
]


@pytest.mark.parametrize(
    ("name", "value", "shown"), MUTATIONS, ids=[f"{m[0]}={m[2][:20]}" for m in MUTATIONS]
)
def test_a_bad_field_is_refused_naming_the_file_the_field_and_the_value(
    policy, no_actor, name, value, shown
) -> None:
    _write(policy, **{name: value})
    _refusal(policy, name, shown)


# --- the file's text ------------------------------------------------------------------------


def _text(folder: Path, text: str | bytes) -> None:
    path = folder / SETTINGS_FILE
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")


def _shipped_text(**raw: str) -> str:
    """The shipped JSON with fields replaced by raw JSON text (what ``json.dumps`` cannot write)."""
    text = json.dumps(SHIPPED)
    for name, value in raw.items():
        text = text.replace(f'"{name}": {json.dumps(SHIPPED[name])}', f'"{name}": {value}', 1)
    assert text != json.dumps(SHIPPED)
    return text


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("[" * 100_000 + "]" * 100_000, ("nests too deep",)),
        ('{"provenance": ' + '{"a": ' * 100_000 + "1" + "}" * 100_001, ("nests too deep",)),
        (_shipped_text(error_limit="NaN"), ("NaN",)),
        (_shipped_text(error_limit="1e400"), ("error_limit", "inf")),
        (_shipped_text(provenance='{"score": Infinity}'), ("Infinity",)),
        (_shipped_text(schedule='"ccd", "schedule": "iccd"'), ("'schedule' appears twice",)),
        (_shipped_text(min_links="9" * 5000), ("not readable JSON",)),
        (json.dumps(SHIPPED) + " " * MAX_SETTINGS_BYTES, ("larger than",)),
    ],
    ids=["deep", "deep-provenance", "nan", "1e400", "infinity", "twice", "digits", "big"],
)
def test_a_bad_settings_text_is_refused_naming_the_file(policy, no_actor, text, words) -> None:
    _text(policy, text)
    _refusal(policy, *words)


def test_a_settings_file_over_the_bound_is_refused_unread(policy, no_actor, monkeypatch) -> None:
    from baselines import learned_settings

    path = policy / SETTINGS_FILE
    with path.open("r+b") as handle:
        handle.truncate(8 * MAX_SETTINGS_BYTES)  # sparse: nothing to read but its size
    reads: list[int] = []

    class Handle:
        def __init__(self, file: Any, mode: str) -> None:
            self.handle = open(file, mode)  # closed by __exit__

        def __enter__(self) -> Handle:
            return self

        def __exit__(self, *exc: Any) -> None:
            self.handle.close()

        def fileno(self) -> int:
            return self.handle.fileno()

        def read(self, size: int = -1) -> bytes:
            reads.append(size)
            return self.handle.read(size)

    monkeypatch.setattr(learned_settings, "open", Handle, raising=False)
    _refusal(policy, "larger than", str(MAX_SETTINGS_BYTES))
    assert reads == []  # refused from its size, before any read


# --- the weights ----------------------------------------------------------------------------


def _spoil_state(folder: Path, name: str, value: Any) -> None:
    state = torch.load(folder / WEIGHTS_FILE, weights_only=True)
    state[name] = value
    torch.save(state, folder / WEIGHTS_FILE)


def _with(tensor_name: str, index: tuple[int, ...], value: float) -> Any:
    state = torch.load(LEARNED_DIR / WEIGHTS_FILE, weights_only=True)
    tensor = state[tensor_name].clone()
    tensor[index] = value
    return tensor


@pytest.mark.parametrize(
    ("name", "value", "words"),
    [
        ("trunk.2.weight", lambda: _with("trunk.2.weight", (3, 5), math.nan), "NaN or infinite"),
        ("head.bias", lambda: _with("head.bias", (0,), math.inf), "NaN or infinite"),
        ("trunk.0.bias", lambda: _with("trunk.0.bias", (0,), -math.inf), "NaN or infinite"),
        ("head.weight", lambda: torch.zeros(1, 64, dtype=torch.int64), "not floating point"),
        ("head.weight", lambda: torch.zeros(1, 64, dtype=torch.bool), "not floating point"),
        # A one-element view of a large storage: torch.save writes the whole storage.
        ("head.bias", lambda: torch.zeros(4_000_000)[:1], "bytes, more than"),
    ],
    ids=["nan", "inf", "-inf", "int64", "bool", "big-storage"],
)
def test_bad_weights_are_refused_naming_the_file_and_tensor(
    policy, no_actor, name, value, words
) -> None:
    _spoil_state(policy, name, value())
    message = _refusal(policy, words, file=WEIGHTS_FILE)
    if "bytes" not in words:
        assert name in message


def test_settings_are_checked_when_built_in_python_too() -> None:
    for changes in (
        {"net_arch": (64.7, 64.2)},
        {"net_arch": (MAX_HIDDEN_SIZE + 1,)},
        {"max_step_deg": "10"},
        {"min_links": -5},
        {"max_links": 10**30},
        {"schedule": "bogus"},
        {"provenance": "hello"},
        {"provenance": {1: "a key JSON would turn into '1'"}},
        {"error_limit": 0.0},
    ):
        with pytest.raises(ValueError, match=next(iter(changes))):
            LearnedSettings(**changes)


def test_the_shipped_files_load_as_before() -> None:
    # Every field of the shipped file is inside the bounds, and reads back as written.
    policy = load_learned(10.0)
    assert policy.settings.to_json() == SHIPPED
    assert policy.settings.net_arch == (64, 64)
    assert policy.settings.max_step_deg == (1.0, 10.0, 100.0)
    assert (LEARNED_DIR / SETTINGS_FILE).stat().st_size < MAX_SETTINGS_BYTES
    with pytest.raises(ValueError, match="max_step_deg"):
        load_learned("10", LEARNED_DIR)  # type: ignore[arg-type]


# --- arbitrary JSON values ------------------------------------------------------------------

JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**40), 10**40)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=12)
    | st.sampled_from(["tanh", "relu", "ccd", "iccd", "cyclic", "joints", 10.0, 64, 2, 1000]),
    lambda inner: (
        st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=12,
)


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.dictionaries(st.sampled_from([*sorted(SHIPPED), "dropout"]), JSON_VALUES, min_size=1,
                       max_size=3))  # fmt: skip
def test_arbitrary_json_values_load_or_are_refused_by_name(tmp_path_factory, changes) -> None:
    folder = _copy(tmp_path_factory.mktemp("fuzz") / "policy")
    _write(folder, **changes)
    try:
        policy = load_learned(10.0, folder)
    except UnsupportedSettingsError as exc:  # well formed, but not made for 10°
        assert "max_step_deg" in changes and "max_step_deg" in str(exc)
    except ValueError as exc:
        message = str(exc)
        assert str(folder) in message and len(message) < LONGEST, message
        assert any(name in message for name in changes), message
    else:
        settings_ = policy.settings
        assert settings_.net_arch == (64, 64) and 1 <= settings_.min_links <= settings_.max_links
        assert math.isfinite(settings_.error_limit) and settings_.error_limit > 0
        assert settings_.schedule in ("ccd", "iccd") and settings_.activation in ("tanh", "relu")
