"""blender_ops' import graph: no cycles, the two backends apart (both import the shared base, not
each other), and nothing a stock Blender lacks (torch) on the worker client's import path."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "blender_ops"


def _imports(path: Path) -> set[str]:
    """The blender_ops modules a file imports, at any depth (module level or inside functions)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level == 1:  # from .x import y / from . import x
                base = node.module
                names = [base] if base else [a.name for a in node.names]
            elif node.level == 0 and (node.module or "").startswith("blender_ops"):
                rest = node.module.split(".", 1)
                names = [rest[1]] if len(rest) > 1 else [a.name for a in node.names]
            else:
                continue
            found.update(n.split(".")[0] for n in names if n)
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("blender_ops."):
                    found.add(alias.name.split(".")[1])
    modules = {p.stem for p in PACKAGE.glob("*.py")}
    return {m for m in found if m in modules} - {path.stem}


def _graph() -> dict[str, set[str]]:
    return {p.stem: _imports(p) for p in sorted(PACKAGE.glob("*.py")) if p.stem != "__init__"}


def test_the_import_graph_reads_real_imports():
    graph = _graph()
    assert "backend_base" in graph["backend"] and "backend_base" in graph["worker_client"]
    assert "errors" in graph["backend_base"]


def test_backends_do_not_import_each_other():
    graph = _graph()
    assert "backend" not in graph["worker_client"], "worker_client must use backend_base, not backend"
    assert not graph["backend_base"] & {"backend", "worker_client"}


def test_no_import_cycles_in_blender_ops():
    graph = _graph()
    cycles = []

    def visit(node, path):
        for nxt in sorted(graph.get(node, ())):
            if nxt in path:
                cycles.append(path[path.index(nxt):] + [nxt])
            elif len(path) < len(graph):
                visit(nxt, path + [nxt])

    for start in graph:
        visit(start, [start])
    assert not cycles, f"import cycles: {cycles[:3]}"


@pytest.mark.parametrize("module", ["blender_ops.worker_client", "blender_ops.backend_base"])
def test_the_worker_client_path_imports_neither_torch_nor_the_other_backend(module):
    """What a stock Blender (no torch) imports to reach the worker."""
    code = (f"import sys, {module}; "
            "print(sorted(m for m in ('torch', 'bpy', 'blender_ops.backend') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
