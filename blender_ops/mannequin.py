"""A plain body for an SMPL-22 armature, so a new character can be seen: one tapered capsule per bone
(built with bmesh from the armature's rest bones), each rigidly weighted to its bone, a neutral
material, deformed by an Armature modifier. And where to put a new character: at a spot, moved
sideways past whatever already stands there.
"""
from __future__ import annotations

import bmesh
import bpy
import numpy as np
from mathutils import Matrix, Vector

from .errors import TargetError

MANNEQUIN_TAG = "guidedmotion_mannequin"  # custom property on the body objects and their material
MATERIAL_NAME = "GM Mannequin"
SEGMENTS = 12  # around each capsule
# (radius at the bone's head, radius at its tail) in metres for a 1.6 m tall figure; a bone not
# listed gets 0.04. The head is a sphere of its own (HEAD_RADIUS).
RADII = {
    # the torso slimmer than a real one: SMPL-22's rest arms hang close to the spine
    "pelvis": (0.11, 0.1), "spine1": (0.095, 0.095), "spine2": (0.095, 0.105), "spine3": (0.11, 0.07),
    "neck": (0.05, 0.05), "head": (0.05, 0.05),
    "left_collar": (0.055, 0.05), "right_collar": (0.055, 0.05),
    "left_shoulder": (0.05, 0.04), "right_shoulder": (0.05, 0.04),
    "left_elbow": (0.04, 0.032), "right_elbow": (0.04, 0.032),
    "left_wrist": (0.032, 0.022), "right_wrist": (0.032, 0.022),
    "left_hip": (0.08, 0.055), "right_hip": (0.08, 0.055),
    "left_knee": (0.055, 0.04), "right_knee": (0.055, 0.04),
    "left_ankle": (0.04, 0.035), "right_ankle": (0.04, 0.035),
    "left_foot": (0.035, 0.028), "right_foot": (0.035, 0.028),
}
HEAD_RADIUS = 0.1
REFERENCE_HEIGHT = 1.6
# object types that take up room in the scene (a camera or a light does not block a spot)
SOLID_TYPES = {"MESH", "CURVE", "SURFACE", "META", "FONT", "ARMATURE", "CURVES", "POINTCLOUD", "VOLUME",
               "GREASEPENCIL", "GPENCIL"}


def _material():
    mat = bpy.data.materials.get(MATERIAL_NAME)
    if mat is not None and mat.get(MANNEQUIN_TAG):
        return mat
    mat = bpy.data.materials.new(MATERIAL_NAME)
    mat[MANNEQUIN_TAG] = True
    mat.diffuse_color = (0.62, 0.6, 0.57, 1.0)  # the viewport's Solid mode and Workbench
    mat.roughness = 0.6
    tree = getattr(mat, "node_tree", None)
    if tree is None and hasattr(mat, "use_nodes"):  # older Blenders make the node tree on request
        mat.use_nodes = True
        tree = mat.node_tree
    bsdf = tree.nodes.get("Principled BSDF") if tree is not None else None
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = mat.diffuse_color
        bsdf.inputs["Roughness"].default_value = 0.6
    return mat


def _capsule(bm, head: Vector, tail: Vector, r_head: float, r_tail: float, *, cap_tail: bool) -> list:
    """A tapered cylinder from head to tail with a sphere at the head (and at the tail for a leaf)."""
    verts = []
    d = tail - head
    length = d.length
    if length > 1e-4:
        rot = d.normalized().to_track_quat("Z", "Y").to_matrix().to_4x4()
        matrix = Matrix.Translation((head + tail) * 0.5) @ rot
        verts += bmesh.ops.create_cone(bm, cap_ends=True, segments=SEGMENTS, radius1=r_head, radius2=r_tail,
                                       depth=length, matrix=matrix)["verts"]
    ends = [(head, r_head)] + ([(tail, r_tail)] if cap_tail else [])
    for centre, radius in ends:
        verts += bmesh.ops.create_uvsphere(bm, u_segments=SEGMENTS, v_segments=SEGMENTS // 2, radius=radius,
                                           matrix=Matrix.Translation(centre))["verts"]
    return verts


