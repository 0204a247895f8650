"""The house's three one-way layers, read from the source's own imports.

- ``fleet.algorithms`` (the learners) imports the standard library, torch, tensordict, torchrl
  and numpy, and nothing else of fleet;
- ``fleet.envs`` (the plant, its scenario schema and its plugin protocol) imports the standard
  library and its simulation stack (numpy, scipy, fcl, pydantic, yaml, pettingzoo, gymnasium,
  matplotlib for drawing, trimesh for mesh files), and nothing else of fleet;
- ``fleet`` (training, evaluation, compare, runs, the CLI) sits on both.

Inside ``fleet``, the faces are sub-packages (``fleet.cli``, ``fleet.view``, ``fleet.field``).
``fleet.field`` (flight plans, missions, deconfliction, the callable policy, ONNX) is reached
only through the CLI's ``field`` command and ``fleet.load_policy`` (``fleet/__init__.py``), and
imports no other face: :data:`FACE_IMPORTERS` and :func:`face_breaches`.

The checker reads every import with :mod:`ast`: ``import`` statements anywhere (inside
functions and under ``TYPE_CHECKING`` too: a lazy import is still a dependency) and calls of
``__import__`` and ``importlib.import_module`` with a constant name, so a contract breaks the
moment a line is written, not when it first runs. It fails on any import cycle between modules
over all those edges (a cycle held open by an import inside a function is still a cycle). The
planted tests show that it does fail: an upward import, a sideways import between the two lower
layers, a foreign package, and cycles through module-level, lazy, ``TYPE_CHECKING``,
``__import__`` and ``importlib.import_module`` imports, each in a throwaway tree.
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


#: a face sub-package of ``fleet`` -> the modules outside it that may import it
FACE_IMPORTERS = {"fleet.field": {"fleet", "fleet.cli.field"}}
#: the faces of ``fleet``: a face imports no other face
FACES = ("fleet.cli", "fleet.view", "fleet.field")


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


def _package_of(source: str, is_package: bool) -> list[str]:
    return source.split(".") if is_package else source.split(".")[:-1]


def _relative(name: str, level: int, package: list[str]) -> str:
    """``name`` imported ``level`` dots up from the package ``package`` (level 0: absolute)."""
    if not level:
        return name
    base = package[: len(package) - (level - 1)]
    return ".".join([*base, name] if name else base)


def _resolve(node: ast.ImportFrom, source: str, is_package: bool) -> str:
    return _relative(node.module or "", node.level, _package_of(source, is_package))


def _constant_str(node: ast.expr | None) -> str | None:
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None


def _argument(call: ast.Call, position: int, keyword: str) -> ast.expr | None:
    if len(call.args) > position:
        return call.args[position]
    return next((k.value for k in call.keywords if k.arg == keyword), None)


def _importers(tree: ast.Module) -> tuple[set[str], set[str]]:
    """The names the module binds to :mod:`importlib` and to :func:`importlib.import_module`
    (``import importlib as il``, ``from importlib import import_module as im``)."""
    modules_, functions = {"importlib"}, {"import_module"}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules_ |= {a.asname or a.name for a in node.names if a.name == "importlib"}
        elif isinstance(node, ast.ImportFrom) and node.module == "importlib" and not node.level:
            functions |= {a.asname or a.name for a in node.names if a.name == "import_module"}
    return modules_, functions


def _dynamic_targets(
    call: ast.Call, source: str, is_package: bool, importers: tuple[set[str], set[str]]
) -> list[tuple[str, bool]]:
    """What a call ``__import__("a.b", ..., fromlist, level)`` or
    ``importlib.import_module("a.b" or ".b", package)`` imports, when its name is a constant
    string; ``[]`` for any other call."""
    func, (importlib_names, import_module_names) = call.func, importers
    package = _package_of(source, is_package)
    dunder = (isinstance(func, ast.Name) and func.id == "__import__") or (
        isinstance(func, ast.Attribute)
        and func.attr == "__import__"
        and isinstance(func.value, ast.Name)
        and func.value.id == "builtins"
    )
    import_module = (isinstance(func, ast.Name) and func.id in import_module_names) or (
        isinstance(func, ast.Attribute)
        and func.attr == "import_module"
        and isinstance(func.value, ast.Name)
        and func.value.id in importlib_names
    )
    name = _constant_str(_argument(call, 0, "name"))
    if name is None or not (dunder or import_module):
        return []
    if import_module:
        level = len(name) - len(name.lstrip("."))
        anchor = _argument(call, 1, "package")
        if level and _constant_str(anchor) is not None:
            package = str(_constant_str(anchor)).split(".")
        return [(_relative(name[level:], level, package), False)]
    level_node = _argument(call, 4, "level")
    level = level_node.value if isinstance(level_node, ast.Constant) else 0
    base = _relative(name, level if isinstance(level, int) else 0, package)
    fromlist = _argument(call, 3, "fromlist")
    names = fromlist.elts if isinstance(fromlist, ast.List | ast.Tuple) else []
    named = [(f"{base}.{n}", True) for n in map(_constant_str, names) if n is not None]
    return [(base, False), *named]


def imports_of(source: str, path: Path) -> list[Import]:
    """The imports of one module, relative ones resolved: ``import`` statements anywhere (inside
    functions and under ``TYPE_CHECKING`` too) and calls of ``__import__`` or
    ``importlib.import_module`` with a constant name. ``from pkg import mod`` names ``pkg.mod``
    when that is a module of the tree (decided by :func:`violations`)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_package = path.name == "__init__.py"
    importers = _importers(tree)
    in_function: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
            in_function.update(id(child) for child in ast.walk(node) if child is not node)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [(alias.name, False) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(node, source, is_package)
            targets = [(base, False), *((f"{base}.{a.name}", True) for a in node.names)]
        elif isinstance(node, ast.Call):
            targets = _dynamic_targets(node, source, is_package, importers)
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


def breaches(
    root: Path,
    layers: dict[str, str] = LAYERS,
    may_import: dict[str, set[str]] = MAY_IMPORT,
    third_party: dict[str, set[str] | None] = THIRD_PARTY,
) -> list[tuple[str, str]]:
    """Every import that breaks a contract and every import cycle, as (layer, one line): the
    layer of the importing module (of a cycle: of its first module)."""
    mods, found = _graph(root, layers)
    out: dict[str, tuple[str, str]] = {}  # file:line -> the most specific breach on that line
    for imp in sorted(found, key=lambda i: len(i.target)):
        layer = layer_of(imp.source, layers)
        where = f"{mods[imp.source].relative_to(root)}:{imp.line}"
        target_layer = layer_of(imp.target, layers)
        top = imp.target.split(".")[0]
        if target_layer is not None and target_layer not in may_import[layer]:
            out[where] = (layer, f"{where}: {layer} imports {imp.target} (layer {target_layer})")
        elif target_layer is None and top not in sys.stdlib_module_names and top != "fleet":
            allowed = third_party[layer]
            if allowed is not None and top not in allowed:
                out[where] = (layer, f"{where}: {layer} imports {top}, not among {sorted(allowed)}")
    cycles = [
        (layer_of(c[0], layers), f"import cycle: {' -> '.join(c)}")
        for c in import_cycles(mods, found)
    ]
    return list(out.values()) + cycles


def violations(
    root: Path,
    layers: dict[str, str] = LAYERS,
    may_import: dict[str, set[str]] = MAY_IMPORT,
    third_party: dict[str, set[str] | None] = THIRD_PARTY,
    layer: str | None = None,
) -> list[str]:
    """Every breach (see :func:`breaches`), one line each (``file:line: what``); only those of
    ``layer`` when it is given."""
    found = breaches(root, layers, may_import, third_party)
    return [text for at, text in found if layer is None or at == layer]


def import_edges(mods: dict[str, Path], found: list[Import]) -> dict[str, set[str]]:
    """Module -> the modules of the tree it imports, by any import :func:`imports_of` sees
    (lazy ones included). A module importing a package above it is not an edge: the package
    is being imported already (its ``__init__`` importing its own modules is the package)."""
    edges: dict[str, set[str]] = {m: set() for m in mods}
    for imp in found:
        own_package = imp.source.startswith(imp.target + ".")  # a module importing its package
        if imp.target in mods and imp.target != imp.source and not own_package:
            edges[imp.source].add(imp.target)
    return edges


def import_cycles(mods: dict[str, Path], found: list[Import]) -> list[list[str]]:
    """Cycles of imports between modules of the tree, each closed (first == last), one per
    edge that closes one in a depth-first walk: a tree without cycles gives ``[]``."""
    edges = import_edges(mods, found)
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


def _in(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def face_breaches(root: Path, layers: dict[str, str] = LAYERS) -> list[str]:
    """Imports of a face (:data:`FACE_IMPORTERS`) from outside its importers, and imports of
    one face by another (:data:`FACES`), one line each (``file:line: what``)."""
    mods, found = _graph(root, layers)
    out = []
    for imp in found:
        where = f"{mods[imp.source].relative_to(root)}:{imp.line}"
        for face, importers in FACE_IMPORTERS.items():
            if _in(imp.target, face) and not _in(imp.source, face) and imp.source not in importers:
                out.append(f"{where}: {imp.source} imports {imp.target} (face {face})")
        for face in FACES:
            other = next((f for f in FACES if f != face and _in(imp.target, f)), None)
            if _in(imp.source, face) and other is not None and face != "fleet.cli":
                out.append(f"{where}: {imp.source} imports {imp.target} (face {other})")
    return sorted(set(out))


@pytest.mark.slow
def test_the_field_face_is_reached_only_through_its_command_and_load_policy():
    mods, _ = _graph(ROOT, LAYERS)
    moved = {"flightplan", "mission", "deploy", "onnx_export"}
    assert {f"fleet.field.{m}" for m in moved} <= set(mods)
    assert not {f"fleet.{m}" for m in moved} & set(mods)  # the old places are gone
    assert face_breaches(ROOT) == []


@pytest.mark.parametrize(
    ("files", "expected"),
    [
        (
            {"fleet/train.py": "from fleet.field.flightplan import fly_plant\n"},
            "fleet/train.py:1: fleet.train imports fleet.field.flightplan (face fleet.field)",
        ),
        (
            {"fleet/field/__init__.py": "", "fleet/field/mission.py": "import fleet.view\n"},
            "fleet/field/mission.py:1: fleet.field.mission imports fleet.view (face fleet.view)",
        ),
    ],
    ids=["into-the-face", "face-to-face"],
)
def test_a_planted_face_import_is_found(tmp_path, files, expected):
    root = _plant(tmp_path, {"fleet/view/__init__.py": "", **files})
    assert face_breaches(root) == [expected]


@pytest.mark.slow
@pytest.mark.parametrize("layer", list(LAYERS))
def test_the_repository_keeps_its_layers(layer):
    assert violations(ROOT, layer=layer) == []


@pytest.mark.slow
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
    # the schema is the bottom of the scenario: it imports nothing of the plant, only the
    # geo-reference's model, which imports nothing of fleet at all
    edges = import_edges(mods, found)
    assert {e for e in edges["fleet.envs.schema"] if e.startswith("fleet.")} <= {"fleet.envs.geo"}
    assert not {e for e in edges["fleet.envs.geo"] if e.startswith("fleet.")}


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
            {"envs/layout.py": "import importlib\nimportlib.import_module('fleet.settings')\n"},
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
        (
            {"envs/a.py": "from . import b\n", "envs/b.py": "def f():\n    from . import a\n"},
            "import cycle: fleet.envs.a -> fleet.envs.b -> fleet.envs.a",
        ),
        (
            {
                "envs/a.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                "    from .b import B\n",
                "envs/b.py": "from .a import A\n",
            },
            "import cycle: fleet.envs.a -> fleet.envs.b -> fleet.envs.a",
        ),
        (
            {
                "fleet/cli.py": "def main():\n    __import__('fleet.cli_runs')\n",
                "fleet/cli_runs.py": "from fleet.cli import main\n",
            },
            "import cycle: fleet.cli -> fleet.cli_runs -> fleet.cli",
        ),
        (
            {
                "fleet/cli.py": "from fleet import cli_runs\n",
                "fleet/cli_runs.py": "def f():\n    return __import__('fleet', fromlist=['cli'])\n",
            },
            "import cycle: fleet.cli -> fleet.cli_runs -> fleet.cli",
        ),
        (
            {
                "fleet/cli.py": "import importlib\n"
                "def main():\n    importlib.import_module('.cli_runs', __package__)\n",
                "fleet/cli_runs.py": "from .cli import main\n",
            },
            "import cycle: fleet.cli -> fleet.cli_runs -> fleet.cli",
        ),
        (
            {
                "fleet/cli.py": "from importlib import import_module as load\n"
                "def main():\n    load('fleet.cli_runs')\n",
                "fleet/cli_runs.py": "import fleet.cli\n",
            },
            "import cycle: fleet.cli -> fleet.cli_runs -> fleet.cli",
        ),
    ],
    ids=[
        "upward",
        "upward-lazy",
        "upward-import_module",
        "sideways",
        "foreign-package",
        "cycle",
        "lazy-cycle",
        "type-checking-cycle",
        "__import__-cycle",
        "__import__-fromlist-cycle",
        "import_module-relative-cycle",
        "import_module-alias-cycle",
    ],
)
def test_a_planted_import_breaks_a_contract(tmp_path, files, expected):
    found = violations(_plant(tmp_path, files))
    assert len(found) == 1 and found[0].startswith(expected), found


