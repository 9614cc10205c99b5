"""Scene data of the panel: the prompt and its settings, the parsed actions, the takes, the clip library."""
from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty,
                       PointerProperty, StringProperty)

MODEL_FPS = 20  # core.motion.skeleton.FPS; not imported: core may be absent from Blender's Python
MAX_MODEL_FRAMES = 196  # core.motion.skeleton.MAX_FRAMES (9.8 s): one window of the model
MAX_TAKE_FRAMES = 1200  # core.pipeline.MAX_TAKE_FRAMES (60 s): longer takes are made window by window
MIN_TAKE_FRAMES = MODEL_FPS  # 1 s
LAMBDA_RANGE = (0.0, 4.0)  # core.pipeline.LAMBDA_RANGE: the λ the backend accepts (tests/addon check they agree)
MAX_WORDS = 75  # core.graph.clean.MAX_WORDS: the parser reads no more of a prompt
STEP_PRESETS = {"DRAFT": (10, 10, 20), "FINAL": (50, 50, 50)}
MAX_VARIANTS = 16  # core.pipeline.MAX_VARIANTS (local-action samples per action); Resample wraps past it
# the panel's "λ Pulls" choice -> generate(placement=) (None: the model folder's setting)
PLACEMENTS = {"DEFAULT": None, "WHOLE": "whole", "TIMED": "timed"}


def _is_armature(_self, obj):
    return obj.type == "ARMATURE"


class GUIDEDMOTION_PG_action(bpy.types.PropertyGroup):
    """One local action of the parsed prompt (an action node of the semantic graph)."""

    verb: StringProperty(name="Verb")
    text: StringProperty(name="Text", description="The words of the prompt this action came from")
    local_description: StringProperty(name="Local Description")
    gat_weight: FloatProperty(name="Default λ", description="The λ Parse gave this action: the graph network's weight, at least 0.5 in a sequence and 0.25 alone (docs/GUIDANCE.md)")
    lam: FloatProperty(
        name="λ", description="Guidance strength of this local action (starts at its GAT weight; 0 = no guidance; past 0.75 (the shipped model), under Own Stretch, the action also gets more of the take)",
        default=1.0, min=LAMBDA_RANGE[0], max=LAMBDA_RANGE[1], soft_max=2.0, precision=3,
    )
    enabled: BoolProperty(name="Use", description="Guide the motion with this local action", default=True)
    variant: IntProperty(name="Variant", description="Which sample of this local action guides the motion "
                         "(Resample moves this action alone to its next sample, same seed)", default=0, min=0,
                         max=MAX_VARIANTS - 1)
    known: EnumProperty(
        name="Training Data",
        items=[("UNKNOWN", "Unknown", "The model folder does not list what it was trained on"),
               ("YES", "Seen", "The model saw this action in its training data"),
               ("NO", "Not Seen", "The model never saw this action: give it a reference clip")],
        default="UNKNOWN",
    )
    clip_source: EnumProperty(
        name="Reference",
        items=[("SAMPLED", "Sampled", "Sample the local action from its description"),
               ("BVH", "BVH File", "Use a motion-capture clip as the local action"),
               ("ACTION", "Action", "Use an existing Action of this file as the local action")],
        default="SAMPLED",
    )
    clip_path: StringProperty(name="BVH File", subtype="FILE_PATH")
    clip_action: PointerProperty(name="Action", type=bpy.types.Action)
    clip_armature: PointerProperty(name="Armature", type=bpy.types.Object, poll=_is_armature,
                                   description="The armature the reference Action plays on")


class GUIDEDMOTION_PG_take(bpy.types.PropertyGroup):
    """One generation: the Action made and what made it (prompt, seed, λ)."""

    action: PointerProperty(name="Action", type=bpy.types.Action)
    target: PointerProperty(name="Armature", type=bpy.types.Object)
    prompt: StringProperty(name="Prompt")
    seed: IntProperty(name="Seed")
    lambdas: StringProperty(name="λ", description="The guidance weights used, as JSON")
    steps: StringProperty(name="Steps")
    n_frames: IntProperty(name="Model Frames")
    variants: StringProperty(name="Variants", description="The local-action variant of each action, as JSON")
    action_ranges: StringProperty(name="Action Ranges",
                                  description="Each action's model frames [start, end) in the take, as JSON")
    markers: StringProperty(name="Markers", description="The timeline markers of this take [(name, frame)], as JSON")
    seconds: FloatProperty(name="Time", description="Click-to-keyframes time", unit="TIME_ABSOLUTE")
    number: IntProperty(name="Take")
    label: StringProperty(name="Label", description="How the history names the take: its seed and each action's λ")
    # What the armature played before this take: Delete puts it back (the pointer also keeps a user's
    # Action from being left without users while the take plays)
    previous_action: PointerProperty(name="Previous Action", type=bpy.types.Action,
                                     description="The Action the armature had before this take")
    previous_slot: StringProperty(name="Previous Slot", description="That Action's slot (Blender 4.4+)")
    loop: BoolProperty(name="Loop", description="The take ends where it starts")
    in_place: BoolProperty(name="In Place", description="The pelvis stays where it starts on the floor")
    continued: BoolProperty(name="Continued", description="The take continues the armature's motion up to "
                                                          "the playhead (those frames are at its start)")
    request: StringProperty(name="Request", description="What the take was asked for and the Redos since, as "
                                                        "JSON: Redo makes the take again from it after a reload")


