"""Headless batch generation: one take per prompt, written to a folder.

    blender -b --factory-startup --python-exit-code 1 --python blender_ops/batch.py -- \\
        --prompt "a person walks forward then sits down" --out out/ --blend --bvh
    blender -b scene.blend --python-exit-code 1 --python blender_ops/batch.py -- \\
        --armature Rig --prompt "a person waves" --out out/ --blend          (a user's file)
    .venv/bin/python blender_ops/batch.py --prompt "..." --out out/ --fbx      (the bpy wheel)

Options (after `--` under Blender): --prompt TEXT (repeatable) | --prompts FILE (one per line,
'#' comments), --lambda VERB=W or INDEX=W (repeatable), --clip VERB=FILE.bvh or INDEX=FILE.bvh
(a reference clip guiding that action, repeatable), --seed N, --frames N | --seconds S (1 to 60;
past 9.8 s the take is made window by window), --loop (the take ends in its first pose), --in-place
(the pelvis stays put), --continue-from ACTION (an Action of the .blend on --armature: each take
continues it, in a new Action holding its frames and the new ones; not with --loop), --steps 50,50,50,
--model DIR, --backend auto|inprocess|worker, --python PATH (worker Python), --device auto|cpu|cuda,
--scene FILE.blend (open it first; or give the .blend to Blender itself), --armature OBJECT (alias
--target: animate that rig instead of a new SMPL-22 armature per take), --mapping FILE.json | PRESET
| names ({"pelvis": "Hips", ...} bone names for the SMPL joints, or a rig of core.motion.rigs),
--reference auto|rest|pose (the pose the rig is solved from; auto takes the first frame of its
Action when the rest pose is a BVH bind pose), --fps N (scene frame rate; keys are resampled from
the model's 20 fps), --out DIR (required), --blend (takes.blend), --bvh, --fbx, --glb (Blender's
exporters, one file per take), --png (a strip of frames per take: Workbench where this Blender can
render, with a frame from the middle of each action's range, else the matplotlib stick figures of
core.render_preview; --png-renderer forces one).

A new scene holds only what the takes need: their armatures, Actions and a camera framing them (no
factory cube or light). On a user's file (--scene, or a .blend opened by Blender) the batch adds
Actions to --armature and changes nothing else: not the frame range, not the selection, no camera.
Progress goes to stdout (the blender_ops.batch logger, core.log.setup_console), with a warning for
every action the model was not trained on; takes.json lists what was written (per take: the frames of each action, the unseen actions).
Any failure prints "error: ..." and exits non-zero (1; 2 for bad arguments), leaving the scene as
it was and saving nothing for it.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import re
import sys
import time
from pathlib import Path

import numpy as np

_ROOT = Path(__file__).resolve().parents[1]
MAX_SECONDS = 60.0  # core.pipeline.MAX_TAKE_FRAMES at 20 fps (not imported: it pulls in torch)
# Run as a script, this folder is sys.path[0]; its module names must not shadow anything.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _ROOT / "blender_ops"]
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))
# Named, not __name__: run as a script this module is __main__, outside the blender_ops logger.
_log = logging.getLogger("blender_ops.batch")


class BatchError(Exception):
    """A problem with the arguments or the output folder (exit code 2)."""


def script_args(argv: list[str]) -> list[str]:
    """The arguments meant for this script: everything after `--` (Blender's own come before)."""
    return argv[argv.index("--") + 1:] if "--" in argv else argv[1:]


def parse_lambdas(items: list[str]) -> dict | None:
    from core.lambda_args import parse_lambda_items

    try:
        return parse_lambda_items(items) or None
    except ValueError as exc:
        raise BatchError(str(exc)) from None


def parse_steps(text: str) -> tuple[int, int, int]:
    try:
        steps = tuple(int(s) for s in text.split(","))
    except ValueError:
        steps = ()
    if len(steps) != 3 or min(steps) < 1:
        raise BatchError(f"--steps wants three positive step counts like 50,50,50; got {text!r}")
    return steps


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="blender_ops/batch.py", description="GuidedMotion headless batch generation")
    ap.add_argument("--prompt", action="append", default=[], help="a description (repeatable)")
    ap.add_argument("--prompts", type=Path, help="a text file with one description per line")
    ap.add_argument("--lambda", dest="lambdas", action="append", default=[], metavar="VERB=W")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frames", type=int, default=None, help="frames at 20 fps (default: the model's choice)")
    ap.add_argument("--seconds", type=float, default=None,
                    help="the take's length in seconds, 1 to 60 (past 9.8 s it is made window by window)")
    ap.add_argument("--continue-from", dest="continue_from", default=None, metavar="ACTION",
                    help="an Action of the .blend on --armature: each take continues its motion (a new Action "
                         "holds its frames and the new ones; ACTION is not changed)")
    ap.add_argument("--loop", action="store_true", help="the take ends in the pose it starts with (a cycle)")
    ap.add_argument("--in-place", dest="in_place", action="store_true",
                    help="the pelvis stays where it starts on the floor")
    ap.add_argument("--steps", default="50,50,50")
    ap.add_argument("--model", default=None, help="model folder (default models/default)")
    ap.add_argument("--backend", default="auto", choices=["auto", "inprocess", "worker"])
    ap.add_argument("--python", default=None, help="the worker's Python (default .venv/bin/python)")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--clip", action="append", default=[], metavar="VERB=FILE.bvh",
                    help="a reference clip for an action (by verb or index), repeatable")
    ap.add_argument("--scene", type=Path, default=None, help="a .blend to open first")
    ap.add_argument("--armature", "--target", dest="target", default=None,
                    help="armature to animate (default: a new SMPL-22 armature per take)")
    ap.add_argument("--mapping", default="auto", help="FILE.json {smpl joint: bone}, a rig preset, or 'names'")
    ap.add_argument("--reference", default="auto", choices=["auto", "rest", "pose"])
    ap.add_argument("--png-renderer", default="auto", choices=["auto", "workbench", "sticks"])
    ap.add_argument("--fps", type=int, default=None, help="scene frame rate")
    ap.add_argument("--foot-lock", action=argparse.BooleanOptionalAction, default=True,
                    help="hold each stance foot in place by bending its leg (default on; --no-foot-lock keys the "
                         "decoder's own output)")
    # core.models.config.PLACEMENTS, not imported: it pulls in torch, which Blender's Python may lack
    ap.add_argument("--placement", default=None, choices=["whole", "timed"],
                    help="where an action's λ pulls: the whole take, or only its own stretch in prompt order "
                         "(timed: raising a later action keeps the earlier ones; default: the model's setting)")
    ap.add_argument("--out", type=Path, required=True)
    for flag in ("blend", "bvh", "fbx", "glb", "png"):
        ap.add_argument(f"--{flag}", action="store_true")
    return ap


