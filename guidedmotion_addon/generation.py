"""Start / poll / finish of the add-on's jobs (parse, generate, regenerate).

The operators only drive these (through driver.JobDriver): a modal operator ticks from its timer,
`execute` waits, and tests call them directly (background mode runs no modal handlers or timers).
Everything that touches bpy happens here on the main thread; the job thread only talks to the backend.
"""
from __future__ import annotations

import json
import time

import bpy

from . import clips
from .checks import precheck
from .errors import UserError, user_message
from .history import TAKE_TAG
from .jobs import CANCELLED, DONE, FAILED, SLOT, Job
from .properties import MODEL_FPS, STEP_PRESETS, model_frames
from .session import SESSION, config_from_context

MARKER_PREFIX = "GM: "


def settings_of(context):
    return context.scene.guidedmotion


# ---------------------------------------------------------------- input checks (main thread)

def _prompt(settings) -> str:
    prompt = " ".join(settings.prompt.split())
    if not prompt:
        raise UserError("Type a description of the motion first, e.g. 'a person walks forward then sits down'")
    return prompt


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


def backend_config(context):
    """The preferences' backend settings, with the problems visible up front turned into a UserError."""
    config = config_from_context(context)
    problems = precheck(config)
    if problems:
        raise UserError(problems[0])
    return config


def _lambdas(settings, prompt):
    """Slider values when the action list belongs to this prompt, else None (the GAT weights)."""
    if settings.parsed_prompt != prompt or not len(settings.actions):
        return None
    return [float(a.lam) if a.enabled else 0.0 for a in settings.actions]


def _fail(context, exc: BaseException) -> str:
    settings = settings_of(context)
    settings.error = user_message(exc)
    settings.status, settings.busy, settings.progress = "", False, 0.0
    return settings.error


# ---------------------------------------------------------------- parse

def start_parse(context) -> Job:
    settings = settings_of(context)
    settings.error = ""
    prompt = _prompt(settings)
    config = backend_config(context)

    def work(progress, cancel):
        progress("parse", 0, 1)
        parsed = SESSION.get(config).parse(prompt)
        if not parsed.get("actions"):
            raise _no_actions(prompt)
        return parsed

    job = SLOT.start("parse", work, {"prompt": prompt, "scene": context.scene.name})
    _show_running(settings, job)
    return job


def fill_actions(settings, prompt: str, actions: list[dict]):
    """One row (text, λ slider at the GAT weight, toggle, variant) per action of the graph."""
    settings.actions.clear()
    for a in actions:
        item = settings.actions.add()
        item.name = a.get("verb") or a.get("text", "")
        item.verb = a.get("verb", "")
        item.text = a.get("text", "")
        item.local_description = a.get("local_description", "")
        weight = float(a.get("weight", 1.0))
        item.gat_weight = weight
        item.lam = weight
    settings.active_action = 0
    settings.parsed_prompt = prompt


def finish_parse(context, job: Job):
    settings = settings_of(context)
    state, ctx = job.state, SLOT.context
    SLOT.clear()
    if state == DONE:
        fill_actions(settings, ctx["prompt"], job.result["actions"])
        _show_done(settings, f"Parsed {len(settings.actions)} action(s)")
    elif state == CANCELLED:
        _show_done(settings, "Parse cancelled")
    else:
        _fail(context, job.error)
    return state


# ---------------------------------------------------------------- generate / regenerate

def start_generate(context, regenerate: bool = False) -> Job:
    """Check the inputs and start a generation; the scene is not touched until `finish_generate`."""
    settings = settings_of(context)
    settings.error = ""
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
        prompt = _prompt(settings)
        seed = int(settings.seed)
        n_frames = model_frames(settings, context.scene)
        steps = STEP_PRESETS[settings.steps_preset]
        target = resolve_target(context, settings)
    lambdas = _lambdas(settings, prompt)
    config = backend_config(context)
    references = clips.collect_references(settings) if lambdas is not None else {}
    variants = [int(a.variant) for a in settings.actions] if lambdas is not None else None

    def work(progress, cancel):
        backend = SESSION.get(config)
        parsed = None
        if lambdas is None:  # prompt not parsed yet: parse inside the job, sliders filled at the end
            parsed = backend.parse(prompt)
            if not parsed.get("actions"):
                raise _no_actions(prompt)
        local_actions = clips.load_references(references)
        kwargs = dict(lambdas=lambdas, seed=seed, n_frames=n_frames, steps=steps,
                      local_actions=local_actions or None, progress=progress, cancel=cancel)
        note = ""
        if variants and any(variants):
            if _accepts(backend.generate, "variants"):
                kwargs["variants"] = variants
            else:
                note = "This backend samples one variant per action: the variant numbers were not used"
        output = backend.generate(prompt, **kwargs)
        return {"parsed": parsed, "output": output, "note": note}

    job = SLOT.start("regenerate" if regenerate else "generate", work, {
        "prompt": prompt, "seed": seed, "n_frames": n_frames, "steps": list(steps),
        "target": target.name if target is not None else "", "scene": context.scene.name,
    })
    _show_running(settings, job)
    return job


