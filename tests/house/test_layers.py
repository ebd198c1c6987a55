"""The house rules that keep the code base readable: layers, no import circle, module sizes.

Every import counts, those inside functions included (an import inside a function is still a
dependency; it only moves the failure to run time). The layers, bottom to top:
``chain_env`` <- the solvers (``baselines`` but its harness) <- the evaluation harness
(``baselines.evaluation``) <- ``train``; an import may only point down or sideways.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator, Mapping
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("chain_env", "baselines", "train")
MAX_LINES = 600
# The deliberate unrolling of the two-row loop (see its module docstring).
LONGER = {"baselines/kernels.py": 800}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {
        _module_name(path): path
        for package in PACKAGES
        for path in sorted((ROOT / package).rglob("*.py"))
    }


MODULES = _modules()


def _imported(name: str, path: Path, known: Mapping[str, Path] | None = None) -> Iterator[str]:
    """The project modules ``name`` imports, anywhere in its file (of ``known``: by default the
    packages' :data:`MODULES`)."""
    known = MODULES if known is None else known
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            candidates = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            # ``from pkg import sub`` imports the submodule; ``from pkg import name`` the package.
            subs = [f"{module}.{alias.name}" for alias in node.names]
            candidates = [sub for sub in subs if sub in known] or [module]
        else:
            continue
        for candidate in candidates:
            while candidate and candidate not in known:
                candidate = candidate.rpartition(".")[0]
            if candidate and candidate != name:
                yield candidate


GRAPH = {name: sorted(set(_imported(name, path))) for name, path in MODULES.items()}


def layer(module: str) -> int:
    """0 for ``chain_env``, 1 the solvers, 2 the evaluation harness, 3 ``train``."""
    if module.startswith("chain_env"):
        return 0
    if module == "baselines.evaluation" or module.startswith("baselines.evaluation."):
        return 2
    if module.startswith("baselines"):
        return 1
    return 3


def test_the_graph_sees_imports_inside_functions():
    # A known edge that only exists inside a function body: the check reads every import.
    assert any(GRAPH.values())
    assert "chain_env.kinematics" in GRAPH["baselines.kernels"]


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_down_the_layers(module):
    upward = [dep for dep in GRAPH[module] if layer(dep) > layer(module)]
    assert not upward, f"{module} (layer {layer(module)}) imports a higher layer: {upward}"


def _cycles() -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for dep in GRAPH[node]:
            if dep not in index:
                visit(dep)
                low[node] = min(low[node], low[dep])
            elif dep in on_stack:
                low[node] = min(low[node], index[dep])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(GRAPH):
        if node not in index:
            visit(node)
    return found


def test_no_import_circle():
    assert _cycles() == []


def test_a_circle_is_found():
    GRAPH["chain_env.constants"].append("chain_env.kinematics")
    try:
        assert ["chain_env.constants", "chain_env.kinematics"] in _cycles()
    finally:
        GRAPH["chain_env.constants"].remove("chain_env.kinematics")


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_module_over_the_house_limit(module):
    path = MODULES[module]
    relative = path.relative_to(ROOT).as_posix()
    lines = len(path.read_text(encoding="utf-8").splitlines())
    assert lines <= LONGER.get(relative, MAX_LINES), f"{relative}: {lines} lines"
