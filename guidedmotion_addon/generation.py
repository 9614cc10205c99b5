"""Start / poll / finish of the add-on's jobs (parse, generate, regenerate, per-action resample).

The operators only drive these (through driver.JobDriver): a modal operator ticks from its timer,
`execute` waits, and tests call them directly (background mode runs no modal handlers or timers).
Everything that touches bpy happens here on the main thread: the rig is captured as plain data
when a job starts (retarget.capture_rig), the job thread runs the backend and the pose solve
(take_solver.solve_take, numpy), and the finishing slices only write keys (retarget.TakeWriter, a
time-boxed batch of F-curves per modal tick), markers and the history. A new SMPL-22 armature is
solved on a helper thread between slices.
"""
from __future__ import annotations

import json
import threading
import time
import traceback

import bpy
import numpy as np

from . import character, clips
from .checks import precheck
from .errors import UserError, report_failure
from .history import TAKE_TAG, playing
from .jobs import CANCELLED, DONE, FAILED, SLOT, Job, is_cancellation
from .properties import (LAMBDA_RANGE, MAX_VARIANTS, MAX_WORDS, MODEL_FPS, PLACEMENTS, STEP_PRESETS,
                         frames_for_seconds, mapping_key, model_frames)
from .session import SESSION, config_from_context
from .wording import cut_note, short_actions_note, take_label, unseen_text

# Main-thread seconds of key writing per finishing tick (issue #12: no tick over 100 ms); tests set 0
# (one bone channel per tick) to see the slices.
FINISH_SLICE_SECONDS = 0.03


def settings_of(context):
    return context.scene.guidedmotion


# ---------------------------------------------------------------- input checks (main thread)

def _prompt(settings) -> str:
    return _checked_prompt(settings.prompt)


def _checked_prompt(text: str) -> str:
    """The prompt with its spaces tidied, or a UserError for one that has nothing to parse."""
    prompt = " ".join(text.split())
    if not prompt:
        raise UserError("Type a description of the motion first, e.g. 'a person walks forward then sits down'")
    if not any(ch.isalpha() for ch in prompt):  # emoji, digits, symbols: the parser reads words
        raise UserError(f"'{prompt[:40]}' has no words to read: describe the motion in words, "
                        "e.g. 'a person walks forward then waves'")
    return prompt


def parse_prompt(backend, prompt: str) -> dict:
    """backend.parse with its input errors (core.graph.clean, the pipeline's checks: ValueError) as
    UserError, and a prompt without actions refused."""
    try:
        parsed = backend.parse(prompt)
    except ValueError as exc:
        message = str(exc)
        raise UserError(message[:1].upper() + message[1:]) from exc
    if not parsed.get("actions"):
        raise _no_actions(prompt)
    return parsed


def _no_actions(prompt: str) -> UserError:
    return UserError(f"No actions found in '{prompt}': say what the person does with verbs, "
                     "e.g. 'a person walks forward then waves'")


def resolve_target(context, settings):
    """The armature a take goes on: the picked one, else the active one, else None (create one)."""
    if settings.target is not None:
        return settings.target
    active = context.view_layer.objects.active if context.view_layer else None
    if active is not None and active.type == "ARMATURE":
        return active
    if settings.create_armature:
        return None
    raise UserError("No armature to animate: pick one in Armature, make one active, "
                    "or tick 'Create SMPL-22 Armature'")


def named_armature(name: str):
    """The armature object called `name`, or a UserError that says what the file has."""
    obj = bpy.data.objects.get(name)
    armatures = sorted(o.name for o in bpy.data.objects if o.type == "ARMATURE")
    have = f" (this file's armatures: {', '.join(armatures[:8])})" if armatures else " (this file has none)"
    if obj is None:
        raise UserError(f"No object named '{name}'{have}: give an armature's name, or leave armature "
                        "empty to use the panel's Armature (or a new SMPL-22 one)")
    if obj.type != "ARMATURE":
        raise UserError(f"'{name}' is a {obj.type.lower()}, not an armature{have}: give an armature's name")
    return obj


def _seed(seed) -> int:
    seed = int(seed)
    if seed < 0:
        raise UserError(f"Seed {seed} is negative: give a seed of 0 or more")
    return seed


