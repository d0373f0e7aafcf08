"""Import hygiene: the core never imports ROS; the onboard controller path is numpy only.

Two kinds of check: what a fresh interpreter loads (``sys.modules``), and the layering rules
read from the source with the AST, so a lazy import inside a function, or a module name in a
string handed to ``__import__``/``importlib``, is seen too: the core never names the ROS
layer, rclpy or ``*_msgs``; ``blimp_snn_ros.nodes`` never imports ``blimp_snn_ros.graph``;
nothing imports ``blimp_snn_ros.cli``; no ``_private`` name is imported from another
module; no import cycle among the project's modules.
"""

from __future__ import annotations

import ast
import pkgutil
import re
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest

import blimp_snn_core

FORBIDDEN_ROS = ("rclpy", "rcl_interfaces", "std_msgs", "sensor_msgs", "rosidl_runtime_py")


def loaded_after(code: str) -> set[str]:
    """Top-level module names loaded by ``code`` in a fresh interpreter."""
    probe = code + "\nimport sys\nprint(' '.join(sorted({m.split('.')[0] for m in sys.modules})))"
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True
    ).stdout
    return set(out.split())


def test_no_core_module_imports_ros():
    names = [m.name for m in pkgutil.walk_packages(blimp_snn_core.__path__, "blimp_snn_core.")]
    assert "blimp_snn_core.population.numba_backend" in names
    loaded = loaded_after("\n".join(f"import {n}" for n in names))
    assert loaded.isdisjoint(FORBIDDEN_ROS), loaded & set(FORBIDDEN_ROS)


def test_onboard_controller_path_loads_neither_ros_torch_nor_numba():
    code = (
        "import blimp_snn_core.controllers\n"
        "import blimp_snn_core.population\n"  # the dispatcher alone stays light too
    )
    loaded = loaded_after(code)
    assert "numpy" in loaded
    for heavy in ("torch", "numba", "evotorch", "rclpy", "ray"):
        assert heavy not in loaded, f"{heavy} imported by the controller path"


def test_the_onboard_nodes_load_no_mcap_torch_numba_or_matplotlib():
    """The controller, lidar and motor nodes loaded mcap, lz4 and zstandard through
    ``common`` (4.6 MB each on the Pi), and a pip install without mcap gave a controller
    that failed on import. Only the recorder needs them."""
    pytest.importorskip("rclpy")
    loaded = loaded_after("import blimp_snn_ros.nodes.controller, blimp_snn_ros.nodes.lidar, "
                          "blimp_snn_ros.nodes.motor")  # fmt: skip
    heavy = {"mcap", "mcap_ros2", "lz4", "zstandard", "torch", "numba", "evotorch", "ray",
             "matplotlib"} & loaded  # fmt: skip
    assert not heavy, heavy


# ---------------------------------------------------------------------------------------------
# Layering, read from the source (AST): what a module names, also lazily and in strings
# ---------------------------------------------------------------------------------------------

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("blimp_snn_core", "blimp_snn_ros")
ROS_NAMES = re.compile(
    r"^(blimp_snn_ros|rclpy|rcl_interfaces|rosidl\w*|rosgraph_msgs|\w+_msgs)(\.|$)"
)
"""What the core must never name: the ROS layer, rclpy and its kin, any ``*_msgs`` package."""
NODES, GRAPH, CLI = "blimp_snn_ros.nodes", "blimp_snn_ros.graph", "blimp_snn_ros.cli"
PENDING: set[str] = set()
# A known private import across modules waiting for its owner's fix goes here, as
# "importer -> module._name"; test_pending_exceptions_still_exist fails once the import is
# gone, so an exception cannot outlive its reason.
"""Known private imports across modules, each waiting for its owner's fix."""
IMPORTERS = {"__import__", "import_module", "find_spec", "import_string"}
"""Calls whose string argument is a module name (``importlib.import_module("rclpy")``)."""