def read_prompts(args) -> list[str]:
    prompts = [p.strip() for p in args.prompt if p.strip()]
    if args.prompts is not None:
        try:
            lines = args.prompts.read_text(encoding="utf-8").splitlines()
        except OSError as exc:
            raise BatchError(f"cannot read --prompts {args.prompts}: {exc.strerror}") from None
        prompts += [ln.strip() for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
    if not prompts:
        raise BatchError("no prompt: give --prompt \"a person walks forward\" or --prompts FILE")
    return prompts


def check_out_dir(out: Path) -> Path:
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".guidedmotion-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise BatchError(f"cannot write to the output folder {out}: {exc.strerror or exc}; choose a writable --out") \
            from None
    return out


def slug(text: str, n: int = 40) -> str:
    s = re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_")
    return s[:n].rstrip("_") or "take"


def action_name(prompt: str, number: int) -> str:
    """'walks forward then sits down #01': prompt + take number, within Blender's 63-byte names."""
    short = re.sub(r"^(a|the) (person|man|woman|human)\s+", "", prompt.strip(), flags=re.I)
    suffix = f" #{number:02d}"
    while len((short + suffix).encode()) > 63:
        short = short[:-1]
    return short.rstrip() + suffix


def _progress_printer(index: int, total: int):
    last = {}

    def report(level, step, steps):
        # one line per level at 0/25/50/75/100 %: readable in a CI log
        quarter = (4 * step) // max(steps, 1)
        if last.get(level) != quarter:
            last[level] = quarter
            _log.info(f"[{index}/{total}]   {level:<8} {step:>3}/{steps}")

    return report


def parse_clips(items: list[str]) -> dict:
    """{verb or action index: Path} from VERB=FILE.bvh / INDEX=FILE.bvh items (files must exist)."""
    clips: dict = {}
    for item in items:
        key, sep, file = item.partition("=")
        key, file = key.strip(), file.strip()
        if not sep or not key or not file:
            raise BatchError(f"--clip wants VERB=FILE.bvh or INDEX=FILE.bvh (e.g. jump=jump.bvh); got {item!r}")
        path = Path(file).expanduser()
        if not path.is_file():
            raise BatchError(f"--clip {item}: {path} not found; give the path of a BVH file")
        clips[int(key) if key.isdigit() else key] = path
    return clips


def load_clips(clips: dict) -> dict:
    """{key: joints (T, 22, 3) at 20 fps} read with core.motion.bvh; a file that fails says why."""
    from core.motion.bvh import load_bvh

    out = {}
    for key, path in clips.items():
        try:
            out[key] = load_bvh(path).joints
        except ValueError as exc:  # BVHError names the file and the reason
            raise BatchError(f"--clip {key}={path}: cannot use it as a reference clip: {exc}") from None
    return out


def parse_mapping(text: str):
    """--mapping: a JSON file of {smpl joint: bone}, or a rig preset / "names" / "auto"."""
    from blender_ops.rig_presets import PRESETS, load_mapping_file

    if text in ("auto", "names") or text in PRESETS:
        return text
    if text.lower().endswith(".json") or Path(text).expanduser().exists():
        try:
            return load_mapping_file(Path(text).expanduser())
        except ValueError as exc:
            raise BatchError(str(exc)) from None
    raise BatchError(f"--mapping {text!r} is neither a JSON file nor a rig: give FILE.json with "
                     f"{{\"pelvis\": \"Hips\", ...}}, 'auto', 'names' or one of {sorted(PRESETS)}")


def _clip_for(clips: dict, actions: list[dict]) -> dict:
    """{action index: --clip key} of the clips that name an action of this prompt (by verb or index)."""
    out = {}
    for key in clips:
        for i, a in enumerate(actions):
            if key == i or key == a["verb"] or key == a["verb"].replace(" ", "_"):
                out[i] = key
    return out


def _unseen(actions: list[dict], guided: dict) -> list[dict]:
    return [a for i, a in enumerate(actions) if a.get("known") is False and i not in guided]


def _scene_frames(ranges, start: int, src_fps: float, dst_fps: float) -> list[list[int]]:
    """Action ranges [s, e) in model frames -> [first, last] frames of the scene (inclusive)."""
    k = dst_fps / src_fps
    return [[start + int(round(s * k)), start + max(int(round(e * k)) - 1, int(round(s * k)))] for s, e in ranges]


def strip_frames(n: int, ranges=(), count: int = 5) -> list[int]:
    """Model frames for a take's picture strip: the first and last frame and the middle of each
    action's range (so every action of a sequence is in the picture), topped up with evenly spaced
    frames, each as far from those already chosen as possible, to at least `count`."""
    if n < 1:
        raise ValueError("strip_frames: a take has at least one frame")
    chosen = {0, n - 1} | {min(n - 1, max(0, (int(s) + int(e) - 1) // 2)) for s, e in ranges}
    candidates = sorted({int(round(k * (n - 1) / (4 * count))) for k in range(4 * count + 1)} - chosen)
    while len(chosen) < min(count, n) and candidates:
        best = max(candidates, key=lambda c: min(abs(c - x) for x in chosen))
        chosen.add(best)
        candidates.remove(best)
    return sorted(chosen)


def run(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    prompts = read_prompts(args)
    lambdas = parse_lambdas(args.lambdas)
    steps = parse_steps(args.steps)
    if args.frames is not None and args.frames < 1:
        raise BatchError(f"--frames {args.frames} would make a zero-length motion; give 1 or more frames")
    if args.seconds is not None:
        if args.frames is not None:
            raise BatchError("give --seconds or --frames, not both")
        if not 1.0 <= args.seconds <= MAX_SECONDS:
            raise BatchError(f"--seconds {args.seconds:g} is outside 1 to {MAX_SECONDS:g} s: give a length in that range")
        args.frames = int(round(args.seconds * 20))
    if args.continue_from is not None:
        if args.loop:
            raise BatchError("--loop cannot be combined with --continue-from: a loop ends on its own first frame, a "
                             "continued take starts on the action's last; drop one of them")
        if not args.target:
            raise BatchError(f"--continue-from {args.continue_from!r} needs --armature: the armature the Action "
                             "plays on")
    clips = parse_clips(args.clip)
    out = check_out_dir(args.out)
    mapping = parse_mapping(args.mapping)
    clip_joints = load_clips(clips)

    import bpy

    from blender_ops.armature import create_smpl_armature
    from blender_ops.backend import get_backend
    from blender_ops.errors import MotionError
    from blender_ops.export import export_take
    from blender_ops.retarget import capture_rig, check_target, write_take
    from blender_ops.rig_presets import mapping_summary
    from blender_ops.take_solver import solve_take

    if args.scene is not None:
        if not args.scene.is_file():
            raise BatchError(f"--scene {args.scene} not found")
        bpy.ops.wm.open_mainfile(filepath=str(args.scene))
    user_file = bool(bpy.data.filepath)  # a user's .blend: add Actions, change nothing else
    if not user_file:
        bpy.ops.wm.read_factory_settings(use_empty=True)  # a new scene holds only the takes
    scene = bpy.context.scene
    if args.fps:
        scene.render.fps, scene.render.fps_base = args.fps, 1.0
    target = None
    if args.target:
        target = bpy.data.objects.get(args.target)
        if target is None:
            flag = "--target" if "--target" in argv else "--armature"
            raise BatchError(f"{flag} {args.target!r} is not an object of the scene "
                             f"(objects: {sorted(o.name for o in bpy.data.objects)[:10]})")
        # a mesh or an unmappable rig fails now, not after the generation
        _, rest, joint_to_bone, preset = check_target(target, mapping)
        _log.info(f"rig {target.name!r}: {mapping_summary(rest.names, joint_to_bone, preset)}")
    start_motion = scale = None
    frame_start = None
    if args.continue_from is not None:
        start_motion, scale, frame_start = _read_action(target, args.continue_from, mapping, scene)
        _log.info(f"continuing {args.continue_from!r}: {len(start_motion)} model frames from scene frame {frame_start}")
    elif mapping != "auto":
        _log.info("(--mapping applies to --armature; the new SMPL-22 armatures need none)")
    renderer = None
    _log.info(f"GuidedMotion batch: Blender {bpy.app.version_string}, {len(prompts)} prompt(s) -> {out}")
    backend = get_backend(args.backend, python=args.python, model_dir=args.model, device=args.device)
    manifest, framed = [], []
    try:
        t0 = time.perf_counter()
        _log.info(f"backend: {backend.kind} ({backend.check().get('python', '')})")
        _log.info(f"backend ready in {time.perf_counter() - t0:.1f} s")
        for i, prompt in enumerate(prompts, 1):
            _log.info(f"[{i}/{len(prompts)}] {prompt!r} seed {args.seed}")
            t = time.perf_counter()
            parsed = backend.parse(prompt)
            actions = parsed["actions"]
            for note in prompt_warnings(parsed):
                _log.warning(f"  warning: {note}")
            clip_of = _clip_for(clips, actions)
            guided = {j: clip_joints[key] for j, key in clip_of.items()}
            idle = sorted(map(str, set(clips) - set(clip_of.values())))
            if idle:
                _log.info(f"  (--clip {', '.join(idle)} not in this prompt; its actions: "
                          f"{[a['verb'] for a in actions]})")
            unseen = _unseen(actions, guided)
            for a in unseen:
                _log.warning(f"  warning: {a['text']}: not in the training data; give it a reference clip with "
                             f"--clip {a['verb'].replace(' ', '_')}=FILE.bvh")
            result = backend.generate(prompt, lambdas=_lambdas_for(actions, lambdas), seed=args.seed,
                                      n_frames=args.frames, steps=steps, local_actions=guided or None,
                                      foot_lock=args.foot_lock, placement=args.placement,
                                      progress=_progress_printer(i, len(prompts)), start_motion=start_motion,
                                      loop=args.loop, in_place=args.in_place)
            if len(result.joints) == 0:
                raise MotionError(f"the model returned a zero-length motion for {prompt!r}")
            if start_motion is not None:  # the Action's frames, then the take from its last pose on
                head = len(start_motion) - 1
                result = dataclasses.replace(
                    result, joints=np.concatenate([start_motion[:head], result.joints]).astype(np.float32),
                    action_ranges=[(s + head, e + head) for s, e in result.action_ranges])
            rig, created = target, None
            if rig is None:
                rig = created = create_smpl_armature(f"GM_{slug(prompt, 24)}_{i:02d}", joints=result.joints)
                rig.location.x = 1.5 * (i - 1)  # takes side by side in takes.blend
            try:
                solved = solve_take(capture_rig(rig, reference=args.reference), result.joints, fps=result.fps,
                                    mapping=mapping if created is None else "auto", scale=scale)
                take = write_take(rig, solved, action_name(prompt, i), set_frame_range=not user_file,
                                  frame_start=frame_start)
            except Exception:
                if created is not None:
                    data = created.data
                    bpy.data.objects.remove(created, do_unlink=True)
                    bpy.data.armatures.remove(data)
                raise
            framed.append(solved.heads_world)
            ranges = getattr(result, "action_ranges", None) or []
            for note in short_action_warnings(ranges, [a.get("verb", "") for a in result.actions], result.fps):
                _log.warning(f"  warning: {note}")
            _log.info(f"  rig {rig.name!r}: "
                      + mapping_summary([b.name for b in rig.data.bones], take.mapping, take.preset, take.held_bones))
            entry = {"prompt": prompt, "seed": args.seed, "foot_lock": args.foot_lock, "loop": args.loop,
                     "in_place": args.in_place, "continue_from": args.continue_from,
                     "placement": result.placement, "action": take.action.name,
                     "object": rig.name, "frames": len(result.joints), "frame_start": take.frame_start, "frame_end": take.frame_end,
                     "lambdas": [float(x) for x in result.lambdas], "actions": result.actions,
                     "action_ranges": [[int(s), int(e)] for s, e in ranges],
                     "action_frames": _scene_frames(ranges, take.frame_start, result.fps, solved.scene_fps),
                     "unseen_actions": [a["verb"] for a in unseen],
                     "clips": {actions[j]["verb"]: str(clips[key]) for j, key in clip_of.items()},
                     "rig": take.preset, "reference": take.reference, "unmapped_bones": take.unmapped_bones,
                     "held_bones": take.held_bones, "files": {}}
            base = out / f"{i:02d}_{slug(prompt)}"
            for fmt in ("bvh", "fbx", "glb"):
                if getattr(args, fmt):
                    entry["files"][fmt] = export_take(rig, base.with_suffix("." + fmt), fmt).name
            if args.png:
                if renderer is None:
                    renderer = _pick_renderer(args.png_renderer)
                entry["files"]["png"] = _png(renderer, backend, rig, take, solved, result.joints, result.fps,
                                             base.with_suffix(".png"), prompt, ranges).name
                entry["png_renderer"] = renderer
            entry["seconds"] = round(time.perf_counter() - t, 3)
            manifest.append(entry)
            print(f"[{i}/{len(prompts)}] done: action {take.action.name!r} on {rig.name!r}, "
                  f"frames {take.frame_start}-{take.frame_end}, {entry['seconds']:.1f} s"
                  + (f", files {sorted(entry['files'].values())}" if entry["files"] else ""), flush=True)
        if not user_file and framed:
            from blender_ops.take_render import add_camera

            add_camera(scene, np.concatenate([f.reshape(-1, 3) for f in framed]))
        if args.blend:
            path = out / "takes.blend"
            bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False, copy=True)
            print(f"saved {path}", flush=True)
    finally:
        backend.close()
    (out / "takes.json").write_text(json.dumps({"blender": bpy.app.version_string, "takes": manifest}, indent=1))
    print(f"done: {len(manifest)} take(s) in {out}", flush=True)
    return 0


def _read_action(target, name: str, mapping, scene):
    """(joints (P, 22, 3), scale, first scene frame) of the Action `name` played on `target` over its
    frame range (blender_ops.readback); the armature's own animation is put back as it was."""
    import bpy

    from blender_ops import keyframes
    from blender_ops.errors import TargetError
    from blender_ops.readback import read_joints

    action = bpy.data.actions.get(name)
    if action is None:
        have = sorted(a.name for a in bpy.data.actions)
        raise BatchError(f"--continue-from {name!r}: no Action of that name in the file (its Actions: "
                         f"{have[:10] or 'none'})")
    ad = target.animation_data
    before = (ad.action, getattr(ad, "action_slot", None)) if ad is not None else None
    start, end = (float(f) for f in action.frame_range)
    try:
        slot = None
        if keyframes.LAYERED and getattr(action, "is_action_layered", False) and len(action.slots):
            slot = action.slots[0]
        keyframes.assign(target, action, slot)
        joints, scale = read_joints(target, frame_end=end, frame_start=int(start), scene=scene, mapping=mapping)
    except TargetError as exc:
        raise BatchError(f"--continue-from {name!r} on {target.name!r}: {exc}") from None
    finally:
        if before is None:
            target.animation_data_clear()
        else:
            target.animation_data.action = before[0]
            if before[1] is not None and keyframes.LAYERED:
                target.animation_data.action_slot = before[1]
    return joints, scale, int(start)


def prompt_warnings(parsed: dict) -> list[str]:
    """What the parse of a prompt warns about: the prompt cut at the parser's word limit (the
    graph's "truncated"; core.graph.clean.MAX_WORDS)."""
    graph = parsed.get("graph") or {}
    if not graph.get("truncated"):
        return []
    words = str(graph.get("text", "")).split()  # what the parser read (core.graph imports the parser: not here)
    return [f"the prompt is longer than the {len(words)} words the model reads: it stops at "
            f"'...{' '.join(words[-4:])}'; shorten it or split it into takes"]


def short_action_warnings(ranges, verbs, fps: float = 20) -> list[str]:
    """One warning per action that got under 1 s of the take ([start, end) model frames at `fps`)."""
    out = []
    for i, (s, e) in enumerate(ranges):
        if e - s < fps:
            name = verbs[i] if i < len(verbs) and verbs[i] else f"action {i + 1}"
            out.append(f"action {i + 1} ({name}) got {(e - s) / fps:.2f} s, under 1 s: give fewer actions "
                       "or a longer take (--frames)")
    if len(out) > 3:  # one line for the rest: a prompt of 30 actions does not fill the log with them
        out[3:] = [f"and {len(out) - 3} more action(s) under 1 s"]
    return out


def _lambdas_for(actions: list[dict], lambdas: dict | None) -> dict | None:
    """The --lambda weights that apply to this prompt: one --lambda list serves every prompt."""
    if not lambdas:
        return None
    verbs = {a["verb"] for a in actions}
    keep = {k: w for k, w in lambdas.items() if (k in verbs if isinstance(k, str) else k < len(actions))}
    dropped = sorted(map(str, set(lambdas) - set(keep)))
    if dropped:
        _log.info(f"  (--lambda {', '.join(dropped)} not in this prompt; its actions: {sorted(verbs)})")
    return keep or None


def _pick_renderer(choice: str) -> str:
    """"workbench" where this Blender renders headless (asked of a throwaway process), else "sticks"."""
    if choice != "auto":
        return choice
    from blender_ops.take_render import workbench_available

    ok = workbench_available()
    _log.info(f"--png: {'Workbench renders' if ok else 'no Workbench render here: stick figures'}")
    return "workbench" if ok else "sticks"


def _png(renderer: str, backend, rig, take, solved, joints, fps: float, path: Path, label: str,
         ranges=()) -> Path:
    if renderer == "workbench":
        from blender_ops.take_render import render_strip

        at = strip_frames(len(joints), ranges)  # model frames; the solver's FK is at the model's rate
        frames = [min(take.frame_start + int(round(f * solved.scene_fps / fps)), take.frame_end) for f in at]
        return render_strip(rig, path, frames, solved.heads_world[at])
    return _preview(backend, joints, path, label)


def _preview(backend, joints, path: Path, label: str) -> Path:
    try:
        import matplotlib  # noqa: F401
        import scipy  # noqa: F401  (core.motion's package import needs it)
    except ImportError:
        if hasattr(backend, "render_preview") and backend.kind == "worker":
            return backend.render_preview(joints, path, label=label)
        raise BatchError("--png needs matplotlib in this Python or the worker backend (--backend worker)") from None
    from core.render_preview import render_rows

    return Path(render_rows([joints], path, labels=[label]))


def main(argv: list[str] | None = None) -> int:
    from core.log import setup_console

    setup_console()  # progress on stdout with the takes written; errors on stderr
    argv = script_args(sys.argv if argv is None else argv)
    try:
        return run(argv)
    except BatchError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        return 2
    except SystemExit as exc:  # argparse: usage already printed
        return int(exc.code or 0)
    except Exception as exc:
        from blender_ops.errors import BlenderOpsError

        kind = "" if isinstance(exc, (BlenderOpsError, ValueError)) else f"{type(exc).__name__}: "
        print(f"error: {kind}{exc}", file=sys.stderr, flush=True)
        return 1


if __name__ == "__main__":
    code = main()
    if code:
        sys.exit(code)