def backend_config(context):
    """The preferences' backend settings, with the problems visible up front turned into a UserError."""
    config = config_from_context(context)
    problems = precheck(config)
    if problems:
        raise UserError(problems[0])
    return config


def _lambdas(settings, prompt):
    """Slider values when the action list belongs to this prompt, else None (the GAT weights); a
    value outside the backend's range (core.pipeline.LAMBDA_RANGE) is refused with the allowed one."""
    if settings.parsed_prompt != prompt or not len(settings.actions):
        return None
    lo, hi = LAMBDA_RANGE
    for a in settings.actions:
        if a.enabled and not lo <= float(a.lam) <= hi:
            raise UserError(f"λ of '{a.text or a.verb}' is {a.lam:g}: give {lo:g} to {hi:g} "
                            "(0 switches its guidance off)")
    return [float(a.lam) if a.enabled else 0.0 for a in settings.actions]


def rig_check(target, mapping: str = "auto", snapshot=None):
    """({joint: bone}, preset, one line for the panel) of an armature under the panel's Bone Mapping,
    or TargetError saying what to pick instead: before the model runs."""
    from blender_ops.retarget import capture_rig
    from blender_ops.rig_presets import mapping_summary
    from blender_ops.take_solver import resolve_bones

    snapshot = snapshot if snapshot is not None else capture_rig(target, reference="rest")
    joint_to_bone, preset = resolve_bones(snapshot, mapping)
    return joint_to_bone, preset, mapping_summary(snapshot.rest.names, joint_to_bone, preset)


def _fail(context, exc: BaseException, traceback_text: str = "") -> str:
    """Show one line in the panel; an unexpected failure's traceback goes to the system console."""
    settings = settings_of(context)
    settings.error = report_failure(exc, traceback_text)
    settings.status, settings.busy, settings.progress = "", False, 0.0
    return settings.error


# ---------------------------------------------------------------- parse

LOADING = "loading the model"


def _loaded_backend(config, progress):
    """The session's backend; says "loading the model" first when the request will wait for that (the
    first Parse or Generate starts the worker and loads the model, seconds)."""
    backend = SESSION.get(config)
    if not getattr(backend, "warm", True):
        progress(LOADING, 0, 0)
        backend.load()
    return backend


def start_parse(context) -> Job:
    settings = settings_of(context)
    settings.error = ""
    prompt = _prompt(settings)
    config = backend_config(context)

    def work(progress, cancel):
        backend = _loaded_backend(config, progress)
        progress("parse", 0, 1)
        return parse_prompt(backend, prompt)

    job = SLOT.start("parse", work, {"prompt": prompt, "scene": context.scene.name})
    _show_running(settings, job)
    return job


def fill_actions(settings, prompt: str, actions: list[dict], frames=None, graph: dict | None = None):
    """One row (text, λ slider at the GAT weight, toggle, variant) per action of the graph; `frames`:
    the model's length for the prompt (what Auto gives), shown beside the duration; `graph`: the
    parse's graph dict, whose "truncated" and "text" say whether and where the parser cut the prompt."""
    from core.lambda_args import action_lambda  # standard library only

    settings.parsed_frames = int(frames or 0)
    graph = graph or {}
    settings.parsed_truncated = bool(graph.get("truncated", False))
    settings.parsed_text = str(graph.get("text", "")) if settings.parsed_truncated else ""
    settings.actions.clear()
    for a in actions:
        item = settings.actions.add()
        item.name = a.get("verb") or a.get("text", "")
        item.verb = a.get("verb", "")
        item.text = a.get("text", "")
        item.local_description = a.get("local_description", "")
        lam = action_lambda(a)  # "lambda"; "weight" from a protocol-2 worker
        item.gat_weight = lam
        item.lam = lam
        known = a.get("known")
        item.known = "UNKNOWN" if known is None else ("YES" if known else "NO")
    settings.active_action = 0
    settings.parsed_prompt = prompt


