"""Turning failures into sentences a user can act on: one line in the panel, the rest (a traceback,
a worker's last words) on the system console (stderr, through the log: guidedmotion_addon/log.py)
for whoever debugs it."""
from __future__ import annotations

import logging
import traceback as _traceback

_log = logging.getLogger(__name__)
CONSOLE_NOTE = "(traceback printed to the system console)"
PREFERENCES = "Edit › Preferences › Add-ons › GuidedMotion"
NO_MODEL = (f"No model installed yet: choose a Model Folder (the folder with config.json and the "
            f".safetensors files) in {PREFERENCES}")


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


def is_expected(exc: BaseException) -> bool:
    """A failure whose message is the whole story (bad input, setup): no traceback needed."""
    return isinstance(exc, _user_facing_types())


def user_message(exc: BaseException) -> str:
    if is_expected(exc):
        text = str(exc)
        if "no default model yet" in text:  # blender_ops.backend_base.resolve_model_dir on a first run
            return NO_MODEL
        return text
    if isinstance(exc, ModuleNotFoundError):
        return (f"Python package '{exc.name}' is missing in Blender's Python: choose the Worker backend "
                f"in {PREFERENCES} and point it at a Python with GuidedMotion's "
                "requirements (press Check to test it)")
    return f"Unexpected {type(exc).__name__}: {exc} {CONSOLE_NOTE}"


def report_failure(exc: BaseException, traceback_text: str = "", stream=None) -> str:
    """The one line the panel shows for `exc`; what the line leaves out goes to the system console
    (logged at ERROR, console only; written to `stream` instead when one is given).

    An unexpected failure gives its full traceback (`traceback_text` from the job thread, else
    the exception's own); an expected one only what its message does not hold (a worker's
    traceback in BackendError.details, the stderr tail after the first line)."""
    message = user_message(exc)
    first, _, rest = message.strip().partition("\n")
    extra = [rest.strip()] if rest.strip() else []
    if getattr(exc, "details", ""):
        extra.append(str(exc.details).rstrip())
    if not is_expected(exc) and not isinstance(exc, ModuleNotFoundError):
        extra.append((traceback_text or "".join(_traceback.format_exception(exc))).rstrip())
    if extra:
        text = "\n".join([f"GuidedMotion: {first}", *extra])
        if stream is not None:
            stream.write(text + "\n")
            stream.flush()
        else:  # console only: the panel and the operator's report show `first` already
            _log.error(text, extra={"console_only": True})
        if CONSOLE_NOTE not in first:
            first = f"{first} (details in the system console)"
    return first
