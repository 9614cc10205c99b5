"""The extension side on Blender versions other than .venv's bpy 5.0: scripts/test_bpy.sh runs the
tests/blender_ops/ and tests/addon/ files under another bpy wheel, in an environment of
its own without torch (scripts/bpy_env.sh), against the model that the worker backend serves from
.venv's Python, as in a user's Blender. The suite runs 5.3, the newest release (Python 3.13);
GM_BPY_VERSIONS="4.2 4.5 5.3" adds the LTS runs recorded in docs/BLENDER_VERSIONS.md. And the
manifest's version range is the tested one."""
from __future__ import annotations

import os
import re
import subprocess
import tomllib
from pathlib import Path

import pytest

from tests.conftest import cannot_run

ROOT = Path(__file__).resolve().parents[2]
LOCKS = {"4.2": "requirements-bpy42.lock", "4.5": "requirements-bpy45.lock", "5.0": "requirements.lock",
         "5.3": "requirements-bpy53.lock"}
RUN_HERE = os.environ.get("GM_BPY_VERSIONS", "5.3").split()


def pinned_bpy(version: str) -> str:
    m = re.search(r"^bpy==(\S+)$", (ROOT / LOCKS[version]).read_text(), re.M)
    assert m, f"{LOCKS[version]} pins no bpy"
    return m.group(1)


@pytest.mark.slow
@pytest.mark.parametrize("version", RUN_HERE)
def test_extension_side_under_bpy(version, tmp_path, capsys):
    assert version in LOCKS and version != "5.0", f"GM_BPY_VERSIONS: {version!r} is not one of 4.2, 4.5, 5.3"
    r = subprocess.run(["bash", str(ROOT / "scripts" / "test_bpy.sh"), version, "--", "--basetemp",
                        str(tmp_path / "inner")], cwd=ROOT, capture_output=True, text=True, timeout=3000)
    lines = [x for x in r.stdout.splitlines() if x.startswith("test_bpy: bpy ")]
    if r.returncode == 3:
        cannot_run(f"no environment for bpy {version} here: {(r.stderr.strip().splitlines() or ['no output'])[-1]}")
    with capsys.disabled():
        print("\n" + "\n".join(lines))
    assert r.returncode == 0 and lines, r.stdout[-6000:] + r.stderr[-2000:]
    (line,) = lines
    assert line.startswith(f"test_bpy: bpy {pinned_bpy(version)} ") and " passed" in line, line
    assert not re.search(r"\b(failed|errors?)\b", line), line


def test_manifest_range_is_the_tested_range():
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    tested = sorted((tuple(map(int, pinned_bpy(v).split("."))) for v in LOCKS))
    oldest, newest = tested[0], tested[-1]
    # blender_version_min is inclusive, blender_version_max exclusive (Blender's extension rules).
    assert manifest["blender_version_min"] == ".".join(map(str, oldest)) == "4.2.0"
    assert manifest["blender_version_max"] == f"{newest[0]}.{newest[1] + 1}.0"
    doc = (ROOT / "docs" / "BLENDER_VERSIONS.md").read_text()
    for v in LOCKS:
        assert f"bpy {pinned_bpy(v)}" in doc, f"docs/BLENDER_VERSIONS.md does not list bpy {pinned_bpy(v)}"
    assert "Blender 4.3.2" in doc  # the real binary from scripts/blender_chroot.sh
