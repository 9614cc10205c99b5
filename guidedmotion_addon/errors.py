"""Turning failures into sentences a user can act on."""
from __future__ import annotations


class UserError(Exception):
    """A problem with the user's input or setup; the message says what to do."""


def _user_facing_types() -> tuple[type, ...]:
    # Imported late: blender_ops.backend must not be needed just to register the add-on.
    types: list[type] = [UserError]
    try:
        from blender_ops.errors import BlenderOpsError  # BackendError, TargetError, MotionError, ...

        types.append(BlenderOpsError)
    except Exception:
        pass
    try:
        from core.motion.bvh import BVHError

        types.append(BVHError)
    except Exception:
        pass
    return tuple(types)


def user_message(exc: BaseException) -> str:
    if isinstance(exc, _user_facing_types()):
        return str(exc)
    if isinstance(exc, ModuleNotFoundError):
        return (f"Python package '{exc.name}' is missing in Blender's Python: choose the Worker backend "
                "in Preferences > Add-ons > GuidedMotion and point it at a Python with GuidedMotion's "
                "requirements (press Check to test it)")
    return f"Unexpected {type(exc).__name__}: {exc} (see the system console for details)"
