"""The extension zip: built and validated with Blender's builder, installed with
bpy.ops.extensions.package_install_files into a throw-away user folder, enabled, disabled, enabled."""
from __future__ import annotations

import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

pytest.importorskip("bpy")
pytestmark = pytest.mark.bpy
ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))
import build_extension  # noqa: E402


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    return build_extension.build(tmp_path_factory.mktemp("dist"))


def test_manifest_fields():
    m = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert (m["schema_version"], m["id"], m["type"], m["blender_version_min"]) == ("1.0.0", "guidedmotion", "add-on", "4.2.0")
    assert m["license"] == ["SPDX:GPL-3.0-or-later"] and m["tags"] == ["Animation"]
    assert "files" in m["permissions"]


def test_zip_is_self_contained(built):
    names = zipfile.ZipFile(built).namelist()
    assert built.name == "guidedmotion-0.1.0.zip"
    assert {"blender_manifest.toml", "__init__.py", "panels.py", "LICENSE",
            "vendor/core/__init__.py", "vendor/blender_ops/__init__.py"} <= set(names)
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc") or n.startswith("tests/")]


def test_validate_rejects_a_broken_manifest(tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "__init__.py").write_text("def register(): pass\ndef unregister(): pass\n")
    (bad / "blender_manifest.toml").write_text('schema_version = "1.0.0"\nid = "bad id"\n')
    proc = subprocess.run([sys.executable, str(build_extension.find_builder()), "validate", str(bad)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0 and "id" in (proc.stdout + proc.stderr)


INSTALL = r"""
import sys, bpy, addon_utils
zip_path = sys.argv[-1]
assert bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True) == {"FINISHED"}
mod = "bl_ext.user_default.guidedmotion"
assert mod in bpy.context.preferences.addons, [a.module for a in bpy.context.preferences.addons]
import core, blender_ops
assert "/extensions/user_default/guidedmotion/vendor/" in core.__file__, core.__file__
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
"""


def test_installs_with_package_install_files(built, tmp_path):
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    proc = subprocess.run([sys.executable, "-c", INSTALL, str(built)], capture_output=True, text=True,
                          timeout=120, cwd=str(tmp_path), env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert "REPORT Error: Type a description of the motion first" in proc.stdout
    assert "PREFS AUTO AUTO" in proc.stdout and "REENABLED" in proc.stdout
    installed = tmp_path / "user" / "extensions" / "user_default" / "guidedmotion"
    assert (installed / "blender_manifest.toml").is_file() and (installed / "vendor" / "core").is_dir()
