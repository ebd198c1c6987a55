"""Property-based checks of the argument surfaces of ``train``: every input either works or is
refused with a ``ValueError`` naming it (on the command line: status 2, the flag named).

Bounded and derandomised (the ``ci`` hypothesis profile of ``tests/conftest.py``); nothing here
trains or builds more than a small vector env.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import re
import typing
import warnings
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from train import SB3VecEnv, make_sb3_vec_env
from train.config import FLOAT_BOUNDS, INT_BOUNDS, Args
from train.config_cli import flag_of, parse_args

FIELDS = [f.name for f in dataclasses.fields(Args)]
BOOL_FIELDS = ["normalize", "normalize_reward", "tensorboard", "progress_bar", "overwrite"]
CHOICES = ["joints", "cyclic", "ccd", "iccd", "log", "random", "point1", "straight", "distance"]
CHOICES += ["none", "native", "dummy", "tanh", "relu", "linear", "raw", "kinematic"]
EDGE_INTS = [0, 1, 2, -1, 2**31 - 1, 2**31, 2**32 - 1, 2**32, 2**63, 10**12 + 1, 10**30]

hostile = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.sampled_from(EDGE_INTS),
    st.integers(-3, 3000),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-5, 5).map(np.int64),
    st.floats(-2.0, 2.0).map(np.float32),
    st.text(max_size=4),
    st.sampled_from(CHOICES),
    st.lists(st.integers(-3, 5000), max_size=20),
    st.tuples(st.integers(1, 64), st.integers(1, 64)),
)

BOUNDED = settings(max_examples=150, suppress_health_check=[HealthCheck.too_slow])


def valid(name: str) -> st.SearchStrategy[Any]:
    """Values of a field within its own bounds (combinations may still be refused)."""
    hint = typing.get_type_hints(Args)[name]
    if typing.get_origin(hint) is typing.Literal:
        return st.sampled_from(typing.get_args(hint))
    choices = [a for a in typing.get_args(hint) if typing.get_origin(a) is typing.Literal]
    if choices:  # Literal[...] | None: a choice, or None (the env id's or the algorithm's)
        return st.sampled_from((*typing.get_args(choices[0]), None))
    if name in INT_BOUNDS:
        return st.integers(*INT_BOUNDS[name])
    if name in FLOAT_BOUNDS:
        low, high, low_open = FLOAT_BOUNDS[name]
        return st.floats(low, high, exclude_min=low_open)
    if name in BOOL_FIELDS:
        return st.booleans()
    if name == "net_arch":
        return st.lists(st.integers(1, 4096), min_size=1, max_size=16)
    if name in ("eval_n_links", "train_n_links"):
        return st.lists(st.integers(1, 1000), max_size=16).map(tuple)
    if name == "train_max_step_deg":
        return st.lists(st.floats(0.01, 360.0), max_size=16).map(tuple)
    assert name == "out_dir", name
    return st.text(min_size=1).filter(lambda t: "\0" not in t)


@st.composite
def args_kwargs(draw: st.DrawFn) -> dict[str, Any]:
    names = draw(st.lists(st.sampled_from(FIELDS), max_size=4, unique=True))
    return {name: draw(st.one_of(valid(name), hostile)) for name in names}


@BOUNDED
@given(args_kwargs())
def test_args_either_build_or_name_a_given_field(kwargs: dict[str, Any]) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            args = Args(**kwargs)
        except ValueError as exc:
            event("refused")
            assert any(name in str(exc) for name in kwargs), (kwargs, str(exc))
            return
    event("accepted")
    assert Args.from_json(json.loads(json.dumps(args.to_json()))) == args


# The text of a value on the command line: numbers at and past the bounds, spellings argparse
# and int()/float() treat specially, and a little noise (no leading "-" but a number's).
value_text = st.one_of(
    st.sampled_from(
        ["nan", "inf", "-inf", "1e999", "-1", "-0.0", "0", "1", "2", "1e3", "0x10", "1_0", " 5 "]
        + ["none", "NONE", "None", "", "x", "\x00", "٣", "1e-320", "3.5", "True"]
        + [str(v) for v in EDGE_INTS]
        + CHOICES
    ),
    st.integers(-(2**70), 2**70).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(alphabet="0123456789.eE+_abc", max_size=6),
)


@st.composite
def argv_segments(draw: st.DrawFn) -> list[str]:
    name = draw(st.sampled_from(FIELDS))
    flag = flag_of(name)
    if name in BOOL_FIELDS:
        return [draw(st.sampled_from([flag, "--no-" + flag[2:]]))]
    if name == "net_arch":
        return [flag, *draw(st.lists(value_text, max_size=18))]
    return [flag, draw(value_text)]


def _squash(text: str) -> str:
    return re.sub(r"\s", "", text)


@settings(max_examples=60, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(argv_segments(), min_size=1, max_size=3))
def test_parse_args_either_parses_or_exits_2_naming_a_given_flag(
    segments: list[list[str]],
) -> None:
    argv = [token for segment in segments for token in segment]
    err, out = io.StringIO(), io.StringIO()
    quiet = contextlib.redirect_stderr(err), contextlib.redirect_stdout(out)
    with warnings.catch_warnings(), quiet[0], quiet[1]:
        warnings.simplefilter("ignore")
        try:
            parse_args(argv)
        except SystemExit as exc:
            event("refused")
            assert exc.code == 2, (argv, exc.code)
        else:
            event("accepted")
            return
    text = _squash(err.getvalue() + out.getvalue())
    assert "Traceback" not in text
    flags = {segment[0].replace("--no-", "--") for segment in segments}
    assert any(_squash(flag) in text for flag in flags), (argv, err.getvalue())


@settings(max_examples=80, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.fixed_dictionaries(
        {},
        optional={
            "env_id": st.one_of(
                st.sampled_from(["NLinkChain-v0", "chain_env:NLinkChain-v0", "CartPole-v1", ""]),
                hostile,
            ),
            "num_envs": st.one_of(st.integers(-2, 4), hostile),
            "seed": st.one_of(st.none(), st.integers(-2, 2**33), hostile),
            "curriculum": st.one_of(st.none(), st.floats(-1.0, 3.0), hostile),
            "monitor": st.one_of(st.booleans(), hostile),
            "n_links": st.one_of(st.integers(-1, 4), st.sampled_from([2**31, 10**30, 2.0])),
        },
    )
)
def test_make_sb3_vec_env_either_works_or_names_the_argument(kwargs: dict[str, Any]) -> None:
    try:
        env = make_sb3_vec_env(**kwargs)
    except ValueError as exc:
        event("refused")
        assert any(name in str(exc) for name in kwargs), (kwargs, str(exc))
        return
    event("accepted")
    env.reset()
    env.close()


@BOUNDED
@given(hostile)
def test_sb3_vec_env_refuses_anything_but_a_same_step_vector_env(value: Any) -> None:
    with pytest.raises(ValueError, match="vec_env"):
        SB3VecEnv(value)
