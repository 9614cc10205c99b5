"""Errors blender_ops raises; each message says what went wrong and what to do about it."""
from __future__ import annotations

# The one cancellation class of the project (torch-free): core raises it, the worker client raises
# it for a cancelled request, the add-on recognises it by type.
from core.cancel import GenerationCancelled

__all__ = ["BlenderOpsError", "TargetError", "MotionError", "ExportError", "BackendError", "GenerationCancelled"]


class BlenderOpsError(Exception):
    """Base class: anything the batch script reports and exits non-zero on."""


class TargetError(BlenderOpsError):
    """The object to animate cannot take the motion (not an armature, no bone matches)."""


class MotionError(BlenderOpsError, ValueError):
    """The joint array is unusable (wrong shape, no frames, NaN)."""


class ExportError(BlenderOpsError):
    """Writing a take to a file failed (unknown format, unwritable folder, exporter error)."""


class BackendError(BlenderOpsError):
    """The model backend cannot run: missing package, dead or stuck worker, bad model folder.

    `details`: what a developer needs beyond the message (the worker's traceback); the add-on
    prints it to the system console."""

    def __init__(self, message: str = "", details: str = ""):
        super().__init__(message)
        self.details = details