def test_a_cycle_is_found_in_its_own_layer_only(tmp_path):
    root = _plant(
        tmp_path,
        {"fleet/a.py": "import fleet.b\n", "fleet/b.py": "def f():\n    import fleet.a\n"},
    )
    assert violations(root, layer="fleet.envs") == violations(root, layer="fleet.algorithms") == []
    assert violations(root, layer="fleet") == ["import cycle: fleet.a -> fleet.b -> fleet.a"]


def test_the_allowed_imports_pass(tmp_path):
    root = _plant(
        tmp_path,
        {
            "fleet/train.py": "from fleet.envs import layout\nfrom fleet.algorithms import dqn\n",
            "fleet/plugins.py": "import importlib\n"
            "def load(name):\n    return importlib.import_module(name)\n",  # not a constant
            "envs/__init__.py": "from .layout import Layout\n",  # a package's own modules
            "envs/layout.py": "import numpy as np\nfrom . import geometry\n",
            "envs/geometry.py": "import fcl\ndef f():\n    import trimesh\n",
            "algorithms/dqn.py": "import torch\nfrom .qnet import QNet\n",
            "algorithms/qnet.py": "def f():\n    from . import mixers\n",  # lazy, downwards
            "algorithms/mixers.py": "import torch\n",
        },
    )
    assert violations(root) == []