def _accepts(fn, name: str) -> bool:
    import inspect

    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
    return name in params or any(p.kind is p.VAR_KEYWORD for p in params.values())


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
    so the modal timer can let Blender redraw; returns (state, take). Nothing is left on failure."""
    settings = settings_of(context)
    state, ctx = job.state, SLOT.context
    SLOT.clear()
    if state == CANCELLED:
        _show_done(settings, "Generation cancelled: nothing was changed")
        return state, None
    if state == FAILED:
        if not isinstance(job.error, UserError):
            SESSION.close()  # a crashed or confused backend: start afresh next time
        _fail(context, job.error)
        return state, None
    created = None
    try:
        target = bpy.data.objects.get(ctx["target"]) if ctx["target"] else None
        if ctx["target"] and target is None:
            raise UserError(f"The armature '{ctx['target']}' was deleted during the generation: pick another one")
        if target is None:
            from blender_ops.armature import create_smpl_armature

            # Rest pose fitted to this take's bone lengths, so the keyed armature replays it exactly.
            target = created = create_smpl_armature(name="SMPL22", collection=context.scene.collection,
                                                    joints=job.result["output"].joints)
            yield
        from blender_ops.retarget import apply_motion

        number = settings.take_counter + 1
        result = apply_motion(target, job.result["output"].joints, fps=MODEL_FPS,
                              action_name=take_name(ctx["prompt"], number))
        yield
        take = _record_take(context, settings, ctx, job, target, result, number)
    except Exception as exc:
        if created is not None:  # leave the scene as it was
            data = created.data
            bpy.data.objects.remove(created, do_unlink=True)
            if data is not None and data.users == 0:
                bpy.data.armatures.remove(data)
        _fail(context, exc)
        return FAILED, None
    _show_done(settings, f"{take.name}: {take.n_frames} frames in {take.seconds:.1f} s")
    return DONE, take


def finish_generate(context, job: Job):
    """All of finish_generate_steps at once (scripts, tests, execute)."""
    steps = finish_generate_steps(context, job)
    while True:
        try:
            next(steps)
        except StopIteration as stop:
            return stop.value


def _record_take(context, settings, ctx, job, target, result, number):
    output, parsed = job.result["output"], job.result["parsed"]
    action = result.action
    action[TAKE_TAG] = number
    settings.take_counter = number
    if parsed is not None:
        fill_actions(settings, ctx["prompt"], parsed["actions"])
    take = settings.takes.add()
    take.name, take.number = action.name, number
    take.action, take.target = action, target
    take.prompt, take.seed, take.n_frames = ctx["prompt"], ctx["seed"], ctx["n_frames"]
    take.steps = json.dumps(ctx["steps"])
    take.lambdas = json.dumps([round(float(x), 4) for x in (output.lambdas or [])])
    take.seconds = time.perf_counter() - job.started  # click to keyframes
    settings["active_take"] = len(settings.takes) - 1  # raw: apply_motion already assigned it
    if settings.add_markers:
        _mark_actions(context.scene, output)
    notes = [job.result.get("note", "")]
    if getattr(result, "unmapped_bones", None):
        notes.append(f"{len(result.unmapped_bones)} bone(s) of '{target.name}' had no SMPL joint and were left alone")
    settings.info = "; ".join(n for n in notes if n)
    return take


def _mark_actions(scene, output):
    """Timeline markers where each local action falls (when the backend says where)."""
    for marker in [m for m in scene.timeline_markers if m.name.startswith(MARKER_PREFIX)]:
        scene.timeline_markers.remove(marker)
    fps = scene.render.fps / scene.render.fps_base
    for action in output.actions or []:
        start = action.get("start") if isinstance(action, dict) else None
        if start is None:
            continue
        frame = scene.frame_start + int(round(float(start) * fps / MODEL_FPS))
        label = action.get("verb") or action.get("text") or "action"
        scene.timeline_markers.new(MARKER_PREFIX + label, frame=frame)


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
    step = f" level {p.level} {p.step}/{p.total}" if p.total and p.level else ""
    settings.status = f"{verb}:{step} ({job.elapsed:.1f} s)"
    return job.state


def cancel_job():
    if SLOT.job is not None:
        SLOT.job.cancel()


def _show_running(settings, job):
    settings.busy, settings.progress = True, 0.0
    settings.status = f"{job.name.capitalize()}: starting"
    settings.info = ""


def _show_done(settings, text):
    settings.busy, settings.progress, settings.status = False, 0.0, text
