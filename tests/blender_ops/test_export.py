"""Export through Blender's own exporters: BVH re-imported by Blender's importer matches the joints;
FBX and GLB files are written; unwritable folders and bad formats give clear errors."""
from __future__ import annotations

import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_ops.armature import create_smpl_armature  # noqa: E402
from blender_ops.errors import ExportError  # noqa: E402
from blender_ops.evaluate import bone_heads_world  # noqa: E402
from blender_ops.export import export_take  # noqa: E402
from blender_ops.retarget import apply_motion  # noqa: E402
from blender_ops.skeleton import JOINT_NAMES, to_blender  # noqa: E402

pytestmark = pytest.mark.bpy


@pytest.fixture
def take(hml3d_ref):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 20, 1.0
    joints = np.load(hml3d_ref / "new_joints" / "012314.npy", allow_pickle=False)
    obj = create_smpl_armature(joints=joints)
    apply_motion(obj, joints, action_name="take")
    return obj, joints


def test_bvh_reimported_by_blender_matches_the_joints(take, tmp_path):
    obj, joints = take
    path = export_take(obj, tmp_path / "take.bvh")
    text = path.read_text()
    assert text.startswith("HIERARCHY\nROOT pelvis") and f"Frames: {len(joints)}" in text
    # Blender's exporter writes Blender axes (Z up); its importer reads them back unchanged this way
    bpy.ops.import_anim.bvh(filepath=str(path), axis_forward="Y", axis_up="Z", frame_start=1,
                            use_fps_scale=False, update_scene_fps=False, update_scene_duration=False)
    imported = bpy.context.active_object
    assert imported != obj and imported.type == "ARMATURE"
    frames = [1, 40, 85, 170]
    got = bone_heads_world(imported, JOINT_NAMES, frames, bpy.context.scene)
    want = to_blender(joints)[[f - 1 for f in frames]]
    assert np.linalg.norm(got - want, axis=-1).max() <= 0.01


def test_fbx_and_glb_are_written(take, tmp_path):
    obj, _ = take
    fbx = export_take(obj, tmp_path / "take.fbx")
    assert fbx.read_bytes()[:18] == b"Kaydara FBX Binary"
    glb = export_take(obj, tmp_path / "out" / "take.glb")  # missing folders are made
    data = glb.read_bytes()
    assert data[:4] == b"glTF" and b'"animations"' in data[:200000]
    # the scene's selection and frame range are as before
    assert not obj.select_get() and bpy.context.scene.frame_end == 170


def test_export_errors(take, tmp_path):
    obj, _ = take
    with pytest.raises(ExportError, match="unknown export format 'obj'"):
        export_take(obj, tmp_path / "take.obj")
    bpy.ops.mesh.primitive_cube_add()
    with pytest.raises(ExportError, match="needs an armature; got a mesh"):
        export_take(bpy.context.active_object, tmp_path / "cube.bvh")
    locked = tmp_path / "locked"
    locked.mkdir()
    os.chmod(locked, 0o500)
    try:
        if os.access(locked, os.W_OK):  # root ignores permission bits; a file in the way then
            blocker = tmp_path / "file"
            blocker.write_text("x")
            target = blocker / "take.bvh"
        else:
            target = locked / "take.bvh"
        with pytest.raises(ExportError, match="output folder .* (not writable|cannot create)|cannot create the output folder"):
            export_take(obj, target)
    finally:
        os.chmod(locked, 0o700)
