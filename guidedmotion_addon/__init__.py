"""GuidedMotion for Blender: text to character animation with local-action guidance.

Panels, properties, operators and preferences only; the model runs behind `blender_ops.backend`
(in-process or in a worker process), imported lazily so this registers without torch.
"""
from __future__ import annotations

import bpy

from . import handlers, history, library, log, operators, panels, preferences, properties

_CLASSES = (
    *properties.CLASSES,
    *preferences.CLASSES,
    *operators.CLASSES,
    *history.CLASSES,
    *library.CLASSES,
    *panels.CLASSES,
)


def register():
    log.install()
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    properties.register_props()
    handlers.register()


def unregister():
    handlers.unregister()  # also stops a running job and closes the backend
    properties.unregister_props()
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
    log.remove()
