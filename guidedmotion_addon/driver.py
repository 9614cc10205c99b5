"""Driving a job to its end on the main thread: the modal operator's tick, reusable without a window."""
from __future__ import annotations

from . import checks, generation, library, setup_runtime
from .jobs import RUNNING, SLOT


class JobDriver:
    """What the modal operator does on each timer tick, callable without a window (background mode
    runs no modal handlers, so tests drive this directly): poll the job while it runs, then apply
    its result one main-thread slice per tick (a generation's keys: generation.FINISH_SLICE_SECONDS
    of F-curve writes per slice)."""

    def __init__(self, job, finish_steps):
        self.job = job
        self._finish_steps = finish_steps  # generator function (context, job) -> ... returns a state
        self._finishing = None

    def tick(self, context):
        """None while there is work left; the final state ("DONE", "FAILED", "CANCELLED") at the end."""
        if self._finishing is None:
            if generation.poll_job(context) == RUNNING:
                return None
            self._finishing = self._finish_steps(context, self.job)
        try:
            next(self._finishing)
        except StopIteration as stop:
            self._finishing = None
            return stop.value
        return None

    def escape(self):
        # While finishing, a generation drops its unassigned take at the next slice (scene as it was);
        # the other jobs finish in one slice, so it is ignored there.
        self.job.cancel()

    def run_out(self, context):
        """Finish whatever is left now (Blender is ending the modal)."""
        while (state := self.tick(context)) is None:
            if self._finishing is None:
                self.job.wait(1.0)
        return state


def one_slice(finish):
    """A finishing function as a one-slice generator function, for JobDriver."""
    def steps(context, job):
        return finish(context, job)
        yield  # noqa - unreachable: makes this a generator
    return steps


def generate_steps(context, job):
    state, _take = yield from generation.finish_generate_steps(context, job)
    return state


FINISH_STEPS = {
    "parse": one_slice(generation.finish_parse),
    "generate": generate_steps,
    "regenerate": generate_steps,
    "continue": generate_steps,
    "redo": generate_steps,
    "search": one_slice(library.finish_search),
    "check": one_slice(checks.finish_check),
    "runtime": one_slice(setup_runtime.finish_setup),
}


def run_to_end(context, job, timeout: float | None = None) -> str:
    """Scripts and tests: wait for the slot's job on this thread, then finish it as the modal would."""
    if not job.wait(timeout):
        job.cancel()
        job.wait(30)
    return JobDriver(job, FINISH_STEPS[SLOT.kind]).run_out(context)
