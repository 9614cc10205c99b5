"""One log for core, blender_ops and the add-on: every library module logs to
`logging.getLogger(__name__)`, so its records land under the "core", "blender_ops" or
"guidedmotion_addon" logger, and library code never prints. Nothing is shown until someone asks:
a command line calls `setup_console()` (its progress lines then read as the prints they replace
did), the add-on installs its own handlers on registration (guidedmotion_addon/log.py), and other
programs configure `logging` as they like. Standard library only: Blender's Python imports it."""
from __future__ import annotations

import logging
import sys

PACKAGES = ("core", "blender_ops", "guidedmotion_addon")
CONSOLE = "guidedmotion-console"  # the name of the one console handler (the add-on's uses it too)


class ConsoleHandler(logging.Handler):
    """Each record's message alone on sys.stdout or sys.stderr, looked up when the record comes, so
    a stream replaced later (a test's captured output, Blender's console) still gets it."""

    def __init__(self, stream: str = "stdout", level: int = logging.INFO):
        super().__init__(level)
        self.name, self.stream = CONSOLE, stream

    def emit(self, record: logging.LogRecord) -> None:
        try:
            out = getattr(sys, self.stream)
            out.write(self.format(record) + "\n")
            out.flush()
        except Exception:
            self.handleError(record)


def setup_console(stream: str = "stdout", level: int = logging.INFO) -> ConsoleHandler:
    """Show the packages' records at `level` and above on the console, one bare line each.
    `stream`: "stdout" (where the command lines' progress has always gone) or "stderr" (for a
    command whose stdout is a table). Calling it again replaces the handler, so a process that runs
    several commands (tests) shows each one's lines once, on that command's stream."""
    if stream not in ("stdout", "stderr"):
        raise ValueError(f"stream must be 'stdout' or 'stderr', got {stream!r}")
    handler = ConsoleHandler(stream, level)
    for name in PACKAGES:
        logger = logging.getLogger(name)
        for old in [h for h in logger.handlers if h.name == CONSOLE]:
            logger.removeHandler(old)
        logger.addHandler(handler)
        logger.setLevel(level)
    return handler
