"""Issue 42, item 5 "a character you can see and find": the armature the add-on creates has a
skinned mannequin body, stands at the 3D cursor (beside the default cube, not inside it) and is
the panel's Armature from then on (real in-process backend, random-weight model)."""
from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

pytestmark = [pytest.mark.bpy, pytest.mark.inprocess]  # in-process backend: deselected where no torch
MODULE = "guidedmotion_addon"
PROMPT = "a person walks forward then jumps"


def _settings():
    settings = bpy.context.scene.guidedmotion
    settings.prompt, settings.seconds, settings.duration_unit = PROMPT, 2.0, "SECONDS"
    settings.steps_preset, settings.seed = "DRAFT", 5
    return settings


@pytest.fixture()
def gm(addon):
    bpy.ops.wm.read_homefile(use_empty=True)
    yield addon, _settings()
    addon.jobs.SLOT.cancel(wait=30)
    addon.jobs.SLOT.clear()


def generate(addon):
    job = addon.generation.start_generate(bpy.context)
    return addon.driver.run_to_end(bpy.context, job, timeout=300)


def body_vertices(body, frame):
    scene = bpy.context.scene
    scene.frame_set(frame)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = body.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        co = np.empty(len(mesh.vertices) * 3)
        mesh.vertices.foreach_get("co", co)
    finally:
        evaluated.to_mesh_clear()
    return co.reshape(-1, 3)


def test_the_new_armature_has_a_skinned_body_at_the_cursor_and_is_reused(gm):
    addon, settings = gm
    scene = bpy.context.scene
    scene.cursor.location = (1.5, -2.0, 0.25)
    assert generate(addon) == "DONE", settings.error
    rigs = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    assert len(rigs) == 1
    rig = rigs[0]
    assert settings.target == rig and settings.takes[0].target == rig
    assert tuple(rig.location) == pytest.approx((1.5, -2.0, 0.25))
    bodies = [o for o in rig.children if o.type == "MESH"]
    assert len(bodies) == 1
    body = bodies[0]
    bones = {b.name for b in rig.data.bones}
    assert {g.name for g in body.vertex_groups} == bones and len(bones) == 22
    mods = [m for m in body.modifiers if m.type == "ARMATURE"]
    assert len(mods) == 1 and mods[0].object == rig
    groups = {g.index: g.name for g in body.vertex_groups}  # every vertex rigid on one bone
    assert all(len(v.groups) == 1 and v.groups[0].weight == 1.0 for v in body.data.vertices)
    assert {groups[v.groups[0].group] for v in body.data.vertices} == bones
    assert body.active_material is not None and body.active_material.name.startswith("GM Mannequin")
    # at rest the body sits on the bones, around the cursor spot
    world = np.array([tuple(body.matrix_world @ v.co) for v in body.data.vertices])
    assert np.allclose(world.mean(axis=0)[:2], (1.5, -2.0), atol=0.3) and world[:, 2].min() < 0.35

    start = scene.frame_start
    a, b = body_vertices(body, start), body_vertices(body, scene.frame_end)
    assert a.shape == b.shape and np.abs(a - b).max() > 1e-3  # the body deforms with the take

    assert generate(addon) == "DONE", settings.error  # the next Generate reuses the character
    assert [o for o in bpy.data.objects if o.type == "ARMATURE"] == [rig]
    assert "SMPL22.001" not in bpy.data.objects and len(bpy.data.meshes) == 1
    assert settings.takes[1].target == rig and rig.animation_data.action == settings.takes[1].action


def test_beside_the_default_cube_not_inside_it(addon):
    bpy.ops.wm.read_homefile(use_empty=False)  # the startup file: a 2 m cube at the origin, the cursor there too
    settings = _settings()
    cube = bpy.data.objects.get("Cube")
    if cube is None:  # a home file without the cube: make one where the startup file has it
        bpy.ops.mesh.primitive_cube_add(size=2.0, location=(0, 0, 0))
        cube = bpy.context.active_object
    bpy.context.scene.cursor.location = (0.0, 0.0, 0.0)
    cube_x_max = max((cube.matrix_world @ __import__("mathutils").Vector(c)).x for c in cube.bound_box)
    try:
        assert generate(addon) == "DONE", settings.error
    finally:
        addon.jobs.SLOT.clear()
    rig = settings.target
    body = next(o for o in rig.children if o.type == "MESH")
    world = np.array([tuple(body.matrix_world @ v.co) for v in body.data.vertices])
    assert world[:, 0].min() > cube_x_max  # the whole body clear of the cube, on its +X side
    assert rig.location.y == pytest.approx(0.0) and rig.location.z == pytest.approx(0.0)


def test_a_cancelled_take_leaves_no_body_behind(gm):
    addon, settings = gm
    before = (sorted(o.name for o in bpy.data.objects), len(bpy.data.meshes), len(bpy.data.materials))
    job = addon.generation.start_generate(bpy.context)
    driver = addon.driver.JobDriver(job, addon.driver.generate_steps)
    job.wait(300)
    assert driver.tick(bpy.context) is None  # the character is made in the first finishing tick
    assert len(bpy.data.meshes) == 1
    driver.escape()
    state = None
    while state is None:
        state = driver.tick(bpy.context)
    assert state == "CANCELLED" and settings.target is None
    assert (sorted(o.name for o in bpy.data.objects), len(bpy.data.meshes), len(bpy.data.materials)) == before


def test_build_mannequin_refuses_what_is_not_an_armature(gm):
    from blender_ops.errors import TargetError
    from blender_ops.mannequin import build_mannequin

    mesh = bpy.data.objects.new("Rock", bpy.data.meshes.new("Rock"))
    with pytest.raises(TargetError, match="needs an armature"):
        build_mannequin(mesh)
