"""bpy work without UI: armatures, retargeting, keyframes, export, model backends, batch."""
