"""Where the add-on shows the log of core, blender_ops and the add-on (each module logs to
`logging.getLogger(__name__)`; core/log.py): records at INFO and above go to Blender's system
console and, one line each, to the operator reports of the panel's jobs (the status bar and the
Info editor). Records marked `extra={"console_only": True}` (a traceback whose one line the panel
already shows) stay on the console. Standard library only: registering must not import core."""
from __future__ import annotations

import collections
import logging
import os
import sys

# In a checkout core and blender_ops are top-level packages beside the add-on; in the extension zip
# they are its subpackages, so the add-on's own logger (bl_ext.<repo>.guidedmotion) holds all three.
if os.path.isdir(os.path.join(os.path.dirname(os.path.abspath(__file__)), "core")):
    PACKAGES = (__package__,)
else:
    PACKAGES = tuple(dict.fromkeys(("core", "blender_ops", "guidedmotion_addon", __package__)))
CONSOLE = "guidedmotion-console"  # core.log.CONSOLE: a command line's console handler has this name too


class ConsoleHandler(logging.Handler):
    """The message alone on sys.stderr as it is when the record comes (Blender's system console)."""

    def __init__(self, level: int = logging.INFO):
        super().__init__(level)
        self.name = CONSOLE

    def emit(self, record: logging.LogRecord) -> None:
        try:
            sys.stderr.write(self.format(record) + "\n")
            sys.stderr.flush()
        except Exception:
            self.handleError(record)


class PanelHandler(logging.Handler):
    """Keeps records for the operators' reports. Jobs log from their own threads and only the main
    thread may touch Blender's data, so records wait here until an operator drains them."""

    def __init__(self, level: int = logging.INFO, keep: int = 50):
        super().__init__(level)
        self._waiting: collections.deque = collections.deque(maxlen=keep)

    def emit(self, record: logging.LogRecord) -> None:
        if getattr(record, "console_only", False):
            return
        try:
            first = self.format(record).strip().split("\n", 1)[0]
        except Exception:
            self.handleError(record)
            return
        kind = "ERROR" if record.levelno >= logging.ERROR else "WARNING" if record.levelno >= logging.WARNING else "INFO"
        self._waiting.append((kind, first))

    def drain(self) -> list[tuple[str, str]]:
        """[(report type "INFO" | "WARNING" | "ERROR", one line)] logged since the last drain."""
        out = []
        while self._waiting:
            out.append(self._waiting.popleft())
        return out


PANEL = PanelHandler()
_installed: list[tuple[logging.Logger, logging.Handler]] = []


def install() -> None:
    """On registration: the panel handler, and a console handler unless a command line (a batch
    run inside Blender) has set up its own, on each package logger; their levels at least INFO."""
    remove()
    console = ConsoleHandler()
    for name in PACKAGES:
        logger = logging.getLogger(name)
        if logger.level == logging.NOTSET or logger.level > logging.INFO:
            logger.setLevel(logging.INFO)
        handlers = [PANEL] + ([] if any(h.name == CONSOLE for h in logger.handlers) else [console])
        for h in handlers:
            logger.addHandler(h)
            _installed.append((logger, h))


def remove() -> None:
    """On unregistration: take back what install() added."""
    while _installed:
        logger, h = _installed.pop()
        logger.removeHandler(h)
    PANEL.drain()


def report_to(operator) -> None:
    """Give `operator` (a bpy Operator) the records waiting since the last call, as its reports."""
    for kind, line in PANEL.drain():
        operator.report({kind}, line)
