"""The house's three one-way layers, read from the source's own imports.

- ``fleet.algorithms`` (the learners) imports the standard library, torch, tensordict, torchrl
  and numpy, and nothing else of fleet;
- ``fleet.envs`` (the plant, its scenario schema and its plugin protocol) imports the standard
  library and its simulation stack (numpy, scipy, fcl, pydantic, yaml, pettingzoo, gymnasium,
  matplotlib for drawing, trimesh for mesh files), and nothing else of fleet;
- ``fleet`` (training, evaluation, compare, runs, the CLI) sits on both.

The checker reads every ``import`` with :mod:`ast` (those inside functions and under
``TYPE_CHECKING`` too: a lazy import is still a dependency), so a contract breaks the moment a
line is written, not when it first runs. It also fails on an import cycle between modules at
module level. The planted tests show that it does fail: an upward import, a sideways import
between the two lower layers, a foreign package and a cycle, each in a throwaway tree.
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: import name of each layer -> its folder in the repository (see pyproject's package-dir)
LAYERS = {"fleet.algorithms": "algorithms", "fleet.envs": "envs", "fleet": "fleet"}

#: the layers each layer may import (itself included)
MAY_IMPORT = {
    "fleet.algorithms": {"fleet.algorithms"},
    "fleet.envs": {"fleet.envs"},
    "fleet": {"fleet", "fleet.envs", "fleet.algorithms"},
}

#: third-party distributions each layer may import; None: any
THIRD_PARTY: dict[str, set[str] | None] = {
    "fleet.algorithms": {"torch", "tensordict", "torchrl", "numpy"},
    "fleet.envs": {
        "numpy",
        "scipy",
        "fcl",
        "pydantic",
        "yaml",
        "pettingzoo",
        "gymnasium",
        "matplotlib",
        "mpl_toolkits",
        "trimesh",
    },
    "fleet": None,
}


@dataclass(frozen=True)
class Import:
    source: str  # the importing module, e.g. "fleet.envs.layout"
    target: str  # the imported module, e.g. "fleet.envs.geometry" or "numpy"
    line: int
    module_level: bool  # executed when the module is imported (not inside a function)
    named: bool = False  # ``from base import name``: ``base.name``, maybe not a module


def modules(root: Path, layers: dict[str, str]) -> dict[str, Path]:
    """Every module of the layers under ``root``: import name -> file."""
    out = {}
    for package, folder in layers.items():
        for path in sorted((root / folder).rglob("*.py")):
            parts = list(path.relative_to(root / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join([package, *parts])] = path
    return out


def _resolve(node: ast.ImportFrom, source: str, is_package: bool) -> str:
    if not node.level:
        return node.module or ""
    base = source.split(".") if is_package else source.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, node.module] if node.module else base)


def imports_of(source: str, path: Path) -> list[Import]:
    """The imports of one module, relative ones resolved; ``from pkg import mod`` names
    ``pkg.mod`` when that is a module of the tree (decided by :func:`violations`)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_package = path.name == "__init__.py"
    in_function: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            in_function.update(id(child) for child in ast.walk(node) if child is not node)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [(alias.name, False) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(node, source, is_package)
            targets = [(base, False), *((f"{base}.{a.name}", True) for a in node.names)]
        else:
            continue
        level = id(node) not in in_function
        out += [Import(source, t, node.lineno, level, named) for t, named in targets]
    return out


def layer_of(name: str, layers: dict[str, str]) -> str | None:
    """The layer a module belongs to: the longest layer name that prefixes it."""
    hits = [p for p in layers if name == p or name.startswith(p + ".")]
    return max(hits, key=len) if hits else None


def _graph(root: Path, layers: dict[str, str]) -> tuple[dict[str, Path], list[Import]]:
    mods = modules(root, layers)
    found = []
    for source, path in mods.items():
        for imp in imports_of(source, path):
            if not imp.named or imp.target in mods:
                found.append(imp)
    return mods, found


def violations(
    root: Path,
    layers: dict[str, str] = LAYERS,
    may_import: dict[str, set[str]] = MAY_IMPORT,
    third_party: dict[str, set[str] | None] = THIRD_PARTY,
) -> list[str]:
    """Every import that breaks a contract, one line each (``file:line: what``)."""
    mods, found = _graph(root, layers)
    out: dict[str, str] = {}  # file:line -> the most specific breach on that line
    for imp in sorted(found, key=lambda i: len(i.target)):
        layer = layer_of(imp.source, layers)
        where = f"{mods[imp.source].relative_to(root)}:{imp.line}"
        target_layer = layer_of(imp.target, layers)
        top = imp.target.split(".")[0]
        if target_layer is not None and target_layer not in may_import[layer]:
            out[where] = f"{where}: {layer} imports {imp.target} (layer {target_layer})"
        elif target_layer is None and top not in sys.stdlib_module_names and top != "fleet":
            allowed = third_party[layer]
            if allowed is not None and top not in allowed:
                out[where] = f"{where}: {layer} imports {top}, not among {sorted(allowed)}"
    cycles = module_cycles(mods, found)
    return list(out.values()) + [f"import cycle: {' -> '.join(c)}" for c in cycles]


def module_cycles(mods: dict[str, Path], found: list[Import]) -> list[list[str]]:
    """Cycles of module-level imports between modules of the tree (a package's ``__init__``
    importing its own modules is the package, not a cycle)."""
    edges: dict[str, set[str]] = {m: set() for m in mods}
    for imp in found:
        own_package = imp.source.startswith(imp.target + ".")  # a module importing its package
        if imp.module_level and imp.target in mods and imp.target != imp.source and not own_package:
            edges[imp.source].add(imp.target)
    cycles, state = [], dict.fromkeys(mods, 0)  # 0 new, 1 on the stack, 2 done

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(edges[node]):
            if state[nxt] == 1:
                cycles.append([*stack[stack.index(nxt) :], nxt])
            elif state[nxt] == 0:
                visit(nxt, [*stack, nxt])
        state[node] = 2

    for node in sorted(mods):
        if state[node] == 0:
            visit(node, [node])
    return cycles


def test_the_repository_keeps_its_layers():
    assert violations(ROOT) == []


def test_the_checker_sees_the_whole_tree():
    mods, found = _graph(ROOT, LAYERS)
    assert {"fleet.envs.inspection_env", "fleet.algorithms.dqn", "fleet.train"} <= set(mods)
    # a lazy import inside a function counts: render is imported by the env only in render()
    assert any(
        i.source == "fleet.envs.inspection_env"
        and i.target == "fleet.envs.render"
        and not i.module_level
        for i in found
    )


def _plant(tmp_path: Path, files: dict[str, str]) -> Path:
    tree = {
        "fleet/__init__.py": "",
        "fleet/settings.py": "",
        "envs/__init__.py": "",
        "envs/kinematics.py": "",
        "algorithms/__init__.py": "",
    }
    for name, text in {**tree, **files}.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    return tmp_path


@pytest.mark.parametrize(
    ("files", "expected"),
    [
        (
            {"envs/layout.py": "from fleet.train import Trainer\n"},
            "envs/layout.py:1: fleet.envs imports fleet.train (layer fleet)",
        ),
        (
            {"envs/layout.py": "def f():\n    from fleet import settings\n"},
            "envs/layout.py:2: fleet.envs imports fleet.settings (layer fleet)",
        ),
        (
            {"algorithms/dqn.py": "from ..envs import kinematics\n"},
            "algorithms/dqn.py:1: fleet.algorithms imports fleet.envs.kinematics "
            "(layer fleet.envs)",
        ),
        (
            {"algorithms/dqn.py": "import pydantic\n"},
            "algorithms/dqn.py:1: fleet.algorithms imports pydantic, not among",
        ),
        (
            {"envs/a.py": "from . import b\n", "envs/b.py": "from .a import x\n"},
            "import cycle: fleet.envs.a -> fleet.envs.b -> fleet.envs.a",
        ),
    ],
    ids=["upward", "upward-lazy", "sideways", "foreign-package", "cycle"],
)
def test_a_planted_import_breaks_a_contract(tmp_path, files, expected):
    found = violations(_plant(tmp_path, files))
    assert len(found) == 1 and found[0].startswith(expected), found


def test_the_allowed_imports_pass(tmp_path):
    root = _plant(
        tmp_path,
        {
            "fleet/train.py": "from fleet.envs import layout\nfrom fleet.algorithms import dqn\n",
            "envs/layout.py": "import numpy as np\nfrom . import geometry\n",
            "envs/geometry.py": "import fcl\n",
            "algorithms/dqn.py": "import torch\nfrom .qnet import QNet\n",
            "algorithms/qnet.py": "def f():\n    from . import dqn\n",  # lazy: no cycle
        },
    )
    assert violations(root) == []