def finish_parse(context, job: Job):
    settings = settings_of(context)
    state, ctx = job.state, SLOT.context
    SLOT.clear()
    if state == DONE:
        fill_actions(settings, ctx["prompt"], job.result["actions"], job.result.get("frames"), job.result.get("graph"))
        _show_done(settings, f"Parsed {len(settings.actions)} action(s)")
        settings.info = "\n".join(prompt_notes(settings, _planned_frames(settings, context.scene)))
    elif state == CANCELLED:
        _show_done(settings, "Parse cancelled")
    else:
        _fail(context, job.error, job.traceback)
    return state


# ---------------------------------------------------------------- generate / regenerate

# Per take (its Action's name): the backend's output, for Redo, and the frames a continued take
# starts with ({"output": GenerationOutput, "prefix": joints (P-1, 22, 3) or None, "scale": float or None});
# this Blender session only: after a reload Redo makes the take again from its recorded request
HELD: dict = {}


def start_generate(context, regenerate: bool = False, *, prompt: str | None = None, seed: int | None = None,
                   seconds: float | None = None, armature: str | None = None, continue_take: bool = False,
                   loop: bool | None = None, in_place: bool | None = None) -> Job:
    """Check the inputs and start a generation; the scene is not touched until `finish_generate`.

    prompt, seed, seconds, armature (an object's name): this take only, instead of the panel's
    (None or empty: the panel's), as `guidedmotion.generate_now` gives them; not with `regenerate`.
    continue_take: the armature's animation from the scene's start to the playhead, read back as
    the 22 joints, is the take's start motion; the new Action holds those frames and the new ones
    after them (the armature's own Action is not touched). loop, in_place: None = the panel's."""
    settings = settings_of(context)
    settings.error = ""
    if SLOT.busy:
        raise UserError(f"GuidedMotion is still busy ({SLOT.kind or 'writing keys'}): wait for it to finish "
                        "or press Cancel, then generate again")
    if regenerate:
        if not len(settings.takes):
            raise UserError("Nothing to regenerate yet: press Generate first")
        take = settings.takes[min(max(settings.active_take, 0), len(settings.takes) - 1)]
        prompt, seed, n_frames = take.prompt, take.seed, take.n_frames
        steps = tuple(json.loads(take.steps)) if take.steps else STEP_PRESETS[settings.steps_preset]
        if settings.parsed_prompt != prompt:
            raise UserError(f"The λ sliders belong to another prompt: parse '{prompt}' to change its λ, "
                            "or press Generate for the new prompt")
        target = take.target if take.target is not None else resolve_target(context, settings)
    else:
        prompt = _prompt(settings) if prompt is None or not prompt.strip() else _checked_prompt(prompt)
        seed = int(settings.seed) if seed is None else _seed(seed)
        n_frames = model_frames(settings, context.scene) if seconds is None else frames_for_seconds(seconds)
        steps = STEP_PRESETS[settings.steps_preset]
        target = named_armature(armature) if armature else resolve_target(context, settings)
    loop = bool(settings.loop) if loop is None else bool(loop)
    in_place = bool(settings.in_place) if in_place is None else bool(in_place)
    if regenerate:
        take = settings.takes[min(max(settings.active_take, 0), len(settings.takes) - 1)]
        loop, in_place = take.loop, take.in_place
        if take.continued:
            raise UserError("Regenerate does not redo a continued take: use Continue from Playhead again, "
                            "or Redo on one action")
    if continue_take and loop:
        raise UserError("Loop cannot be combined with Continue from Playhead: a loop ends on its own first frame, "
                        "a continued take starts on the playhead's pose; switch Loop off")
    lambdas = _lambdas(settings, prompt)
    config = backend_config(context)
    references = clips.collect_references(settings) if lambdas is not None else {}
    variants = _variants(settings) if lambdas is not None else None
    foot_lock = bool(settings.foot_lock)
    placement = PLACEMENTS[settings.placement]
    snapshot = None
    mapping = mapping_key(settings)
    rig_line = ""
    if target is not None:  # main thread: the rig as plain data; a wrong target or mapping is refused
        from blender_ops.retarget import capture_rig  # before the model runs

        snapshot = capture_rig(target, scene=context.scene)
        rig_line = rig_check(target, mapping, snapshot)[2]
    prefix = scale = None
    if continue_take:
        prefix, scale = _playhead_motion(context, target, mapping)

    def work(progress, cancel):
        backend = _loaded_backend(config, progress)
        parsed = None
        if lambdas is None:  # prompt not parsed yet: parse inside the job, sliders filled at the end
            parsed = parse_prompt(backend, prompt)
        local_actions = clips.load_references(references)
        try:
            output = backend.generate(prompt, lambdas=lambdas, seed=seed, n_frames=n_frames, steps=steps,
                                      local_actions=local_actions or None, variants=variants,
                                      foot_lock=foot_lock, placement=placement, progress=progress, cancel=cancel,
                                      start_motion=prefix, loop=loop, in_place=in_place)
        except ValueError as exc:  # the core's word on start_motion / loop
            raise UserError(str(exc)[:1].upper() + str(exc)[1:]) from exc
        return _solved_result(parsed, output, prefix, scale, snapshot, mapping, progress)

    job = SLOT.start("continue" if continue_take else "regenerate" if regenerate else "generate", work, {
        "prompt": prompt, "seed": seed, "steps": list(steps),
        "target": target.name if target is not None else "", "scene": context.scene.name,
        "variants": variants or {}, "rig_line": rig_line, "loop": loop, "in_place": in_place,
        "continued": prefix is not None,
    })
    _show_running(settings, job)
    return job


