"""``make test-fast`` still reaches every module of the packages.

The fast set is every collected test without an expensive marker (``subprocess``, ``training``,
``ray``, ``pool``, ``slow``: ``make test-fast`` deselects them). Each module of ``chain_env``,
``baselines`` and ``train`` must be imported by one of its test modules (or their conftest
files, or a module of the packages they import, imports inside functions included: the import
graph of ``test_layers.py``), so that a module whose every test is marked expensive is not left
out of the developer's loop unnoticed. A doctest counts for its own module. The ``__main__``
modules are left out: importing one runs its command (their tests start ``python -m``).

The check needs the whole collection: it runs when pytest was given no paths and no ``-k``
(``make test``, ``make test-fast``, CI), and skips otherwise.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import pytest

from tests.house.test_layers import MODULES, ROOT, _imported, _module_name

EXPENSIVE = ("subprocess", "training", "ray", "pool", "slow")
TESTS = {_module_name(path): path for path in sorted((ROOT / "tests").rglob("*.py"))}
KNOWN = {**MODULES, **TESTS}


def _parents(name: str) -> Iterable[str]:
    """The packages that importing ``name`` imports first (``a.b.c``: ``a``, ``a.b``)."""
    parts = name.split(".")
    return (".".join(parts[:end]) for end in range(1, len(parts)))


def reached(starts: Iterable[str]) -> set[str]:
    """Every module of :data:`KNOWN` that importing ``starts`` imports, ``starts`` included."""
    seen: set[str] = set()
    todo = list(starts)
    while todo:
        name = todo.pop()
        if name in seen or name not in KNOWN:
            continue
        seen.add(name)
        todo += [*_imported(name, KNOWN[name], KNOWN), *_parents(name)]
    return seen


def _conftests(path: Path) -> Iterable[str]:
    """The conftest modules pytest loads for a test file (from ``tests/`` down to its folder)."""
    for folder in [*reversed(path.parents)]:
        if folder == ROOT or ROOT not in folder.parents:
            continue
        conftest = folder / "conftest.py"
        if conftest.exists():
            yield _module_name(conftest)


def test_every_module_is_imported_by_a_fast_test(request: pytest.FixtureRequest) -> None:
    config = request.config
    if config.args_source is not pytest.Config.ArgsSource.TESTPATHS or config.option.keyword:
        pytest.skip("needs the whole collection: run pytest without paths and without -k")
    starts: set[str] = set()
    for item in request.session.items:
        if any(item.get_closest_marker(marker) for marker in EXPENSIVE):
            continue
        path = Path(item.path).resolve()
        starts.add(_module_name(path))
        starts.update(_conftests(path))
    wanted = {name for name in MODULES if not name.endswith(".__main__")}
    missing = sorted(wanted - reached(starts))
    assert not missing, f"no fast test imports {missing}: give each a test without a marker"


def test_the_reach_follows_imports_and_parent_packages() -> None:
    modules = reached(["tests.house.test_fast_coverage"])
    assert "tests.house.test_layers" in modules and "tests.house" in modules
    assert "chain_env" in reached(["chain_env.kinematics"])
