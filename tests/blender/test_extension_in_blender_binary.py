"""The built extension in the real Blender binary (Debian trixie's 4.3.2 in scripts/blender_chroot.sh's
chroot): `blender --command extension install-file`, no "Policy violation" in `blender --command
extension list` (the warnings the add-on list shows), then a headless Parse + Generate + Regenerate
through the worker backend (scripts/addon_binary_check.py), after which Blender's policy check still
finds nothing: no top-level module of ours, sys.path unchanged. And Set up runtime in that binary with the
Runtime Python preference (Debian's Blender runs on the system's Python 3.13, which has no pip), then a
Generate on the worker that runs on it, the checkout nowhere on its path."""
from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.blender_binary, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[2]
CHROOT = ROOT / "scripts" / "blender_chroot.sh"


def chroot(*cmd, bind=(), ro=(), timeout=600):
    binds = [x for d in bind for x in ("--bind", str(d))] + [x for d in ro for x in ("--bind-ro", str(d))]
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


# Set up runtime in the real binary, with a Runtime Python: Debian's Blender runs on the system's Python 3.13,
# which has no pip. One JSON line out (GUIDEDMOTION_RUNTIME_CHECK {...}).
RUNTIME_SCRIPT = r'''
import importlib, json, subprocess, sys
import addon_utils, bpy

ADDON = "bl_ext.user_default.guidedmotion"
python = sys.argv[sys.argv.index("--") + 1]
path_before = list(sys.path)
prefs = bpy.context.preferences.addons[ADDON].preferences
prefs.runtime_python, prefs.backend, prefs.device = python, "WORKER", "CPU"
prefs.use_torch_index = False  # torch's CPU build comes from the host's wheel folder (PIP_FIND_LINKS)
settings = bpy.context.scene.guidedmotion
settings.steps_preset = "DRAFT"
out = {"blender": bpy.app.version_string, "blender_executable": sys.executable}
assert bpy.ops.guidedmotion.install_runtime() == {"FINISHED"}, settings.error
out["install"] = settings.status
assert bpy.ops.guidedmotion.install_runtime() == {"FINISHED"}, settings.error  # a second run: nothing to do
out["again"] = settings.status
session = importlib.import_module(ADDON + ".session")
config = session.config_from_context(bpy.context)
out["config"] = {"python": config.python, "runtime": config.runtime, "runtime_python": config.runtime_python}
out["automatic"] = importlib.import_module(ADDON + ".setup_runtime").automatic_label(prefs)
assert bpy.ops.guidedmotion.check_backend() == {"FINISHED"}, prefs.check_report
out["check"] = prefs.check_report.splitlines()
# the worker's sys.path: its interpreter with its environment, in its folder (what `-m core.worker` starts with)
worker = session.SESSION.get(config)
root = importlib.import_module(ADDON + ".blender_ops.backend_base").ROOT
probe = ("import json, os, sys, torch; "
         "print(json.dumps({'path': [os.path.abspath(p) for p in sys.path], 'torch': torch.__file__}))")
r = subprocess.run([str(worker.python), "-c", probe], env=worker.environment(), cwd=str(root), capture_output=True,
                   text=True, timeout=300)
assert r.returncode == 0, r.stderr[-3000:]
out["worker"] = {"python": str(worker.python), **json.loads(r.stdout.strip().splitlines()[-1])}
assert bpy.ops.guidedmotion.generate_now(prompt="a person walks forward", seed=0, seconds=2) == {"FINISHED"}, \
    settings.error
rigs = [o for o in bpy.data.objects if o.type == "ARMATURE"]
action = rigs[0].animation_data.action if rigs and rigs[0].animation_data else None
out["armatures"] = len(rigs)
out["action"] = action.name if action else None
out["keys"] = sum(len(fc.keyframe_points) for fc in action.fcurves) if action else 0
addon_utils._is_first_reset()
out["policy_warnings"] = addon_utils._extensions_warnings_get().get(ADDON, [])
out["top_level_ours"] = sorted(n for n in ("core", "blender_ops", "guidedmotion_addon") if n in sys.modules)
out["sys_path_added"] = [p for p in sys.path if p not in path_before]
print("GUIDEDMOTION_RUNTIME_CHECK " + json.dumps(out))
'''
# The runtime is kept between runs here (CI reuses it: a second run's Set up runtime is a no-op).
RUNTIME_CACHE = Path("/var/cache/guidedmotion/runtime-py311")


def _base_python() -> Path:
    """The Python 3.11 the .venv was made from (pyenv's here): a plain interpreter with pip, not our venv,
    and scripts/blender_chroot.sh binds it into the chroot at its own path."""
    return Path(os.path.realpath(ROOT / ".venv" / "bin" / "python"))