def _playhead_motion(context, target, mapping):
    """(the armature's motion from the scene's start to the playhead as joints (P, 22, 3), the scale
    they were read at), or UserError saying what to do."""
    from blender_ops.errors import TargetError
    from blender_ops.readback import read_joints

    if target is None or target.animation_data is None or target.animation_data.action is None:
        name = f"'{target.name}'" if target is not None else "The armature"
        raise UserError(f"{name} has no animation to continue: generate a take first (or give it an Action), "
                        "then put the playhead where the new motion should start")
    scene = context.scene
    try:
        return read_joints(target, frame_end=scene.frame_current, frame_start=scene.frame_start, scene=scene,
                           mapping=mapping)
    except TargetError as exc:
        raise UserError(str(exc)[:1].upper() + str(exc)[1:]) from exc


def _solved_result(parsed, output, prefix, scale, snapshot, mapping, progress) -> dict:
    """The job's result: the backend's output as it is (`raw`, for Redo), the take as keyed
    (`output`: with the frames it continues in front and the action ranges moved after them) and
    its pose solve (numpy, off the main thread)."""
    import dataclasses

    shown = output
    if prefix is not None:
        head = len(prefix) - 1  # the take's frame 0 is the playhead's pose: kept once
        joints = np.concatenate([prefix[:head], output.joints]).astype(np.float32)
        shown = dataclasses.replace(output, joints=joints,
                                    action_ranges=[(s + head, e + head) for s, e in output.action_ranges])
    solved = None
    if snapshot is not None:
        from blender_ops.take_solver import solve_take

        progress("retarget", 0, 1)
        solved = solve_take(snapshot, shown.joints, fps=output.fps or MODEL_FPS, mapping=mapping, scale=scale)
    return {"parsed": parsed, "output": shown, "raw": output, "solved": solved,
            "prefix": None if prefix is None else prefix[:len(prefix) - 1], "scale": scale}


