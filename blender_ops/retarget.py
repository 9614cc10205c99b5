"""Put a motion (joints, HumanML3D axes) onto an armature as a new Action: the take.

Three steps, so that only the cheap one needs Blender's main thread:
- capture_rig(target)            main thread: a plain-data RigSnapshot (bones, rest and reference
                                 pose matrices, hierarchy, rotation modes, placement, scene fps);
- solve_take(snapshot, joints)   anywhere (blender_ops.take_solver, numpy only): mapping, reference
                                 pose, scaling, rotations, resampling, per-mode channels;
- write_take(target, solved, name)  main thread: the Action and its foreach_set writes; TakeWriter
                                 does the same in time-boxed slices (the add-on's modal ticks), the
                                 Action assigned only in the last one.
apply_motion is the three in a row. The user's Actions are never edited; a take that fails leaves
the scene as it was.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import bpy
import numpy as np

from . import keyframes
from .armature import rig_rest
from .errors import TargetError
from .pose_solver import euler_to_matrix, quat_to_matrix
from .take_solver import REFERENCES, RigSnapshot, SolvedTake, leg_length, resolve_bones, solve_take
from .skeleton import FPS

__all__ = ["TakeResult", "TakeWriter", "apply_motion", "capture_rig", "check_target", "leg_length", "solve_take",
           "write_take", "REFERENCE_TAG"]

# custom property on the Actions written here: the Action their reference pose came from ("" = rest)
REFERENCE_TAG = "guidedmotion_reference"


@dataclass
class TakeResult:
    action: bpy.types.Action
    unmapped_bones: list[str]  # target bones left alone (no keys)
    mapping: dict[str, str] = field(default_factory=dict)  # joint name -> bone name
    preset: str = ""
    slot: object = None  # the ActionSlot on 4.4+, None on 4.2/4.3
    frame_start: int = 1
    frame_end: int = 1
    scale: float = 1.0  # root path scale (target leg length / source leg length)
    missing_joints: list[str] = field(default_factory=list)
    previous_action: bpy.types.Action | None = None
    held_bones: list[str] = field(default_factory=list)  # no joint, keyed with their reference pose
    reference: str = "rest"  # the pose the take was solved from


def _armature_of(target) -> bpy.types.Object:
    if target is None:
        raise TargetError("no target object: select an armature (the character's rig)")
    if target.type == "ARMATURE":
        return target
    rigs = [m.object.name for m in getattr(target, "modifiers", []) if m.type == "ARMATURE" and m.object]
    hint = f"; it is deformed by the armature {rigs[0]!r}: select that instead" if rigs else \
        "; select an armature, or create one (blender_ops.armature.create_smpl_armature)"
    raise TargetError(f"{target.name!r} is a {target.type.lower()}, not an armature{hint}")


def _path(bone: str) -> str:
    return f'pose.bones["{bpy.utils.escape_identifier(bone)}"]'


def _reference_action(obj):
    """The Action whose first frame may serve as the reference pose: the active one, or, when that
    is a take written here, the Action that take was solved from."""
    ad = obj.animation_data
    action = ad.action if ad is not None else None
    if action is None:
        return None
    if REFERENCE_TAG in action.keys():
        name = action[REFERENCE_TAG]
        return bpy.data.actions.get(name) if name else None
    return action


def _posed_rotations(obj, rest, action, frame: float) -> np.ndarray:
    """(B, 3, 3) armature-space bone rotations of `action` at `frame`, read off its F-curves
    (no frame change, no depsgraph evaluation; constraints and drivers are not applied)."""
    curves = {(fc.data_path, fc.array_index): fc for fc in keyframes.action_fcurves(action, obj)}
    R = rest.rest_rot
    P = np.empty_like(R)
    for b, name in enumerate(rest.names):
        mode = obj.pose.bones[name].rotation_mode
        path = _path(name)

        def value(prop, defaults):
            return [curves[(f"{path}.{prop}", i)].evaluate(frame) if (f"{path}.{prop}", i) in curves else d
                    for i, d in enumerate(defaults)]

        if mode == "QUATERNION":
            Q = quat_to_matrix(np.array(value("rotation_quaternion", (1.0, 0.0, 0.0, 0.0))))
        elif mode == "AXIS_ANGLE":
            angle, *axis = value("rotation_axis_angle", (0.0, 0.0, 1.0, 0.0))
            axis = np.asarray(axis) / max(np.linalg.norm(axis), 1e-12)
            Q = quat_to_matrix(np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis]))
        else:
            Q = euler_to_matrix(np.array(value("rotation_euler", (0.0, 0.0, 0.0))), mode)
        p = rest.parents[b]
        P[b] = P[p] @ R[p].T @ R[b] @ Q if p >= 0 else R[b] @ Q
    return P


def capture_rig(target, *, reference: str = "auto", scene=None) -> RigSnapshot:
    """Main thread: the plain-data snapshot solve_take works from.

    reference: "auto" (the rest pose, unless it is not a standing body, e.g. a BVH import's
    zero-rotation bind pose, while the first frame of the rig's Action is: then that frame),
    "rest", or "pose" (that first frame whenever there is one). Raises TargetError for a mesh,
    an empty armature or an unknown reference.
    """
    if reference not in REFERENCES:
        raise TargetError(f"unknown reference {reference!r}; use one of {REFERENCES}")
    obj = _armature_of(target)
    rest = rig_rest(obj)
    if not rest.names:
        raise TargetError(f"the armature {obj.name!r} has no bones; pick a character rig")
    scene = scene or bpy.context.scene
    bpy.context.view_layer.update()  # matrix_world after a script moved the object
    snapshot = RigSnapshot(
        object_name=obj.name, rest=rest, rotation_modes=[obj.pose.bones[n].rotation_mode for n in rest.names],
        matrix_world=np.array(obj.matrix_world), scene_fps=scene.render.fps / scene.render.fps_base,
        reference=reference)
    action = _reference_action(obj) if reference != "rest" else None
    if action is not None:
        frame = float(action.frame_range[0])
        snapshot.pose_rot = _posed_rotations(obj, rest, action, frame)
        snapshot.pose_label = f"frame {frame:g} of {action.name!r}"
        snapshot.pose_action = action.name
    return snapshot


def check_target(target, mapping="auto"):
    """(armature object, rest pose, {joint: bone}, preset) or TargetError saying what to pick instead."""
    snapshot = capture_rig(target, reference="rest")
    joint_to_bone, preset = resolve_bones(snapshot, mapping)
    return target, snapshot.rest, joint_to_bone, preset


def _check_unchanged(obj, scene, solved: SolvedTake) -> None:
    """TargetError when the armature or the scene changed since capture_rig: the keys would be wrong."""
    for bone, prop, _ in solved.channels:
        pb = obj.pose.bones.get(bone)
        if pb is None:
            raise TargetError(f"the bone {bone!r} of {obj.name!r} is gone since the take was solved; generate again")
        if prop != "location" and pb.rotation_mode != solved.rotation_modes[bone]:
            raise TargetError(f"the rotation mode of {bone!r} changed since the take was solved; generate again")
    if abs(scene.render.fps / scene.render.fps_base - solved.scene_fps) > 1e-6:
        raise TargetError("the scene's frame rate changed since the take was solved; generate again")


class TakeWriter:
    """write_take in main-thread slices, for a caller that gives Blender back between them (the add-on's
    modal timer). Each `step(budget)` writes whole bone channels (foreach_set per F-curve) into a new
    Action that nothing uses yet, until `budget` seconds have passed; the slice after the last curve
    tags and assigns it (slot on 4.4+, fake user on the previous Action, frame range). Until then the
    scene shows nothing of the take, and `discard()` removes the partial Action, leaving no orphan.
    `result` is the TakeResult once `done`."""

    def __init__(self, target, solved: SolvedTake, action_name: str = "GuidedMotion", *, scene=None,
                 frame_start: int | None = None, set_frame_range: bool = True):
        self.obj = _armature_of(target)
        self.obj_name = self.obj.name  # for the message when the armature is deleted between slices
        self.scene = scene or bpy.context.scene
        _check_unchanged(self.obj, self.scene, solved)
        self.solved, self.action_name, self.set_frame_range = solved, action_name, set_frame_range
        self.start = self.scene.frame_start if frame_start is None else int(frame_start)
        self.frames = self.start + np.arange(solved.n_frames, dtype=np.float64)
        # one batch per (bone, property): its 3-4 curves share a group and are the unit of a slice
        self._batches = [[keyframes.Channel(f"{_path(bone)}.{prop}", i, bone, values[:, i])
                          for i in range(values.shape[1])] for bone, prop, values in solved.channels]
        self._written = 0
        self.action = self.slot = None
        self.result: TakeResult | None = None

    @property
    def done(self) -> bool:
        return self.result is not None

    @property
    def progress(self) -> float:
        return self._written / max(len(self._batches), 1)

    def step(self, budget: float | None = None) -> bool:
        """One slice of about `budget` seconds (at least one bone channel; None: all that is left);
        True once the take is assigned. A failure (TargetError when the rig changed meanwhile)
        removes the partial Action before it propagates."""
        if self.done:
            return True
        t0 = time.perf_counter()
        try:
            if self.action is None:
                self.action, self.slot = keyframes.new_action(self.obj, self.action_name)
            while self._written < len(self._batches):
                keyframes.write_channels(self.action, self.slot, self.frames, self._batches[self._written])
                self._written += 1
                if budget is not None and time.perf_counter() - t0 >= budget:
                    return False
            self._assign()
        except ReferenceError as exc:  # the armature or the partial Action was deleted between slices
            self.discard()
            raise TargetError(f"{self.obj_name!r} or its new Action was deleted while the take was being "
                              "written; generate again") from exc
        except BaseException:
            self.discard()
            raise
        return True

    def run(self) -> TakeResult:
        """Every slice at once."""
        self.step()
        return self.result

    def discard(self) -> None:
        """Remove the partly written Action (before the last slice nothing else was touched)."""
        if self.action is not None and not self.done:
            try:
                bpy.data.actions.remove(self.action)
            except ReferenceError:  # already gone
                pass
        if not self.done:
            self.action = self.slot = None
            self._written = 0  # a later step starts the Action afresh

    def _assign(self) -> None:
        """The last slice: the only one the user sees; undone in full when it fails."""
        obj, scene, solved, action = self.obj, self.scene, self.solved, self.action
        _check_unchanged(obj, scene, solved)  # the UI was live between the slices
        ad_existed = obj.animation_data is not None
        previous = obj.animation_data.action if ad_existed else None
        previous_slot = getattr(obj.animation_data, "action_slot", None) if ad_existed else None
        previous_range = (scene.frame_start, scene.frame_end)
        end = int(self.frames[-1])
        faked = False
        try:
            action[REFERENCE_TAG] = solved.reference_action
            if previous is not None and previous.users <= 1 and not previous.use_fake_user:
                previous.use_fake_user = faked = True  # switching away would leave it userless: keep it
            keyframes.assign(obj, action, self.slot)
            if self.set_frame_range:
                scene.frame_start, scene.frame_end = self.start, end
        except BaseException:
            if faked:
                previous.use_fake_user = False
            if ad_existed:
                obj.animation_data.action = previous
                if previous_slot is not None and keyframes.LAYERED:
                    obj.animation_data.action_slot = previous_slot
            elif obj.animation_data is not None:
                obj.animation_data_clear()
            scene.frame_start, scene.frame_end = previous_range
            raise
        self.result = TakeResult(
            action=action, unmapped_bones=list(solved.unmapped_bones), mapping=dict(solved.mapping),
            preset=solved.preset, slot=self.slot, frame_start=self.start, frame_end=end, scale=solved.scale,
            missing_joints=list(solved.missing_joints), previous_action=previous,
            held_bones=list(solved.held_bones), reference=solved.reference)


def write_take(target, solved: SolvedTake, action_name: str = "GuidedMotion", *, scene=None,
               frame_start: int | None = None, set_frame_range: bool = True) -> TakeResult:
    """Main thread: a new Action named `action_name` (Blender adds .001 on a clash) holding
    `solved`'s keys becomes the target's active Action; the previous one is kept (fake user) and
    never edited. Keys land on the scene's frames from `frame_start` (default scene.frame_start).
    Raises TargetError when the armature changed since capture_rig (a bone gone, a rotation mode
    switched, the scene's frame rate changed): solve again. All of a TakeWriter's slices at once."""
    return TakeWriter(target, solved, action_name, scene=scene, frame_start=frame_start,
                      set_frame_range=set_frame_range).run()


def apply_motion(target, joints, *, fps: float = FPS, action_name: str = "GuidedMotion", mapping="auto",
                 scene=None, frame_start: int | None = None, set_frame_range: bool = True,
                 reference: str = "auto") -> TakeResult:
    """Key `joints` (T, 22, 3), metres, HumanML3D axes, at `fps` onto the armature `target`:
    write_take(target, solve_take(capture_rig(target), joints, fps=fps, mapping=mapping), action_name).

    Raises TargetError for a non-armature or an armature none of whose bones maps to a joint,
    MotionError for unusable joints.
    """
    snapshot = capture_rig(target, reference=reference, scene=scene)
    solved = solve_take(snapshot, joints, fps=fps, mapping=mapping)
    return write_take(target, solved, action_name, scene=scene, frame_start=frame_start,
                      set_frame_range=set_frame_range)
