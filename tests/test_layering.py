"""The house stays layered: the import graph, built from the source (function-local imports
counted), has no circle, the library never imports ``baselines``, every arrow in ``baselines``
points down its layers, and the pure core imports alone.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Lower index = lower floor; a module may import its own floor or any floor below.
BASELINES_LAYERS = (
    ("baselines.seeds", "baselines.distributed"),
    ("baselines.policies",),
    ("baselines.evaluation",),
    ("baselines.training",),
    ("baselines.cli",),
)


def _modules(root: Path) -> dict[str, Path]:
    mods = {}
    for pkg in ("voroflock_env", "baselines"):
        for path in (root / pkg).rglob("*.py"):
            name = ".".join(path.relative_to(root).with_suffix("").parts)
            mods[name.removesuffix(".__init__")] = path
    return mods


def _targets(mods: dict[str, Path], current: str, node) -> set[str]:
    """The project modules an import node of ``current`` names (resolved to known modules)."""
    is_pkg = mods[current].name == "__init__.py"
    package = current if is_pkg else current.rpartition(".")[0]
    if isinstance(node, ast.ImportFrom):
        if node.level:
            base = package.split(".")[: len(package.split(".")) - node.level + 1]
            stem = ".".join(base + ([node.module] if node.module else []))
        else:
            stem = node.module or ""
        names = [stem] + [f"{stem}.{a.name}" for a in node.names]
    else:
        names = [a.name for a in node.names]
    out = set()
    for name in names:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        # a package's __init__ re-exporting its own submodules is not an arrow out of it
        if name and name != current and not (is_pkg and name.startswith(current + ".")):
            out.add(name)
    return out


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """module -> the project modules it imports anywhere in its source (function bodies too)."""
    mods = _modules(root)
    graph = {m: set() for m in mods}
    for name, path in mods.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                graph[name] |= _targets(mods, name, node)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str]:
    """One import circle as a path ``[a, b, ..., a]``, or ``[]``."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(v):
        state[v] = 1
        stack.append(v)
        for w in sorted(graph[v]):
            if state.get(w) == 1:
                return stack[stack.index(w):] + [w]
            if w not in state:
                found = visit(w)
                if found:
                    return found
        stack.pop()
        state[v] = 2
        return []

    for v in sorted(graph):
        if v not in state:
            found = visit(v)
            if found:
                return found
    return []


def layer_of(module: str) -> int | None:
    for k, prefixes in enumerate(BASELINES_LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return k
    return None


def upward_arrows(graph) -> list[str]:
    bad = []
    for a, targets in graph.items():
        for b in targets:
            if a.startswith("voroflock_env") and b.startswith("baselines"):
                bad.append(f"{a} -> {b}")
            la, lb = layer_of(a), layer_of(b)
            if la is not None and lb is not None and lb > la:
                bad.append(f"{a} -> {b}")
            if a.startswith("baselines") and la is None:
                bad.append(f"{a}: in no layer of BASELINES_LAYERS")
    return sorted(set(bad))


def test_no_import_circle():
    cycle = find_cycle(import_graph())
    assert not cycle, "import circle: " + " -> ".join(cycle)


def test_every_arrow_points_down():
    assert upward_arrows(import_graph()) == []


def test_checker_sees_circles_and_upward_arrows(tmp_path):
    """The checks themselves: a function-local import that closes a circle, and one from the
    library up into baselines, are both caught."""
    for pkg in ("voroflock_env", "baselines", "baselines/policies"):
        (tmp_path / pkg).mkdir(parents=True)
        (tmp_path / pkg / "__init__.py").write_text("")
    (tmp_path / "voroflock_env" / "core.py").write_text("def f():\n    from baselines.policies import x\n")
    (tmp_path / "baselines" / "policies" / "a.py").write_text("from .b import y\n")
    (tmp_path / "baselines" / "policies" / "b.py").write_text("def g():\n    from . import a\n")
    (tmp_path / "baselines" / "seeds.py").write_text("from baselines.policies.a import z\n")
    graph = import_graph(tmp_path)
    assert find_cycle(graph)[0] in ("baselines.policies.a", "baselines.policies.b")
    bad = upward_arrows(graph)
    assert "voroflock_env.core -> baselines.policies" in bad
    assert "baselines.seeds -> baselines.policies.a" in bad


@pytest.mark.parametrize("module", ["voroflock_env.geometry", "voroflock_env.navigation", "voroflock_env.controller",
                                    "voroflock_env.metrics", "voroflock_env.actions"])
def test_pure_core_imports_alone(module):
    code = (f"import sys, {module}\n"
            "heavy = [m for m in ('pettingzoo', 'gymnasium', 'pymunk', 'matplotlib', 'yaml', 'torch', 'baselines')\n"
            "         if m in sys.modules]\n"
            "print(','.join(heavy))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "", f"{module} imports {r.stdout.strip()}"