def start_redo(context, index: int) -> Job:
    """Redo on action `index` of the selected take: that action drawn again at a new seed (the
    frames away from it kept, core's edit), as a new take; the selected one stays in the History."""
    settings = settings_of(context)
    settings.error = ""
    if SLOT.busy:
        raise UserError(f"GuidedMotion is still busy ({SLOT.kind or 'writing keys'}): wait for it to finish "
                        "or press Cancel, then press Redo again")
    if not len(settings.takes):
        raise UserError("Nothing to redo yet: press Generate first")
    take = settings.takes[min(max(settings.active_take, 0), len(settings.takes) - 1)]
    ranges = json.loads(take.action_ranges or "[]")
    if not 0 <= index < len(ranges):
        raise UserError(f"Take {take.number} has {len(ranges)} action(s): no action {index + 1} to redo"
                        if ranges else f"Take {take.number} does not say where its actions are: regenerate it first")
    target = take.target
    if target is None:
        raise UserError(f"The armature of take {take.number} is gone: pick the take's armature or generate again")
    held = HELD.get(take.action.name) if take.action is not None else None
    if held is None and take.continued:
        raise UserError("Redo of a continued take needs it from this Blender session (it holds the frames it "
                        "continued): use Continue from Playhead again")
    output = held["output"] if held else _output_from_record(take)
    prefix, scale = (held["prefix"], held["scale"]) if held else (None, None)
    new_seed = int(take.seed) + 1 + len(output.edits) + 1000 * (index + 1)
    config = backend_config(context)
    mapping = mapping_key(settings)
    from blender_ops.retarget import capture_rig

    snapshot = capture_rig(target, scene=context.scene)
    rig_line = rig_check(target, mapping, snapshot)[2]
    full_prefix = None if prefix is None else np.concatenate([prefix, output.joints[:1]])

    def work(progress, cancel):
        edited = SESSION.get(config).edit(output, index, seed=new_seed, progress=progress, cancel=cancel)
        return _solved_result(None, edited, full_prefix, scale, snapshot, mapping, progress)

    job = SLOT.start("redo", work, {
        "prompt": take.prompt, "seed": int(take.seed), "steps": json.loads(take.steps or "[]"),
        "target": target.name, "scene": context.scene.name, "variants": json.loads(take.variants or "{}"),
        "rig_line": rig_line, "loop": take.loop, "in_place": take.in_place, "continued": take.continued,
        "redo": (index, new_seed),
    })
    _show_running(settings, job)
    return job


def _output_from_record(take):
    """A GenerationOutput the backend can make again (Backend.edit) from the take's recorded request."""
    from blender_ops.backend_base import GenerationOutput

    record = json.loads(take.request or "{}")
    if not record.get("request"):
        why = ("was made before Redo existed" if "request" not in record else
               "used clips of your own, which are not kept with the file")
        raise UserError(f"Take {take.number} {why}, and this Blender session does not hold it: "
                        "regenerate it, then press Redo")
    request = dict(record["request"])
    request["steps"] = tuple(request.get("steps") or (50, 50, 50))
    if isinstance(request.get("variants"), dict):
        request["variants"] = {int(k): int(v) for k, v in request["variants"].items()}
    return GenerationOutput(joints=np.zeros((0, 22, 3), np.float32), lambdas=json.loads(take.lambdas or "[]"),
                            action_ranges=[tuple(r) for r in json.loads(take.action_ranges or "[]")],
                            seed=int(take.seed), request=request, edits=list(record.get("edits") or []),
                            loop=take.loop, in_place=take.in_place)


def _variants(settings) -> dict[int, int] | None:
    """{action index: variant} of the sampled local actions, None while every one is at variant 0
    (what a backend samples by default). Every sampled action is named, so raising one action's
    variant leaves the others on the sample they had."""
    picked = {i: int(a.variant) for i, a in enumerate(settings.actions) if a.clip_source == "SAMPLED"}
    return picked if any(picked.values()) else None


def start_resample(context, index: int):
    """Per-action Resample: the next variant of action `index`'s local action, then (when there is
    a take) a regenerate of the selected take with the same seed. Returns the job, or None when
    there is no take yet (the variant is used by the next Generate). A regenerate that cannot
    start, fails or is cancelled puts the action's variant back."""
    settings = settings_of(context)
    if not 0 <= index < len(settings.actions):
        raise UserError("No such action: parse the prompt first")
    item = settings.actions[index]
    before = (int(item.variant), item.clip_source)
    item.variant, item.clip_source = (before[0] + 1) % MAX_VARIANTS, "SAMPLED"
    if not len(settings.takes):
        settings.status = f"'{item.text or item.verb}' uses variant {item.variant} from the next Generate"
        return None
    try:
        job = start_generate(context, regenerate=True)
    except BaseException:
        item.variant, item.clip_source = before
        raise
    SLOT.context["resample"] = (index, *before)
    return job


def _undo_resample(settings, ctx):
    if "resample" in ctx:
        index, variant, source = ctx["resample"]
        if 0 <= index < len(settings.actions):
            settings.actions[index].variant, settings.actions[index].clip_source = variant, source