@dataclass(frozen=True)
class Imported:
    """One module name a source file names, and where."""

    module: str
    """Absolute dotted name of the imported module (relative imports resolved)."""
    names: tuple[str, ...]
    """``from X import a, b``: a, b (empty for ``import X`` and for strings)."""
    line: int
    how: str
    """``import``, ``from`` or ``string``."""


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path, root: Path) -> list[Imported]:
    """Every import in ``path``, at any depth (functions too), and every module-name string
    passed to ``__import__`` / ``importlib.import_module`` / ``find_spec``."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    me = module_name(path, root)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out: list[Imported] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [Imported(a.name, (), node.lineno, "import") for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join([*base, *([node.module] if node.module else [])])
            else:
                mod = node.module or ""
            out.append(Imported(mod, tuple(a.name for a in node.names), node.lineno, "from"))
        elif isinstance(node, ast.Call):
            f = node.func
            name = getattr(f, "id", None) or getattr(f, "attr", "")
            if name in IMPORTERS and node.args and isinstance(node.args[0], ast.Constant) \
                    and isinstance(node.args[0].value, str):  # fmt: skip
                out.append(Imported(node.args[0].value, (), node.lineno, "string"))
    return out


def project_modules(root: Path) -> dict[str, Path]:
    return {module_name(p, root): p for pkg in PACKAGES for p in sorted((root / pkg).rglob("*.py"))}


def violations(root: Path) -> list[str]:
    """Every broken layering rule under ``root`` (a checkout, or a synthetic tree in a test)."""
    modules = project_modules(root)
    problems: list[str] = []
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for mod, path in modules.items():
        for imp in imports_of(path, root):
            where = f"{path.relative_to(root)}:{imp.line}"
            if mod.startswith("blimp_snn_core") and ROS_NAMES.match(imp.module):
                problems.append(f"{where}: the core names {imp.module} ({imp.how})")
            if mod.startswith(NODES) and imp.module.startswith(GRAPH):
                problems.append(f"{where}: a node imports the graph layer ({imp.module})")
            if imp.module == CLI or (imp.module == "blimp_snn_ros" and "cli" in imp.names):
                problems.append(f"{where}: imports blimp_snn_ros.cli (nothing may)")
            targets = [imp.module]
            if imp.how == "from":  # `from pkg import module` names a module too
                targets += [f"{imp.module}.{n}" for n in imp.names]
            for target in targets:
                if target in modules and target != mod:
                    graph[mod].add(target)
            if imp.how == "from" and imp.module in modules:
                for n in imp.names:
                    private = n.startswith("_") and not n.startswith("__")
                    known = f"{mod} -> {imp.module}.{n}" in PENDING
                    if private and f"{imp.module}.{n}" not in modules and not known:
                        problems.append(f"{where}: imports private {imp.module}.{n}")
    problems += [f"import cycle: {' -> '.join(c)}" for c in cycles(graph)]
    return problems


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle per strongly connected component of more than one module (or a self-loop).

    A package's ``__init__`` importing its own submodules is not a cycle of the layering
    (Python resolves it by design), so edges from a package to its own members are skipped.
    """
    edges = {m: {t for t in ts if not t.startswith(m + ".")} for m, ts in graph.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in edges[v]:
                out.append(sorted(comp) + [sorted(comp)[0]])

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_the_layering_rules_hold_in_the_source():
    assert violations(ROOT) == []


def test_pending_exceptions_still_exist():
    seen = {f"{m} -> {i.module}.{n}" for m, p in project_modules(ROOT).items()
            for i in imports_of(p, ROOT) for n in i.names}  # fmt: skip
    assert PENDING <= seen, f"fixed, remove from PENDING: {PENDING - seen}"


def test_the_only_module_that_assembles_both_layers_is_the_cli():
    cli = ROOT / "blimp_snn_ros" / "cli.py"
    named = {i.module.split(".")[0] for i in imports_of(cli, ROOT)}
    assert {"blimp_snn_core", "blimp_snn_ros"} <= named
    core_cli = [m for m in project_modules(ROOT) if m.startswith("blimp_snn_core") and "cli" in m]
    assert core_cli == [], "the core has no CLI module of its own: its pieces are add_*/run_*"


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in {"blimp_snn_core/__init__.py": "", "blimp_snn_ros/__init__.py": "",
                      "blimp_snn_ros/nodes/__init__.py": "", "blimp_snn_ros/graph/__init__.py": "",
                      **files}.items():  # fmt: skip
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(textwrap.dedent(text))
    return tmp_path


@pytest.mark.parametrize(
    ("files", "expected"),
    [
        ({"blimp_snn_core/a.py": "import rclpy\n"}, "the core names rclpy (import)"),
        ({"blimp_snn_core/a.py": "def f():\n    from sensor_msgs.msg import Range\n"},
         "the core names sensor_msgs.msg (from)"),
        ({"blimp_snn_core/a.py": "x = __import__('blimp_snn_ros.loop')\n"},
         "the core names blimp_snn_ros.loop (string)"),
        ({"blimp_snn_core/a.py": "import importlib\nimportlib.import_module('std_msgs.msg')\n"},
         "the core names std_msgs.msg (string)"),
        ({"blimp_snn_core/a.py": "from blimp_snn_ros import common\n"},
         "the core names blimp_snn_ros (from)"),
        ({"blimp_snn_ros/graph/g.py": "", "blimp_snn_ros/nodes/n.py":
          "from blimp_snn_ros.graph.g import x\n"}, "a node imports the graph layer"),
        ({"blimp_snn_core/a.py": "_hidden = 1\n", "blimp_snn_core/b.py":
          "from blimp_snn_core.a import _hidden\n"}, "imports private blimp_snn_core.a._hidden"),
        ({"blimp_snn_core/a.py": "from . import b\n", "blimp_snn_core/b.py":
          "import blimp_snn_core.a\n"}, "import cycle: blimp_snn_core.a -> blimp_snn_core.b"),
        ({"blimp_snn_ros/cli.py": "", "blimp_snn_ros/x.py": "from blimp_snn_ros.cli import main\n"},
         "imports blimp_snn_ros.cli"),
    ],
    ids=["ros", "lazy-msgs", "dunder-import", "importlib", "ros-layer", "node-graph", "private",
         "cycle", "cli"],
)
def test_a_planted_violation_is_caught(tmp_path, files, expected):
    problems = violations(_tree(tmp_path, files))
    assert any(expected in p for p in problems), problems


def test_a_clean_synthetic_tree_passes(tmp_path):
    files = {
        "blimp_snn_core/a.py": "import numpy\n_x = 1\n",
        "blimp_snn_core/b.py": "from blimp_snn_core.a import numpy\nfrom . import a\n",
        "blimp_snn_ros/nodes/n.py": "import rclpy\nfrom blimp_snn_core import b\n",
        "blimp_snn_ros/graph/g.py": "from blimp_snn_ros.nodes import n\n",
        "blimp_snn_ros/cli.py": "from blimp_snn_core import a\nfrom blimp_snn_ros.graph import g\n",
    }
    assert violations(_tree(tmp_path, files)) == []