class GUIDEDMOTION_PG_clip(bpy.types.PropertyGroup):
    """One BVH clip of the local action library."""

    path: StringProperty(name="Path", subtype="FILE_PATH")
    labels: StringProperty(name="Labels", description="Words the search matches: file name, labels, captions")
    score: FloatProperty(name="Score")


def _take_selected(self, context):
    # Selecting a take in the history puts its Action back on its armature.
    from .history import assign_take

    if 0 <= self.active_take < len(self.takes):
        assign_take(self.takes[self.active_take], self.id_data)  # id_data: the scene these settings are on


_MAPPING_ITEMS: list = []  # kept alive: Blender does not copy the strings of a dynamic enum


def _mapping_items(_self, _context):
    """"Auto", then the rigs of the one rig table (blender_ops.rig_presets), then name matching."""
    if not _MAPPING_ITEMS:
        items = [("AUTO", "Auto", "Find the kind of rig from its bone names (else match names and hierarchy)")]
        try:
            from blender_ops.rig_presets import LABELS, PRESETS
        except Exception:  # the core is not importable here: Auto only, the take says what went wrong
            PRESETS, LABELS = {}, {}
        items += [(key.upper(), LABELS.get(key, key), f"Bone names of the {LABELS.get(key, key)} rig")
                  for key in sorted(PRESETS)]
        items.append(("NAMES", "By Name and Hierarchy", "Match body parts in the bone names and the bone tree "
                                                        "(a rig no preset knows)"))
        _MAPPING_ITEMS.extend(items)
    return _MAPPING_ITEMS


def mapping_key(settings) -> str:
    """The panel's Bone Mapping as blender_ops.rig_presets.resolve_mapping takes it ("auto", "names", a preset)."""
    return settings.rig_mapping.lower() if settings.rig_mapping else "auto"