def take_name(prompt: str, number: int) -> str:
    """'GM walks forward then sits… #03': short enough for Blender's 63-byte names."""
    short = prompt.removeprefix("a person ").removeprefix("A person ")
    suffix = f" #{number:02d}"
    room = 60 - len("GM ") - len(suffix)
    if len(short.encode()) > room:
        while len(short.encode()) > room - 3:
            short = short[:-1]
        short = short.rstrip() + "..."
    return f"GM {short}{suffix}"


def finish_generate_steps(context, job: Job):
    """Apply a finished job in main-thread slices (armature, keys, history), yielding between them
    so the modal timer can let Blender redraw; returns (state, take). The keys go into a new Action
    a few bones per slice (retarget.TakeWriter, FINISH_SLICE_SECONDS each) and it is assigned in
    the last one. Esc before then, or a failure, leaves nothing: no armature, no Action, the
    timeline markers as they were."""
    settings = settings_of(context)
    state, ctx = job.state, SLOT.context
    SLOT.clear()
    SLOT.finishing = job  # the panel's Cancel (and a second Generate) see the key-writing ticks too
    try:
        return (yield from _apply_generation(context, job, settings, state, ctx))
    finally:
        if SLOT.finishing is job:
            SLOT.finishing = None


def _apply_generation(context, job: Job, settings, state, ctx):
    if state == CANCELLED:
        _undo_resample(settings, ctx)
        _show_done(settings, "Generation cancelled: nothing was changed")
        return state, None
    if state == FAILED:
        _undo_resample(settings, ctx)
        if _backend_suspect(job.error):
            SESSION.close()  # a crashed or confused backend: start afresh next time
        _fail(context, job.error, job.traceback)
        return state, None
    created = body = writer = None
    output = job.result["output"]
    scene = context.scene
    try:
        _check_cancel(job)  # Esc after the model finished, before the first slice
        target = bpy.data.objects.get(ctx["target"]) if ctx["target"] else None
        if ctx["target"] and target is None:
            raise UserError(f"The armature '{ctx['target']}' was deleted during the generation: pick another one")
        # Worked out before the scene changes: the keys land from scene.frame_start at the scene's rate.
        plan, marker_note = _marker_plan(scene, output, job.result["parsed"], settings) if settings.add_markers \
            else (None, "")
        solved = job.result["solved"]
        if target is None:
            from blender_ops.retarget import capture_rig

            # Rest pose fitted to this take's bone lengths, so the keyed armature replays it exactly;
            # a mannequin body on it, at the 3D cursor (beside what stands there)
            created, body = character.create(scene, output.joints)
            target = created
            yield from _tick(job)
            solved = yield from _solve_off_thread(capture_rig(created, scene=scene), output.joints,
                                                  output.fps or MODEL_FPS, job)
        from blender_ops.retarget import TakeWriter

        number = settings.take_counter + 1
        writer = TakeWriter(target, solved, take_name(ctx["prompt"], number), scene=scene,
                            set_frame_range=bool(settings.set_frame_range))
        while True:  # foreach_set only; the Action is assigned last
            previous = playing(target)  # what the rig plays until the last slice: the take's "before"
            if writer.step(FINISH_SLICE_SECONDS):
                break
            settings.status, settings.progress = "Writing keys", writer.progress
            yield from _tick(job)
        result = writer.result
    except BaseException as exc:
        if writer is not None:
            writer.discard()
        if created is not None:  # leave the scene as it was
            character.remove(created, body)
        _undo_resample(settings, ctx)
        if not isinstance(exc, Exception):  # the generator closed (GeneratorExit), KeyboardInterrupt
            raise
        if is_cancellation(exc):
            _show_done(settings, "Generation cancelled: nothing was changed")
            return CANCELLED, None
        _fail(context, exc, traceback.format_exc())
        return FAILED, None
    take = _record_take(context, settings, ctx, job, target, result, number, plan, marker_note, previous)
    if created is not None:  # the next Generate goes on this character, not on a new SMPL22.001
        settings.target = created
        character.frame_views(context, created)
    _show_done(settings, f"Take {number} ({take.label}): {take.n_frames / MODEL_FPS:.1f} s, "
                         f"keys in after {take.seconds:.1f} s")
    return DONE, take


