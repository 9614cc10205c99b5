"""Pictures of a take with Blender's own Workbench engine, headless, and the camera that frames it.

An armature alone renders nothing, so render_strip skins a temporary stick mesh (one octahedron per
bone, weighted to it) to the rig, frames the motion with a temporary camera, renders a few frames
and tiles them into one PNG strip; every temporary datablock is removed and every scene setting
restored afterwards, so the file is as before. Whether this Blender can render at all is asked of
a throwaway process (workbench_available): Debian's Blender 4.3 without libEGL aborts the whole
process on a render, which no script can catch; the bpy wheel renders with software EGL.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path

import bpy
import numpy as np

_PROBE = """
import bpy, sys
bpy.ops.wm.read_factory_settings(use_empty=True)
sc = bpy.context.scene
bpy.ops.mesh.primitive_cube_add()
cam = bpy.data.objects.new("c", bpy.data.cameras.new("c"))
sc.collection.objects.link(cam)
sc.camera = cam
cam.location, cam.rotation_euler = (0, -8, 0), (1.5708, 0, 0)
sc.render.engine = "BLENDER_WORKBENCH"
sc.render.resolution_x = sc.render.resolution_y = 32
sc.render.filepath = sys.argv[-1]
bpy.ops.render.render(write_still=True)
"""
_VIEW = np.array([1.0, -0.75, 0.35])  # from the character's front right, a little above
_TILE = (240, 320)  # width, height of one frame of the strip


def workbench_available(timeout: float = 180.0) -> bool:
    """Whether a Workbench render works in this Blender (asked of a separate process, which may abort)."""
    with tempfile.TemporaryDirectory() as tmp:
        png = Path(tmp) / "probe.png"
        if bpy.app.binary_path and Path(bpy.app.binary_path).name.lower().startswith("blender"):
            cmd = [bpy.app.binary_path, "-b", "--factory-startup", "--python-expr", _PROBE, "--", str(png)]
        else:  # the bpy wheel: this Python imports bpy
            cmd = [sys.executable, "-c", _PROBE, str(png)]
        try:
            r = subprocess.run(cmd, capture_output=True, timeout=timeout, env=os.environ.copy())
        except (OSError, subprocess.TimeoutExpired):
            return False
        return r.returncode == 0 and png.is_file() and png.stat().st_size > 0


def camera_pose(points: np.ndarray, angle: float, aspect: float, view=_VIEW, radius: float | None = None
                ) -> tuple[np.ndarray, object]:
    """(location, rotation quaternion) of a camera with field of view `angle` (radians, along the
    longer image side) and width/height `aspect` that sees every point of (..., 3) world points
    (or a sphere of `radius` about their centre)."""
    from mathutils import Vector

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    lo, hi = pts.min(0), pts.max(0)
    center = 0.5 * (lo + hi)
    if radius is None:
        radius = float(np.linalg.norm(pts - center, axis=-1).max())
    radius = max(radius, 0.1)
    half = 0.5 * angle
    # Blender's automatic sensor fit puts `angle` along the longer side: the shorter one sees less
    narrow = math.atan(math.tan(half) / aspect) if aspect >= 1.0 else math.atan(math.tan(half) * aspect)
    distance = 1.05 * radius / math.sin(narrow)
    direction = np.asarray(view, dtype=np.float64) / np.linalg.norm(view)
    location = center + distance * direction
    rotation = Vector((center - location).tolist()).to_track_quat("-Z", "Y")
    return location, rotation


def add_camera(scene, points: np.ndarray, name: str = "Camera") -> bpy.types.Object:
    """A camera framing `points` (world), linked to the scene and made the scene's camera."""
    data = bpy.data.cameras.new(name)
    cam = bpy.data.objects.new(name, data)
    scene.collection.objects.link(cam)
    r = scene.render
    aspect = (r.resolution_x * r.pixel_aspect_x) / max(r.resolution_y * r.pixel_aspect_y, 1e-9)
    location, rotation = camera_pose(points, data.angle, aspect)
    cam.location = location.tolist()
    cam.rotation_mode = "QUATERNION"
    cam.rotation_quaternion = rotation
    far = float(np.linalg.norm(location - np.asarray(points).reshape(-1, 3).mean(0)))
    data.clip_end = max(data.clip_end, 4.0 * far)
    scene.camera = cam
    return cam


