"""Issue 42, items 4 and 6 for the batch script: the bone mapping printed (the add-on's line:
'Rigify metarig: 22 of 22 joints, 136 bones left alone'), a prompt the parser cut and actions
under 1 s warned about on the console, not only in takes.json."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

bpy = pytest.importorskip("bpy")

from blender_ops import batch as batch_mod  # noqa: E402
from blender_ops.rig_presets import mapping_summary  # noqa: E402
from tests.conftest import TORCH_HERE  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.bpy


def test_mapping_summary_counts_joints_and_bones_left_alone():
    bones = ["hips", "spine", "tail", "ear"]
    assert mapping_summary(bones, {"pelvis": "hips", "spine1": "spine"}, "mixamo") == \
        "Mixamo: 2 of 22 joints, 2 bones left alone"
    assert mapping_summary(bones, {"pelvis": "hips"}, "names", held=["tail"]) == \
        "Matched by name: 1 of 22 joints, 2 bones left alone, 1 held in their pose"
    assert mapping_summary(["a", "b"], {"pelvis": "a", "head": "b"}, "custom").startswith("Your mapping: 2 of 22")


def test_prompt_and_short_action_warnings():
    assert batch_mod.prompt_warnings({"graph": {"truncated": False, "text": "a person walks"}}) == []
    text = " ".join(f"w{i}" for i in range(75))
    note, = batch_mod.prompt_warnings({"graph": {"truncated": True, "text": text}})
    assert note.startswith("the prompt is longer than the 75 words the model reads: it stops at '...w71 w72 w73 w74'")
    assert batch_mod.short_action_warnings([(0, 30), (30, 40)], ["walk", "wave"], 20) == [
        "action 2 (wave) got 0.50 s, under 1 s: give fewer actions or a longer take (--frames)"]
    assert batch_mod.short_action_warnings([(0, 20)], ["walk"], 20) == []
    many = batch_mod.short_action_warnings([(i, i + 1) for i in range(10)], ["wave"] * 10, 20)
    assert len(many) == 4 and many[-1] == "and 7 more action(s) under 1 s"


@pytest.mark.slow
def test_batch_prints_the_mapping_and_the_warnings(tmp_path, random_model):
    model = random_model(tmp_path / "model", preset="tiny")
    prompt = " then ".join(["a person walks forward", "waves", "jumps"] * 12)  # 107 words, 36 actions
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, str(ROOT / "blender_ops" / "batch.py"), "--", "--prompt", prompt,
                        "--frames", "30", "--steps", "2,2,2", "--model", str(model),
                        "--backend", "inprocess" if TORCH_HERE else "worker", "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    log = r.stdout + r.stderr
    assert "warning: the prompt is longer than the 75 words the model reads" in log
    assert "under 1 s: give fewer actions or a longer take (--frames)" in log
    take, = json.loads((out / "takes.json").read_text())["takes"]
    line = mapping_summary(["x"] * 0, {}, take["rig"])  # the label the line starts with
    assert f"rig {take['object']!r}: {line.split(':')[0]}: 22 of 22 joints, 0 bones left alone" in log
