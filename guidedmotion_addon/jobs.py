"""Background jobs: run a slow call (parse, generate, check) on a thread so Blender's UI stays live.

bpy-free on purpose: the thread never touches Blender data. The main thread polls the job from a
modal operator's timer and applies the result itself (bpy is not thread-safe). A cancellation is
core.cancel.GenerationCancelled (torch-free, so importable in Blender's own Python), matched by type.
"""
from __future__ import annotations

import threading
import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable

RUNNING, DONE, FAILED, CANCELLED = "RUNNING", "DONE", "FAILED", "CANCELLED"


@dataclass
class Progress:
    level: str = ""
    step: int = 0
    total: int = 0

    @property
    def fraction(self) -> float:
        return self.step / self.total if self.total else 0.0


class Job:
    """One call of `fn(progress, cancel)` on a daemon thread.

    `progress(level, step, total)` may be called from the thread; `cancel` is a threading.Event the
    callee should watch. The job's outcome is read with `state`, `result` and `error` once `done`.
    """

    def __init__(self, name: str, fn: Callable[[Callable, threading.Event], Any]):
        self.name = name
        self._fn = fn
        self.cancel_event = threading.Event()
        self._lock = threading.Lock()
        self._progress = Progress()
        self._state = RUNNING
        self.result: Any = None
        self.error: BaseException | None = None
        self.traceback = ""
        self.started = 0.0
        self.finished = 0.0
        self._thread = threading.Thread(target=self._run, name=f"guidedmotion-{name}", daemon=True)

    def start(self) -> "Job":
        self.started = time.perf_counter()
        self._thread.start()
        return self

    def _report(self, level="", step=0, total=0, *_ignored):
        if isinstance(level, float) and not total:  # a bare fraction
            level, step, total = "", int(round(level * 100)), 100
        with self._lock:
            self._progress = Progress(str(level), int(step), int(total))

    def _run(self):
        try:
            result = self._fn(self._report, self.cancel_event)
        except BaseException as exc:  # the main thread decides how to show it
            state = CANCELLED if self.cancel_event.is_set() or is_cancellation(exc) else FAILED
            with self._lock:
                self.error, self._state = exc, state
                self.traceback = traceback.format_exc()  # printed by the main thread when it shows the error
        else:
            with self._lock:
                self.result = result
                self._state = CANCELLED if self.cancel_event.is_set() else DONE
        self.finished = time.perf_counter()

    def cancel(self):
        self.cancel_event.set()

    @property
    def state(self) -> str:
        with self._lock:
            return self._state

    @property
    def done(self) -> bool:
        return self.state != RUNNING

    @property
    def progress(self) -> Progress:
        with self._lock:
            return self._progress

    @property
    def elapsed(self) -> float:
        end = self.finished or time.perf_counter()
        return end - self.started if self.started else 0.0

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the job ends (scripts and tests only; the UI polls instead)."""
        self._thread.join(timeout)
        return self.done


def is_cancellation(exc: BaseException) -> bool:
    """Whether `exc` is core.cancel.GenerationCancelled (or a subclass): by type, never by name."""
    try:  # imported when a job fails, not at registration (the add-on registers without the core)
        from core.cancel import GenerationCancelled
    except ImportError:
        return False
    return isinstance(exc, GenerationCancelled)


class JobSlot:
    """The one job the add-on runs at a time (one backend, one model in memory)."""

    def __init__(self):
        self.job: Job | None = None
        self.kind = ""  # "parse" | "generate" | "regenerate" | "check"
        self.context: dict = {}  # what the finishing step needs, captured at start
        # a generation whose keys are still going in over several ticks (the slot is cleared by then)
        self.finishing: Job | None = None

    @property
    def busy(self) -> bool:
        return (self.job is not None and not self.job.done) or self.finishing is not None

    def start(self, kind: str, fn, context: dict | None = None) -> Job:
        if self.busy:
            raise RuntimeError(f"GuidedMotion is still busy ({self.kind}); wait for it or press Cancel")
        self.kind, self.context = kind, dict(context or {})
        self.job = Job(kind, fn).start()
        return self.job

    def clear(self):
        self.job, self.kind, self.context, self.finishing = None, "", {}, None

    def cancel(self, wait: float = 0.0):
        if self.finishing is not None:  # its next slice drops the unassigned take
            self.finishing.cancel()
        if self.job is not None:
            self.job.cancel()
            if wait:
                self.job.wait(wait)


SLOT = JobSlot()