def _check_cancel(job: Job):
    if job.cancel_event.is_set():
        from blender_ops.errors import GenerationCancelled

        raise GenerationCancelled("generation cancelled before the take was applied")


def _tick(job: Job):
    """Give the main thread back for one modal tick; an Esc meanwhile cancels the unapplied take."""
    yield
    _check_cancel(job)


def _backend_suspect(exc) -> bool:
    """Whether a failed job may have left the backend in a bad state (not the user's input or rig)."""
    from blender_ops.errors import MotionError, TargetError

    return not isinstance(exc, (UserError, TargetError, MotionError))


def _solve_off_thread(snapshot, joints, fps, job: Job):
    """solve_take on a helper thread, yielding (one modal tick each) until it is done."""
    from blender_ops.take_solver import solve_take

    box: dict = {}

    def run():
        try:
            box["solved"] = solve_take(snapshot, joints, fps=fps)
        except BaseException as exc:  # re-raised on the main thread, traceback attached
            box["error"] = exc

    thread = threading.Thread(target=run, name="guidedmotion-solve", daemon=True)
    thread.start()
    while thread.is_alive():
        yield from _tick(job)  # on Esc the thread's result is dropped
        thread.join(0.005)
    if "error" in box:
        raise box["error"]
    return box["solved"]


def finish_generate(context, job: Job):
    """All of finish_generate_steps at once (scripts, tests, execute)."""
    steps = finish_generate_steps(context, job)
    while True:
        try:
            next(steps)
        except StopIteration as stop:
            return stop.value


def _verbs(output, parsed, settings) -> list[str]:
    actions = output.actions or (parsed or {}).get("actions") or []
    if actions:
        return [a.get("verb") or a.get("text") or "action" for a in actions]
    return [a.verb or a.text or "action" for a in settings.actions]


def _marker_plan(scene, output, parsed, settings) -> tuple[list[tuple[str, int]] | None, str]:
    """(our markers for this take: one per action range, on the frames TakeWriter keys; a note).

    Ranges a backend got wrong cost the markers, not the take: (None, why), traceback on the console."""
    from blender_ops.markers import marker_plan, scene_fps

    ranges = list(output.action_ranges or [])
    if not ranges:
        return [], ""  # a backend that does not say where the actions are: the old markers go, none come
    try:
        return marker_plan(ranges, _verbs(output, parsed, settings)[:len(ranges)], frame_start=scene.frame_start,
                           fps=output.fps or MODEL_FPS, dst_fps=scene_fps(scene), n_frames=len(output.joints)), ""
    except ValueError as exc:
        return None, "No timeline markers: " + report_failure(exc, traceback.format_exc())


def _record_take(context, settings, ctx, job, target, result, number, plan, marker_note="", previous=(None, "")):
    """Bookkeeping after the keys are in (plain property writes, nothing here can fail on input).
    `previous`: (Action, slot identifier) the armature played before the take, for History > Delete."""
    output, parsed = job.result["output"], job.result["parsed"]
    action = result.action
    action[TAKE_TAG] = number
    settings.take_counter = number
    if parsed is not None:
        fill_actions(settings, ctx["prompt"], parsed["actions"], parsed.get("frames"), parsed.get("graph"))
    elif output.actions and settings.parsed_prompt == ctx["prompt"]:
        _update_known(settings, output.actions)
    take = settings.takes.add()
    take.name, take.number = action.name, number
    take.action, take.target = action, target
    if previous[0] is not None and previous[0] != action:
        take.previous_action, take.previous_slot = previous[0], previous[1] or ""
    # the take's real length (Auto asks the model for it), so a regeneration keeps it
    take.prompt, take.seed, take.n_frames = ctx["prompt"], ctx["seed"], len(output.joints)
    take.steps = json.dumps(ctx["steps"])
    take.lambdas = json.dumps([round(float(x), 4) for x in (output.lambdas or [])])
    take.variants = json.dumps({str(k): int(v) for k, v in (ctx.get("variants") or {}).items()})
    take.action_ranges = json.dumps([[int(s), int(e)] for s, e in (output.action_ranges or [])])
    take.seconds = time.perf_counter() - job.started  # click to keyframes
    take.label = take_label(ctx["seed"], _verbs(output, parsed, settings), output.lambdas or [])
    take.loop, take.in_place, take.continued = bool(ctx.get("loop")), bool(ctx.get("in_place")), \
        bool(ctx.get("continued"))
    raw = job.result.get("raw", output)
    if "redo" in ctx:
        k, new_seed = ctx["redo"]
        take.label = f"{take.label} · redo {k + 1} (seed {new_seed})"
    if take.continued:
        take.label = f"{take.label} · continued"
    take.request = json.dumps({"request": _plain_request(raw.request), "edits": list(raw.edits)})
    HELD[action.name] = {"output": raw, "prefix": job.result.get("prefix"), "scale": job.result.get("scale")}
    settings["active_take"] = len(settings.takes) - 1  # raw: the TakeWriter already assigned it
    if plan is not None:
        take.markers = json.dumps(plan)
        from blender_ops.markers import place_markers

        place_markers(context.scene, plan)
    notes = [unseen_note(settings), marker_note]
    notes += prompt_notes(settings, len(output.joints), output.action_ranges, _verbs(output, parsed, settings))
    if getattr(result, "mapping", None):
        from blender_ops.rig_presets import mapping_summary

        bones = [b.name for b in target.data.bones]
        notes.append(f"{target.name}: " + mapping_summary(bones, result.mapping, result.preset, result.held_bones))
    settings.info = "\n".join(n for n in notes if n)
    return take


