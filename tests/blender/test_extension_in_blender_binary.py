"""The built extension in the real Blender binary (Debian trixie's 4.3.2 in scripts/blender_chroot.sh's
chroot): `blender --command extension install-file`, no "Policy violation" in `blender --command
extension list` (the warnings the add-on list shows), then a headless Parse + Generate + Regenerate
through the worker backend (scripts/addon_binary_check.py), after which Blender's policy check still
finds nothing: no top-level module of ours, sys.path unchanged."""
from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.blender_binary, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[2]
CHROOT = ROOT / "scripts" / "blender_chroot.sh"


def chroot(*cmd, bind=(), timeout=600):
    binds = [x for d in bind for x in ("--bind", str(d))]
    return subprocess.run(["bash", str(CHROOT), "run", *binds, "--", *cmd], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def blender_ok():
    probe = chroot("blender", "--version", timeout=120)
    if probe.returncode == 3 or "no chroot" in probe.stderr or "needs root" in probe.stderr:
        pytest.skip(f"no Blender binary here: {probe.stderr.strip()[-200:]}")
    assert probe.returncode == 0, probe.stderr[-2000:]
    return probe.stdout.split("\n")[0]


def test_install_file_and_generate_through_the_worker(blender_ok, tmp_path, bandai_src):
    sys.path.insert(0, str(ROOT / "scripts"))
    import build_extension
    from core.models import save_random_model

    zip_path = build_extension.build(tmp_path / "dist")
    from tests.addon.test_library import unpack_clips

    model = save_random_model(tmp_path / "model", preset="tiny")
    (tmp_path / "clips").mkdir()
    clips = unpack_clips(bandai_src, tmp_path / "clips", n=2)
    env = ["env", f"BLENDER_USER_RESOURCES={tmp_path / 'user'}"]
    inst = chroot(*env, "blender", "--command", "extension", "install-file", "-r", "user_default", "-e",
                  str(zip_path), bind=[tmp_path], timeout=300)
    assert inst.returncode == 0 and 'Installed "guidedmotion"' in inst.stdout, inst.stdout[-1500:] + inst.stderr[-1500:]
    installed = tmp_path / "user" / "extensions" / "user_default" / "guidedmotion"
    assert (installed / "core" / "worker.py").is_file() and (installed / "models" / "default" / "LICENSE").is_file()
    listed = chroot(*env, "blender", "--command", "extension", "list", bind=[tmp_path], timeout=300)
    lines = listed.stdout.splitlines()
    at = [i for i, x in enumerate(lines) if x.startswith("  guidedmotion [installed]")]
    assert listed.returncode == 0 and at, listed.stdout[-1500:] + listed.stderr[-1500:]
    notes = list(itertools.takewhile(lambda x: x.startswith("    "), lines[at[0] + 1:]))  # its warnings
    assert not [x for x in notes if "Policy violation" in x], notes

    run = chroot(*env, "blender", "-b", "--python-exit-code", "1", "--python",
                 str(ROOT / "scripts" / "addon_binary_check.py"), "--", "--model", str(model),
                 "--python", str(ROOT / ".venv" / "bin" / "python"), "--clips", str(tmp_path / "clips"),
                 bind=[tmp_path], timeout=600)
    line = next((x for x in run.stdout.splitlines() if x.startswith("GUIDEDMOTION_CHECK ")), None)
    assert run.returncode == 0 and line, run.stdout[-3000:] + run.stderr[-3000:]
    out = json.loads(line.split(" ", 1)[1])
    print(f"\n[blender binary] {blender_ok}: {json.dumps(out)}")
    assert out["blender"].startswith("4.3") and len(out["actions"]) == 2
    assert out["takes"] == [f"GM walks forward then jumps #0{i}" for i in (1, 2, 3)]
    assert out["clips"] == 2 and out["clip"] == f"{clips[0]}.bvh"  # core.motion.bvh in Blender's own Python
    assert out["check"][1].startswith("torch ") and out["user_actions_untouched"]
    assert out["policy_warnings"] == [] and out["top_level_ours"] == [] and out["sys_path_added"] == []
    assert out["default_model"] == "models/default"  # the zip's own, with no preference set