class GUIDEDMOTION_PG_settings(bpy.types.PropertyGroup):
    prompt: StringProperty(name="Prompt", description="What the character does, e.g. 'a person walks forward then sits down'")
    duration_unit: EnumProperty(
        name="Unit",
        items=[("AUTO", "Auto", "As long as the training data's takes of these actions (the model's length "
                                "rule). The model draws rates, so a turn turns further the longer the take"),
               ("SECONDS", "Seconds", ""), ("FRAMES", "Frames", "Frames at the scene's frame rate")],
        default="AUTO",
    )
    # Soft range only: a length outside 1-60 s is kept as typed and the panel says what is allowed
    # (a hard range would clamp it without a word)
    seconds: FloatProperty(name="Duration", description="Length of the take, 1 to 60 s (past 9.8 s it is made "
                                                         "window by window)",
                           default=6.0, min=0.0, max=3600.0, soft_min=MIN_TAKE_FRAMES / MODEL_FPS,
                           soft_max=MAX_TAKE_FRAMES / MODEL_FPS, unit="TIME_ABSOLUTE", precision=2)
    frames: IntProperty(name="Duration", description="Length in scene frames (1 to 60 s)", default=144, min=0)
    seed: IntProperty(name="Seed", default=0, min=0)
    steps_preset: EnumProperty(
        name="Quality",
        items=[("DRAFT", "Draft", "Few denoising steps (10/10/20): fast previews"),
               ("FINAL", "Final", "The paper's 50/50/50 denoising steps")],
        default="DRAFT",
    )
    target: PointerProperty(name="Armature", type=bpy.types.Object, poll=_is_armature,
                            description="The armature the takes go on (empty: the active armature)")
    create_armature: BoolProperty(name="Create SMPL-22 Armature",
                                  description="Make an SMPL-22 armature with a mannequin body at the 3D cursor "
                                              "when none is picked or active (it becomes the picked Armature)",
                                  default=True)
    add_markers: BoolProperty(name="Timeline Markers", default=True,
                              description="Mark where each local action falls on the timeline (off: the "
                                          "timeline's markers are left as they are)")
    set_frame_range: BoolProperty(name="Fit Scene End", default=True,
                                  description="Set the scene's end frame to the take's last frame (off: the "
                                              "scene's frame range is left as it is)")
    rig_mapping: EnumProperty(
        name="Bone Mapping", items=_mapping_items,
        description="Which bone of the armature each body joint drives: Auto finds the rig's kind from its bone "
                    "names (else matches names and hierarchy); or pick the kind of rig")
    loop: BoolProperty(name="Loop", default=False,
                       description="The take ends in the pose and with the velocity it starts with, so it plays "
                                   "as a cycle (not with Continue from Playhead)")
    in_place: BoolProperty(name="In Place", default=False,
                           description="The pelvis stays where it starts on the floor (walks and runs on the spot)")
    foot_lock: BoolProperty(name="Hold Planted Feet", default=True,
                            description="Bend the legs so that a foot on the floor stays put (less foot sliding; "
                                        "the body's path is kept)")
    # generate(placement=): where an action's λ pulls (docs/GUIDANCE.md)
    placement: EnumProperty(
        name="λ Pulls",
        items=[("DEFAULT", "Model Default", "As the model folder says (each action's own stretch for the shipped model)"),
               ("WHOLE", "Whole Take", "An action's λ pulls the whole take toward its local action: the strongest "
                                       "pull; on a sequence it can replace the other actions"),
               ("TIMED", "Own Stretch", "An action's λ pulls only its own part of the take, in prompt order: "
                                        "raising a later action keeps the earlier ones, and a gesture "
                                        "the take lacks appears there at λ 1")],
        default="DEFAULT",
    )

    actions: CollectionProperty(type=GUIDEDMOTION_PG_action)
    active_action: IntProperty()
    parsed_prompt: StringProperty(description="The prompt the action list belongs to")
    parsed_frames: IntProperty(description="The model's length for the parsed prompt (Auto duration), 0: unknown")
    parsed_text: StringProperty(description="The words of the prompt the parser read (cut to its first words "
                                            "when the prompt was longer)")
    parsed_truncated: BoolProperty(description="The parser cut the prompt (too many words)")

    takes: CollectionProperty(type=GUIDEDMOTION_PG_take)
    active_take: IntProperty(update=_take_selected)
    take_counter: IntProperty()

    library_dir: StringProperty(name="Library", subtype="DIR_PATH",
                                description="A folder of BVH clips (e.g. the Bandai-Namco data, your mocap)")
    library_query: StringProperty(name="Search", description="Words to find clips by (name, labels, captions)")
    clips: CollectionProperty(type=GUIDEDMOTION_PG_clip)
    active_clip: IntProperty()

    status: StringProperty(name="Status")
    progress: FloatProperty(name="Progress", subtype="FACTOR", min=0.0, max=1.0)
    busy: BoolProperty()
    error: StringProperty(name="Error")
    info: StringProperty(name="Info")


def model_frames(settings, scene) -> int | None:
    """The duration in the model's 20 fps frames (None for Auto: the model's own length for the
    prompt); raises UserError outside 1..60 s."""
    if settings.duration_unit == "AUTO":
        return None
    if settings.duration_unit == "FRAMES":
        fps = scene.render.fps / scene.render.fps_base
        seconds = settings.frames / fps
    else:
        seconds = settings.seconds
    return frames_for_seconds(seconds)


def duration_problem(seconds: float) -> str:
    """What is wrong with a take of `seconds` ("" when it can be made): the panel shows it, Generate refuses."""
    n = int(round(seconds * MODEL_FPS))
    if n > MAX_TAKE_FRAMES:
        return (f"Duration {seconds:.2f} s is longer than a take can be: at most {MAX_TAKE_FRAMES / MODEL_FPS:g} s "
                f"({MAX_TAKE_FRAMES} frames at {MODEL_FPS} fps); shorten it")
    if n < MIN_TAKE_FRAMES:
        return f"Duration {seconds:.2f} s is too short: give at least {MIN_TAKE_FRAMES / MODEL_FPS:g} s"
    return ""


def scene_seconds(settings, scene) -> float | None:
    """The panel's duration in seconds (None for Auto)."""
    if settings.duration_unit == "AUTO":
        return None
    if settings.duration_unit == "FRAMES":
        return settings.frames / (scene.render.fps / scene.render.fps_base)
    return settings.seconds


def frames_for_seconds(seconds: float) -> int:
    """A duration in seconds as the model's 20 fps frames; raises UserError outside 1..60 s."""
    from .errors import UserError

    problem = duration_problem(seconds)
    if problem:
        raise UserError(problem)
    return int(round(seconds * MODEL_FPS))


CLASSES = (GUIDEDMOTION_PG_action, GUIDEDMOTION_PG_take, GUIDEDMOTION_PG_clip, GUIDEDMOTION_PG_settings)


def register_props():
    bpy.types.Scene.guidedmotion = PointerProperty(type=GUIDEDMOTION_PG_settings)


def unregister_props():
    del bpy.types.Scene.guidedmotion
