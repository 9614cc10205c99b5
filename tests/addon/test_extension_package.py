"""The extension zip: built and validated with Blender's builder, installed with
bpy.ops.extensions.package_install_files into a throw-away user folder, enabled, disabled, enabled;
inside Blender nothing of ours is a top-level module and sys.path is left alone (no policy warning),
and the worker serves the zip's own core and default model."""
from __future__ import annotations

import ast
import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path, PurePosixPath

import pytest

pytest.importorskip("bpy")
pytestmark = pytest.mark.bpy
ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))
import build_extension  # noqa: E402

OURS = ("core", "blender_ops")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    return build_extension.build(tmp_path_factory.mktemp("dist"))


def test_manifest_fields():
    m = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert (m["schema_version"], m["id"], m["type"], m["blender_version_min"]) == ("1.0.0", "guidedmotion", "add-on", "4.2.0")
    assert m["license"] == ["SPDX:GPL-3.0-or-later"] and m["tags"] == ["Animation"]
    assert "files" in m["permissions"]


def test_zip_holds_the_addon_its_packages_and_the_default_model(built):
    with zipfile.ZipFile(built) as z:
        names = set(z.namelist())
        model_licence = z.read("models/default/LICENSE")
    assert built.name == "guidedmotion-0.1.0.zip"
    assert {"blender_manifest.toml", "__init__.py", "panels.py", "LICENSE", "core/__init__.py", "core/worker.py",
            "core/pipeline.py", "blender_ops/__init__.py", "blender_ops/worker_client.py"} <= names
    model = {f"models/default/{p.name}" for p in (ROOT / "models" / "default").iterdir()
             if p.is_file() and not p.name.startswith(".")}
    assert {"models/default/LICENSE", "models/default/config.json"} <= model <= names
    assert model_licence == (ROOT / "models" / "default" / "LICENSE").read_bytes()
    assert not [n for n in names if n.startswith(("vendor/", "tests/", "core/train/", "core/eval/", "core/data/"))
                or "__pycache__" in n or n.endswith(".pyc")]
    assert "blender_ops/batch.py" not in names and "vendor_path.py" not in names
    assert built.stat().st_size <= build_extension.MAX_ZIP_BYTES == 100_000_000


