"""App handlers: a file load stops the running job (its scene goes away); quitting closes the backend."""
from __future__ import annotations

import bpy
from bpy.app.handlers import persistent

from .jobs import SLOT
from .session import SESSION


@persistent
def _on_load_pre(*_args):
    SLOT.cancel(wait=5.0)
    SLOT.clear()


def register():
    if _on_load_pre not in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.append(_on_load_pre)


def unregister():
    while _on_load_pre in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_on_load_pre)
    SLOT.cancel(wait=5.0)
    SLOT.clear()
    SESSION.close()