def build_mannequin(armature: bpy.types.Object, name: str | None = None, collection=None) -> bpy.types.Object:
    """A new mesh object, child of `armature`, one capsule per bone weighted 1 to a vertex group of
    the bone's name, deformed by an Armature modifier; linked to `collection` (default: the
    armature's first collection). The capsules follow the rest bones, scaled to the figure's height."""
    if armature is None or armature.type != "ARMATURE":
        raise TargetError(f"a mannequin needs an armature; got {getattr(armature, 'type', armature)!r}")
    bones = list(armature.data.bones)
    if not bones:
        raise TargetError(f"armature {armature.name!r} has no bones to build a body on")
    heads = np.array([tuple(b.head_local) for b in bones] + [tuple(b.tail_local) for b in bones])
    height = float(heads[:, 2].max() - heads[:, 2].min())
    scale = float(np.clip(height / REFERENCE_HEIGHT, 0.5, 2.0)) if height > 1e-3 else 1.0

    name = name or f"{armature.name} Body"
    mesh = bpy.data.meshes.new(name)
    obj = bpy.data.objects.new(name, mesh)
    try:
        bm = bmesh.new()
        deform = bm.verts.layers.deform.verify()
        for index, bone in enumerate(bones):
            obj.vertex_groups.new(name=bone.name)
            r_head, r_tail = (r * scale for r in RADII.get(bone.name, (0.04, 0.04)))
            head, tail = bone.head_local.copy(), bone.tail_local.copy()
            if bone.name == "head":  # the skull: a sphere over the head bone
                centre = head + (tail - head) * 0.5
                verts = bmesh.ops.create_uvsphere(bm, u_segments=SEGMENTS, v_segments=SEGMENTS // 2,
                                                  radius=HEAD_RADIUS * scale, matrix=Matrix.Translation(centre))["verts"]
                verts += _capsule(bm, head, centre, r_head, r_head, cap_tail=False)
            else:
                verts = _capsule(bm, head, tail, r_head, r_tail, cap_tail=not bone.children)
            for v in verts:
                v[deform][index] = 1.0
        for face in bm.faces:
            face.smooth = True
        bm.to_mesh(mesh)
        bm.free()
        mesh.materials.append(_material())
        obj[MANNEQUIN_TAG] = True
        obj.parent = armature
        obj.matrix_parent_inverse = Matrix.Identity(4)  # mesh coordinates are the armature's rest space
        modifier = obj.modifiers.new("Armature", "ARMATURE")
        modifier.object = armature
        modifier.use_vertex_groups = True
        target = collection or (armature.users_collection[0] if armature.users_collection else
                                bpy.context.scene.collection)
        target.objects.link(obj)
    except Exception:
        remove_mannequin(obj)
        raise
    return obj


def remove_mannequin(obj) -> None:
    """Remove a body made here, its mesh and (when nothing else uses it) its material."""
    mesh = obj.data
    materials = [m for m in (mesh.materials if mesh is not None else []) if m is not None]
    bpy.data.objects.remove(obj, do_unlink=True)
    if mesh is not None and mesh.users == 0:
        bpy.data.meshes.remove(mesh)
    for mat in materials:
        if mat.users == 0 and mat.get(MANNEQUIN_TAG):
            bpy.data.materials.remove(mat)


def _footprints(scene, exclude=()) -> list[tuple[float, float, float, float]]:
    """(x0, x1, y0, y1) world boxes of the scene's visible solid objects."""
    boxes = []
    skip = {o.name for o in exclude}
    view_layer = bpy.context.view_layer
    for obj in scene.objects:
        if obj.type not in SOLID_TYPES or obj.name in skip:
            continue
        try:
            if not obj.visible_get(view_layer=view_layer):
                continue
        except (RuntimeError, TypeError):
            pass
        corners = np.array([tuple(obj.matrix_world @ Vector(c)) for c in obj.bound_box])
        if not np.isfinite(corners).all():
            continue
        boxes.append((corners[:, 0].min(), corners[:, 0].max(), corners[:, 1].min(), corners[:, 1].max()))
    return boxes


def free_spot(scene, spot, extent, *, exclude=(), margin: float = 0.15, tries: int = 200) -> Vector:
    """Where to put an object whose local XY box is `extent` (x0, x1, y0, y1): `spot` when that box
    overlaps none of the scene's visible solid objects, else moved along +X just past them."""
    x0, x1, y0, y1 = extent
    boxes = _footprints(scene, exclude)
    at = Vector(spot)
    for _ in range(tries):
        hits = [b for b in boxes if b[0] < at.x + x1 + margin and b[1] > at.x + x0 - margin
                and b[2] < at.y + y1 + margin and b[3] > at.y + y0 - margin]
        if not hits:
            break
        at.x = max(b[1] for b in hits) - x0 + margin
    return at


def rest_extent(armature, pad: float = 0.1) -> tuple[float, float, float, float]:
    """The armature's rest pose in its own XY (x0, x1, y0, y1), padded for the body around the bones."""
    pts = np.array([tuple(b.head_local) for b in armature.data.bones] + [tuple(b.tail_local) for b in armature.data.bones])
    return (pts[:, 0].min() - pad, pts[:, 0].max() + pad, pts[:, 1].min() - pad, pts[:, 1].max() + pad)