def test_validate_rejects_a_broken_manifest(tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "__init__.py").write_text("def register(): pass\ndef unregister(): pass\n")
    (bad / "blender_manifest.toml").write_text('schema_version = "1.0.0"\nid = "bad id"\n')
    proc = subprocess.run([sys.executable, str(build_extension.find_builder()), "validate", str(bad)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0 and "id" in (proc.stdout + proc.stderr)


def _absolute_imports_of_ours(source: str, name: str) -> list[str]:
    found = []
    for node in ast.walk(ast.parse(source, name)):
        if isinstance(node, ast.Import):
            found += [f"{name}:{node.lineno} import {a.name}" for a in node.names if a.name.split(".")[0] in OURS]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").split(".")[0] in OURS:
            found.append(f"{name}:{node.lineno} from {node.module}")
    return found


def _imports_by_line(source: str, package: tuple[str, ...]) -> dict[int, tuple[str, tuple[str, ...]]]:
    """{line: (the module as a path below the extension root / the checkout, the names)} of every
    import-from of ours; relative ones resolved from `package`."""
    out = {}
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else ()
            module = ".".join(base + tuple((node.module or "").split(".")) if node.module else base)
            if module.split(".")[0] in OURS:
                out[node.lineno] = (module, tuple(a.name for a in node.names))
    return out


def test_no_absolute_import_of_core_or_blender_ops_ships(built):
    """What the zip holds, read back: every import of ours is relative (module level and in functions),
    at the line of the checkout's absolute one and naming the same module."""
    found, rewritten = [], 0
    with zipfile.ZipFile(built) as z:
        for name in sorted(n for n in z.namelist() if n.endswith(".py")):
            source = z.read(name).decode("utf-8")
            found += _absolute_imports_of_ours(source, name)
            rel = PurePosixPath(name)
            checkout = ROOT / (name if rel.parts[0] in OURS else f"guidedmotion_addon/{name}")
            before = _imports_by_line(checkout.read_text(), tuple(rel.parent.parts))
            assert _imports_by_line(source, tuple(rel.parent.parts)) == before, name
            rewritten += len(_absolute_imports_of_ours(checkout.read_text(), name))
    assert found == []
    assert rewritten >= 40  # the add-on, blender_ops and core import each other absolutely in the checkout


@pytest.mark.parametrize("rel, line, want", [
    ("generation.py", "from core.lambda_args import action_lambda", "from .core.lambda_args import action_lambda"),
    ("blender_ops/retarget.py", "def f():\n    from core.motion import bvh as b  # why",
     "def f():\n    from ..core.motion import bvh as b  # why"),
    ("blender_ops/backend.py", "from blender_ops.errors import (A,\n    B)", "from .errors import (A,\n    B)"),
    ("core/worker.py", "from core.lambda_args import action_dicts", "from .lambda_args import action_dicts"),
    ("core/models/gat.py", "from core.graph.types import EDGE_INDEX", "from ..graph.types import EDGE_INDEX"),
    ("core/motion/__init__.py", "from core import cancel", "from .. import cancel"),
    ("session.py", "from blender_ops import backend", "from .blender_ops import backend"),
    ("session.py", "from corel import x\nfrom .errors import y", "from corel import x\nfrom .errors import y"),
])
def test_rewrite_imports_makes_ours_relative(rel, line, want):
    assert build_extension.rewrite_imports(line + "\n", PurePosixPath(rel)) == want + "\n"


def test_rewrite_refuses_a_plain_import_it_cannot_make_relative():
    with pytest.raises(SystemExit, match=r"x\.py:2: `import core\.motion\.bvh`.*`from core\.motion import bvh`"):
        build_extension.rewrite_imports("import os\nimport core.motion.bvh\n", PurePosixPath("x.py"))


def test_the_build_check_finds_what_would_draw_a_policy_warning(tmp_path):
    pkg = build_extension.stage(tmp_path)
    assert build_extension.check_staged(pkg) == []
    (pkg / "blender_ops" / "planted.py").write_text(
        "import importlib, sys\n"
        "from core.cancel import GenerationCancelled\n"
        "import blender_ops.errors\n"
        "def f():\n"
        "    importlib.import_module('core.worker')\n"
        "    sys.path.insert(0, 'vendor')\n"
        "    from .not_shipped import x\n")
    (pkg / "core" / "planted.py").write_text("from ..blender_ops import errors\n")
    (pkg / "json.py").write_text("")
    problems = "\n".join(build_extension.check_staged(pkg))
    for want in ("blender_ops/planted.py:2: absolute `from core.cancel import`",
                 "blender_ops/planted.py:3: absolute `import blender_ops.errors`",
                 "blender_ops/planted.py:5: imports 'core.worker' by name",
                 "blender_ops/planted.py:6: changes sys.path",
                 "blender_ops/planted.py:7: `.not_shipped` is not in the zip",
                 "core/planted.py:1: core imports from outside core",
                 "json.py: shadows the standard library's json"):
        assert want in problems, problems


INSTALL = r"""
import importlib, json, os, sys, bpy, addon_utils
zip_path, worker_python = sys.argv[-2], sys.argv[-1]
path_before = list(sys.path)
assert bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True) == {"FINISHED"}
mod = "bl_ext.user_default.guidedmotion"
assert mod in bpy.context.preferences.addons, [a.module for a in bpy.context.preferences.addons]
ext = os.path.dirname(sys.modules[mod].__file__) + os.sep
s = bpy.context.scene.guidedmotion
s.prompt = ""
try:
    bpy.ops.guidedmotion.generate()
except RuntimeError as exc:
    print("REPORT", exc)
prefs = bpy.context.preferences.addons[mod].preferences
print("PREFS", prefs.backend, prefs.device)
addon_utils.disable(mod, default_set=True)
assert not hasattr(bpy.types.Scene, "guidedmotion") and "guidedmotion" not in dir(bpy.ops)
addon_utils.enable(mod, default_set=True, handle_error=lambda e: (_ for _ in ()).throw(e))
assert hasattr(bpy.types.Scene, "guidedmotion")
print("REENABLED")

# Every module the zip ships, imported the way the add-on's jobs import them; one that needs a package
# this Python lacks (torch where Blender has none) is skipped by name, a missing module of ours is a failure.
skipped = []
for folder, _, files in sorted(os.walk(ext)):
    for f in sorted(files):
        if not f.endswith(".py"):
            continue
        rel = os.path.relpath(os.path.join(folder, f), ext)[:-3].replace(os.sep, ".")
        rel = rel.removesuffix("__init__").rstrip(".")
        name = mod + ("." + rel if rel else "")
        try:
            m = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if (exc.name or "").split(".")[0] in ("core", "blender_ops", "bl_ext", "guidedmotion_addon"):
                raise
            skipped.append(f"{rel} ({exc.name})")
            continue
        assert m.__file__.startswith(ext), (name, m.__file__)
print("SKIPPED", skipped)

backend_base = importlib.import_module(mod + ".blender_ops.backend_base")
model = backend_base.resolve_model_dir(None)  # no preference: the zip's default model
assert str(model) == ext + os.path.join("models", "default"), model
worker = importlib.import_module(mod + ".blender_ops.worker_client").WorkerBackend(python=worker_python, device="cpu")
try:
    check = worker.check()
    parsed = worker.parse("a person walks forward then waves")
finally:
    worker.close()
print("WORKER", json.dumps({"model": check["model"]["model"], "verbs": [a["verb"] for a in parsed["actions"]]}))

top = [n for n in sys.modules if n.split(".")[0] in ("core", "blender_ops", "guidedmotion_addon")]
assert top == [], top
stray = [n for n, m in list(sys.modules.items())
         if not n.startswith("bl_ext.") and (getattr(m, "__file__", None) or "").startswith(ext)]
assert stray == [], stray
assert sys.path == path_before, [p for p in sys.path if p not in path_before]
addon_utils._is_first_reset()  # the add-on list's own check, recomputed now that everything is imported
warnings = addon_utils._extensions_warnings_get()
assert not warnings.get(mod), warnings[mod]
print("NO POLICY WARNING")
"""


@pytest.fixture(scope="module")
def installed(built, tmp_path_factory, worker_python):
    tmp = tmp_path_factory.mktemp("install")
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp / "user"))
    env.pop("PYTHONPATH", None)  # the checkout's top-level core / blender_ops out of reach
    proc = subprocess.run([sys.executable, "-c", INSTALL, str(built), worker_python], capture_output=True,
                          text=True, timeout=400, cwd=str(tmp), env=env)
    return proc, tmp / "user" / "extensions" / "user_default" / "guidedmotion"


def test_installs_with_package_install_files(installed):
    proc, folder = installed
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert "REPORT Error: Type a description of the motion first" in proc.stdout
    assert "PREFS AUTO AUTO" in proc.stdout and "REENABLED" in proc.stdout
    assert (folder / "blender_manifest.toml").is_file() and (folder / "core" / "worker.py").is_file()
    assert (folder / "models" / "default" / "LICENSE").is_file() and not (folder / "vendor").exists()


def test_inside_blender_nothing_is_top_level_and_sys_path_is_unchanged(installed):
    proc, _ = installed
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    skipped = next(x for x in proc.stdout.splitlines() if x.startswith("SKIPPED "))
    assert "blender_ops" not in skipped and "generation" not in skipped, skipped  # they need only bpy + numpy
    assert "NO POLICY WARNING" in proc.stdout


def test_the_worker_serves_the_zips_default_model(installed):
    import json

    proc, folder = installed
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    out = json.loads(next(x for x in proc.stdout.splitlines() if x.startswith("WORKER ")).split(" ", 1)[1])
    assert Path(out["model"]).resolve() == (folder / "models" / "default").resolve()
    assert out["verbs"] == ["walk", "wave"]
