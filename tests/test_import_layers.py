"""The packages import each other one way only. Every import of every module under core/,
blender_ops/ and guidedmotion_addon/ is read with ast (imports inside functions too: they hide a
loop from Python, not from this test), and the module graph and the package graph must have no
cycle. Loops hidden in function-level imports were how core.models came to need core.diffusion
and the add-on's generation -> panels -> library -> generation."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOP = ("core", "blender_ops", "guidedmotion_addon")


def _modules() -> dict[str, tuple[Path, bool]]:
    """{dotted name: (file, is a package)} for every .py under the three top-level packages."""
    out = {}
    for top in TOP:
        for path in sorted((ROOT / top).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            is_pkg = parts[-1] == "__init__"
            out[".".join(parts[:-1] if is_pkg else parts)] = (path, is_pkg)
    return out


MODULES = _modules()


def _known(name: str) -> str | None:
    """The deepest module of ours that `name` (a dotted import target) lies in; None for others."""
    parts = name.split(".")
    while parts and ".".join(parts) not in MODULES:
        parts.pop()
    return ".".join(parts) if parts else None


def imports_of(module: str) -> set[str]:
    """The modules of ours that `module` imports, anywhere in its body."""
    path, is_pkg = MODULES[module]
    here = module.split(".") if is_pkg else module.split(".")[:-1]
    targets = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            targets.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(here[: len(here) - node.level + 1] + [node.module or ""]).strip(".") if node.level \
                else node.module
            subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in MODULES]
            targets.update(subs)
            if len(subs) < len(node.names):  # a name defined in `base` itself
                targets.add(base)
    return {k for k in map(_known, targets) if k is not None and k != module}


def package_of(module: str) -> str:
    """A layer: each subpackage of core (core.models, core.train, ...) and each of core's own
    modules (core.pipeline, core.worker, ...); blender_ops and guidedmotion_addon whole."""
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "core" else parts[0]


GRAPH = {m: imports_of(m) for m in MODULES}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of `graph` as [a, b, ..., a], or None."""
    state: dict[str, int] = {}   # 1 on the path, 2 done
    path: list[str] = []

    def visit(v):
        state[v] = 1
        path.append(v)
        for w in sorted(graph.get(v, ())):
            if state.get(w) == 1:
                return path[path.index(w):] + [w]
            if w not in state and (found := visit(w)):
                return found
        path.pop()
        state[v] = 2
        return None

    for v in sorted(graph):
        if v not in state and (found := visit(v)):
            return found
    return None


def _package_graph() -> tuple[dict[str, set[str]], dict[tuple[str, str], list[tuple[str, str]]]]:
    graph: dict[str, set[str]] = {}
    why: dict[tuple[str, str], list[tuple[str, str]]] = {}
    for m, targets in GRAPH.items():
        for t in targets:
            a, b = package_of(m), package_of(t)
            if a != b:
                graph.setdefault(a, set()).add(b)
                why.setdefault((a, b), []).append((m, t))
    return graph, why


def test_the_import_reader_sees_nested_and_relative_imports():
    # core.eval.probes imports core.models.io inside a function, core.train.diffusion relatively
    assert "core.models.io" in GRAPH["core.eval.probes"]
    assert {"core.train.losses", "core.models.io", "core.train.loop"} <= GRAPH["core.train.diffusion"]
    assert "guidedmotion_addon.wording" in GRAPH["guidedmotion_addon.panels"]
    assert len(MODULES) > 100 and package_of("core.models.io") == "core.models"
    assert package_of("core.pipeline") == "core.pipeline" and package_of("guidedmotion_addon.panels") == "guidedmotion_addon"


def test_no_module_imports_itself_through_others():
    loop = _cycle(GRAPH)
    assert loop is None, "import loop between modules: " + " -> ".join(loop)


def test_packages_point_one_way():
    graph, why = _package_graph()
    loop = _cycle(graph)
    assert loop is None, "import loop between packages: " + " -> ".join(loop) + "; through " + "; ".join(
        f"{m} imports {t}" for a, b in zip(loop, loop[1:]) for m, t in why[(a, b)])


def test_layer_rules():
    def imported(frm: str, to: str) -> list[tuple[str, str]]:
        return sorted((m, t) for m, ts in GRAPH.items() for t in ts
                      if (m == frm or m.startswith(frm + ".")) and (t == to or t.startswith(to + ".")))

    # The model (what generation loads) needs neither sampling, training nor evaluation.
    for upper in ("core.diffusion", "core.pipeline", "core.train", "core.eval"):
        assert not imported("core.models", upper), imported("core.models", upper)
    # Sampling is below the pipeline; tools that drive the pipeline (calibrate) live in core.eval.
    assert not imported("core.diffusion", "core.pipeline"), imported("core.diffusion", "core.pipeline")
    # Evaluation reads trained VAEs through core.models.io; only the evaluator's own training
    # runs through core.train (its loop and checkpoints).
    assert {m for m, _ in imported("core.eval", "core.train")} <= {"core.eval.train_evaluator"}
    assert not imported("core.train", "core.eval")
    for low, high in (("core", "blender_ops"), ("core", "guidedmotion_addon"), ("blender_ops", "guidedmotion_addon")):
        assert not imported(low, high), imported(low, high)


def test_moved_names_still_import_from_their_old_place():
    from core.models import io
    from core.train import vae

    assert vae.load_trained_vae is io.load_trained_vae and vae.load_normalization is io.load_normalization
