"""bpy work without UI: armatures, retargeting, keyframes, export, model backends, batch.

Usage (inside Blender or the bpy wheel; nothing here draws UI):

    from blender_ops.backend import get_backend            # "auto" | "inprocess" | "worker"
    from blender_ops.armature import create_smpl_armature
    from blender_ops.retarget import apply_motion
    from blender_ops.export import export_take

    backend = get_backend("auto", python=None, model_dir=None, device="auto")
    out = backend.generate("a person walks forward then sits down", seed=0,
                           progress=lambda level, step, total: ..., cancel=threading.Event())
    rig = create_smpl_armature("SMPL22", joints=out.joints)   # or any armature: Mixamo, Rigify, ...
    take = apply_motion(rig, out.joints, fps=out.fps, action_name="walk #01")
    take.action, take.unmapped_bones                          # new Action; bones left alone
    export_take(rig, "walk.bvh")                               # "bvh" | "fbx" | "glb"
    backend.close()

Errors: blender_ops.errors (TargetError, MotionError, ExportError, BackendError, GenerationCancelled).
Backend calls are slow and blocking: run them off Blender's main thread (the add-on's job thread) and
do the bpy work on the main thread; apply_motion splits into capture_rig (main thread), take_solver.
solve_take (numpy, any thread) and write_take (main thread: the keys only). Headless: blender_ops/batch.py.
Modules: backend_base (the Backend interface both backends implement), backend / worker_client (where
the model runs; protocol in docs/WORKER_PROTOCOL.md), skeleton (SMPL-22 constants, axes), armature,
rig_presets (a view of core/motion/rigs.py, the one rig table), pose_solver and take_solver (numpy),
retarget, keyframes, markers (timeline markers per action), evaluate (read poses back), export,
take_render (Workbench strip), batch.
"""