def _stick_mesh(rig, scene) -> bpy.types.Object:
    """One octahedron per bone of `rig` (armature space), skinned to it with an Armature modifier."""
    verts, faces, groups = [], [], []
    for bone in rig.data.bones:
        head, tail = np.array(bone.head_local), np.array(bone.tail_local)
        axis = tail - head
        length = float(np.linalg.norm(axis))
        if length < 1e-6:
            continue
        m = np.array(bone.matrix_local)[:3, :3]
        r = 0.15 * length
        base = head + 0.2 * axis
        ring = [base + r * m[:, 0], base + r * m[:, 2], base - r * m[:, 0], base - r * m[:, 2]]
        k = len(verts)
        verts += [head, tail, *ring]
        for a in range(4):
            b = (a + 1) % 4
            faces += [(k, k + 2 + b, k + 2 + a), (k + 1, k + 2 + a, k + 2 + b)]
        groups.append((bone.name, list(range(k, k + 6))))
    mesh = bpy.data.meshes.new("GM sticks")
    mesh.from_pydata([v.tolist() for v in verts], [], faces)
    obj = bpy.data.objects.new("GM sticks", mesh)
    scene.collection.objects.link(obj)
    obj.matrix_world = rig.matrix_world
    for name, idx in groups:
        obj.vertex_groups.new(name=name).add(idx, 1.0, "REPLACE")
    mod = obj.modifiers.new("Armature", "ARMATURE")
    mod.object = rig
    return obj


@contextmanager
def _render_settings(scene):
    r, shading = scene.render, scene.display.shading
    saved = {k: getattr(r, k) for k in ("engine", "resolution_x", "resolution_y", "resolution_percentage", "filepath",
                                        "film_transparent")}
    fmt = (r.image_settings.file_format, r.image_settings.color_mode)
    look = (shading.light, shading.color_type, tuple(shading.single_color))
    camera, frame = scene.camera, scene.frame_current
    try:
        yield
    finally:
        for k, v in saved.items():
            setattr(r, k, v)
        r.image_settings.file_format, r.image_settings.color_mode = fmt
        shading.light, shading.color_type, shading.single_color = look
        scene.camera = camera
        scene.frame_set(frame)


def _sphere(pose: np.ndarray) -> tuple[np.ndarray, float]:
    lo, hi = pose.min(0), pose.max(0)
    center = 0.5 * (lo + hi)
    return center, float(np.linalg.norm(pose - center, axis=-1).max())


def render_strip(rig, path, frames, poses: np.ndarray, scene=None, tile=_TILE) -> Path:
    """Render `frames` of the armature `rig` with Workbench and tile them left to right into one
    PNG at `path`. poses: (len(frames), N, 3) world points of the figure at each frame (the take's
    joints): each tile's camera follows the figure, at one scale for the whole strip."""
    scene = scene or bpy.context.scene
    path = Path(path)
    images_before = set(bpy.data.images)
    made = []
    tiles = []
    try:
        with tempfile.TemporaryDirectory() as tmp, _render_settings(scene):
            sticks = _stick_mesh(rig, scene)
            made.append(sticks)
            cam_data = bpy.data.cameras.new("GM render camera")
            cam = bpy.data.objects.new("GM render camera", cam_data)
            made.append(cam)
            scene.collection.objects.link(cam)
            poses = np.asarray(poses, dtype=np.float64)
            radius = max(_sphere(p)[1] for p in poses)
            cam.rotation_mode = "QUATERNION"
            r = scene.render
            scene.camera = cam
            r.engine = "BLENDER_WORKBENCH"
            r.resolution_x, r.resolution_y, r.resolution_percentage = tile[0], tile[1], 100
            r.film_transparent = True
            r.image_settings.file_format, r.image_settings.color_mode = "PNG", "RGBA"
            scene.display.shading.light, scene.display.shading.color_type = "STUDIO", "SINGLE"
            scene.display.shading.single_color = (0.2, 0.3, 0.55)
            for k, f in enumerate(frames):
                location, rotation = camera_pose(poses[k], cam_data.angle, tile[0] / tile[1], radius=radius)
                cam.location, cam.rotation_quaternion = location.tolist(), rotation
                scene.frame_set(int(f))
                r.filepath = str(Path(tmp) / f"{k:03d}.png")
                bpy.ops.render.render(write_still=True)
                img = bpy.data.images.load(r.filepath)
                px = np.empty(img.size[0] * img.size[1] * 4, dtype=np.float32)
                img.pixels.foreach_get(px)
                bpy.data.images.remove(img)
                tiles.append(px.reshape(tile[1], tile[0], 4))
        strip = np.concatenate(tiles, axis=1)
        rgb = strip[..., :3] * strip[..., 3:] + (1.0 - strip[..., 3:])  # over white
        out = np.concatenate([rgb, np.ones_like(strip[..., :1])], axis=-1)
        image = bpy.data.images.new("GM strip", strip.shape[1], strip.shape[0], alpha=False)
        image.pixels.foreach_set(out.astype(np.float32).ravel())
        image.filepath_raw = str(path)
        image.file_format = "PNG"
        image.save()
    finally:
        for obj in made:
            data = obj.data
            bpy.data.objects.remove(obj, do_unlink=True)
            if isinstance(data, bpy.types.Mesh):
                bpy.data.meshes.remove(data)
            elif isinstance(data, bpy.types.Camera):
                bpy.data.cameras.remove(data)
        for img in set(bpy.data.images) - images_before:  # the strip, "Render Result"
            bpy.data.images.remove(img)
    return path
