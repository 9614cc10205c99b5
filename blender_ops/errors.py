"""Errors blender_ops raises; each message says what went wrong and what to do about it."""
from __future__ import annotations


class BlenderOpsError(Exception):
    """Base class: anything the batch script reports and exits non-zero on."""


class TargetError(BlenderOpsError):
    """The object to animate cannot take the motion (not an armature, no bone matches)."""


class MotionError(BlenderOpsError, ValueError):
    """The joint array is unusable (wrong shape, no frames, NaN)."""


class ExportError(BlenderOpsError):
    """Writing a take to a file failed (unknown format, unwritable folder, exporter error)."""


class BackendError(BlenderOpsError):
    """The model backend cannot run: missing package, dead or stuck worker, bad model folder."""


class GenerationCancelled(BlenderOpsError):
    """The user cancelled a generation; nothing was changed."""