def _plain_request(request: dict) -> dict | None:
    """generate's arguments as JSON (None where a part cannot be kept: user clips, a start motion)."""
    if not request or request.get("start_motion") is not None or request.get("local_actions"):
        return None
    out = {k: v for k, v in request.items() if k not in ("start_motion", "local_actions")}
    out["steps"] = [int(x) for x in out.get("steps") or (50, 50, 50)]
    if isinstance(out.get("variants"), dict):
        out["variants"] = {str(k): int(v) for k, v in out["variants"].items()}
    try:
        json.dumps(out)
    except (TypeError, ValueError):
        return None
    return out


def _planned_frames(settings, scene) -> int:
    """The take's length in model frames as the panel stands (Auto: the model's length for the prompt)."""
    try:
        return model_frames(settings, scene) or settings.parsed_frames
    except UserError:  # a duration the panel already says is wrong
        return settings.parsed_frames


def prompt_notes(settings, n_frames: int, ranges=None, verbs=()) -> list[str]:
    """The warnings of a parse or a take: the prompt cut at the parser's word limit, actions under 1 s."""
    notes = []
    if settings.parsed_truncated:
        notes.append(cut_note(settings.parsed_text, MAX_WORDS))
    notes.append(short_actions_note(len(settings.actions), int(n_frames or 0), MODEL_FPS, ranges, list(verbs)))
    return [n for n in notes if n]


def _update_known(settings, actions):
    for item, a in zip(settings.actions, actions):
        known = a.get("known")
        if known is not None:
            item.known = "YES" if known else "NO"


def unseen_note(settings) -> str:
    """The warning for the actions the model never saw that still use a sampled local action."""
    unseen = [item for item in settings.actions if item.known == "NO" and item.clip_source == "SAMPLED"]
    return "; ".join(unseen_text(item) for item in unseen)


# ---------------------------------------------------------------- polling and display

def poll_job(context) -> str:
    """Copy the running job's progress into the panel; returns the job's state."""
    job = SLOT.job
    if job is None:
        return DONE
    settings = settings_of(context)
    p = job.progress
    settings.progress = p.fraction
    verb = "Cancelling" if job.cancel_event.is_set() else SLOT.kind.capitalize()
    if " " in p.level:  # a phrase ("loading the model", the runtime's "downloading torch ..."): as it is
        step = f" {p.level}"
    else:
        step = f" level {p.level} {p.step}/{p.total}" if p.total and p.level else ""
    settings.status = f"{verb}:{step} ({job.elapsed:.1f} s)"
    return job.state


def cancel_job():
    SLOT.cancel()


def _show_running(settings, job):
    settings.busy, settings.progress = True, 0.0
    settings.status = f"{job.name.capitalize()}: starting"
    settings.info = ""


def _show_done(settings, text):
    settings.busy, settings.progress, settings.status = False, 0.0, text
