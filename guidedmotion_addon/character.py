"""The character the add-on makes when there is no armature to animate: an SMPL-22 armature with a
mannequin body (blender_ops.mannequin), standing at the 3D cursor or beside what already stands
there; once the take is in, the 3D views are framed on it."""
from __future__ import annotations

import bpy

ARMATURE_NAME = "SMPL22"


def create(scene, joints):
    """(armature, body): the armature's rest pose fitted to `joints` (so the keyed armature replays
    them exactly), placed at the scene's 3D cursor, moved along +X past objects standing there."""
    from blender_ops.armature import create_smpl_armature
    from blender_ops.mannequin import build_mannequin, free_spot, rest_extent

    armature = create_smpl_armature(name=ARMATURE_NAME, collection=scene.collection, joints=joints)
    try:
        armature.location = free_spot(scene, scene.cursor.location, rest_extent(armature), exclude=(armature,))
        body = build_mannequin(armature, collection=scene.collection)
    except BaseException:
        remove(armature, None)
        raise
    return armature, body


def remove(armature, body):
    """Undo `create` (a failed or cancelled take leaves the scene as it was)."""
    from blender_ops.mannequin import remove_mannequin

    if body is not None:
        remove_mannequin(body)
    if armature is not None:
        data = armature.data
        bpy.data.objects.remove(armature, do_unlink=True)
        if data is not None and data.users == 0:
            bpy.data.armatures.remove(data)


def frame_views(context, armature) -> int:
    """Point every 3D view of the open windows at the character (no selection change); none in
    background mode. Returns how many views moved."""
    if bpy.app.background or context.window_manager is None:
        return 0
    points = [armature.matrix_world @ b.head_local for b in armature.data.bones]
    points += [armature.matrix_world @ b.tail_local for b in armature.data.bones]
    lo = [min(p[i] for p in points) for i in range(3)]
    hi = [max(p[i] for p in points) for i in range(3)]
    centre = [(a + b) / 2 for a, b in zip(lo, hi)]
    size = max(hi[i] - lo[i] for i in range(3))
    moved = 0
    for window in context.window_manager.windows:
        for area in window.screen.areas if window.screen else []:
            if area.type != "VIEW_3D":
                continue
            view = area.spaces.active.region_3d
            if view is None:
                continue
            view.view_location = centre
            view.view_distance = max(2.0, 1.8 * size)
            area.tag_redraw()
            moved += 1
    return moved