def test_install_runtime_and_generate_in_real_binary(blender_ok, tmp_path):
    python = _base_python()
    version = subprocess.run([str(python), "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
                             capture_output=True, text=True)
    assert version.stdout.strip() == "3.11", f"{python} is not a Python 3.11: {version.stdout}{version.stderr}"
    assert not str(python).startswith(str(ROOT) + os.sep)  # the venv's base, outside the checkout

    sys.path.insert(0, str(ROOT / "scripts"))
    import build_extension

    zip_path = build_extension.build(tmp_path / "dist")
    try:
        RUNTIME_CACHE.mkdir(parents=True, exist_ok=True)
        runtime = RUNTIME_CACHE
    except OSError:
        runtime = tmp_path / "runtime"
        runtime.mkdir()
    (tmp_path / "home").mkdir()
    # pip's settings point at the host's wheel folders (the chroot starts with an empty environment)
    ro = [d for d in (Path("/opt/wheels"), Path("/opt/pypi"), Path("/opt/pypi-more")) if d.is_dir()]
    pip_env = [f"PIP_FIND_LINKS={d}" for d in ro if d.name == "wheels"]
    indexes = " ".join(f"file://{d}/simple" for d in ro if (d / "simple").is_dir())
    pip_env += [f"PIP_EXTRA_INDEX_URL={indexes}"] if indexes else []
    cert = Path(os.path.realpath("/etc/ssl/certs/ca-certificates.crt"))
    if cert.is_file():  # the chroot has no certificates of its own; pip and the index check use this one
        ro.append(cert)
        pip_env.append(f"PIP_CERT={cert}")
    env = ["env", f"HOME={tmp_path / 'home'}", f"BLENDER_USER_RESOURCES={tmp_path / 'user'}",
           f"GUIDEDMOTION_RUNTIME={runtime}", "PIP_DISABLE_PIP_VERSION_CHECK=1", "PIP_DEFAULT_TIMEOUT=180", *pip_env]
    inst = chroot(*env, "blender", "--command", "extension", "install-file", "-r", "user_default", "-e",
                  str(zip_path), bind=[tmp_path], timeout=300)
    assert inst.returncode == 0 and 'Installed "guidedmotion"' in inst.stdout, inst.stdout[-1500:] + inst.stderr[-1500:]

    (tmp_path / "runtime_check.py").write_text(RUNTIME_SCRIPT)
    # --online-mode: Blender's online access (off by default) lets Set up runtime reach the package index
    run = chroot(*env, "blender", "--online-mode", "-b", "--python-exit-code", "1", "--python",
                 str(tmp_path / "runtime_check.py"), "--", str(python), bind=[tmp_path, runtime], ro=ro, timeout=2400)
    line = next((x for x in run.stdout.splitlines() if x.startswith("GUIDEDMOTION_RUNTIME_CHECK ")), None)
    assert run.returncode == 0 and line, run.stdout[-4000:] + run.stderr[-4000:]
    out = json.loads(line.split(" ", 1)[1])
    print(f"\n[blender binary] {blender_ok}: {json.dumps({k: v for k, v in out.items() if k != 'worker'})}")
    assert out["blender"].startswith("4.3") and out["blender_executable"] != str(python)
    assert out["install"].startswith(("Runtime set up: ", "The runtime is set up already ("))
    assert out["again"].startswith("The runtime is set up already (") and out["again"].endswith("nothing to do")
    packages = str(runtime / "packages")
    assert out["config"] == {"python": None, "runtime": packages, "runtime_python": str(python)}
    assert out["automatic"] == f"Automatic: {python} with the runtime"
    assert out["check"][0].startswith("Python 3.11.") and f"({python})" in out["check"][0], out["check"]
    assert out["check"][1].startswith("torch 2.") and out["check"][-1].endswith(f" in {packages}, on {python}")

    worker = out["worker"]
    assert worker["python"] == str(python) and worker["torch"].startswith(packages + os.sep)
    ours = [str(ROOT), os.path.realpath(ROOT), str(ROOT / ".venv"), os.path.realpath(ROOT / ".venv")]
    leaked = [p for p in worker["path"] if any(p == o or p.startswith(o.rstrip(os.sep) + os.sep) for o in ours)]
    assert leaked == [], worker["path"]  # the worker runs on the extension and the runtime, not the checkout

    assert out["armatures"] == 1 and out["action"] and out["keys"] > 0
    assert out["policy_warnings"] == [] and out["top_level_ours"] == [] and out["sys_path_added"] == []
