"""The one cancellation error of a generation, torch-free so that Blender's Python (no torch)
and the worker protocol can recognise it by type."""
from __future__ import annotations


class GenerationCancelled(RuntimeError):
    """Raised when the cancel flag is set during a generation."""
