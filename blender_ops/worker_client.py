"""The Blender side of the worker backend: starts `python -m core.worker`, keeps it warm, talks
the protocol of docs/WORKER_PROTOCOL.md and turns every failure into a BackendError.

Nothing here blocks without a deadline: a reader thread moves the worker's replies into a queue,
another drains its stderr (kept for error messages), and every wait has a timeout after which
the worker is killed. The add-on calls generate() from a job thread and polls that job from a
timer, so Blender's main thread never waits on the worker.
"""
from __future__ import annotations

import collections
import itertools
import os
import queue
import subprocess
import sys
import threading
import time
import weakref
from pathlib import Path

import numpy as np

from core.lambda_args import action_lambda
from core.worker import PROTOCOL, ProtocolError, encode_message, read_message

from .backend_base import (ROOT, Backend, BackendError, GenerationCancelled, GenerationOutput, UnknownTake,
                           cancel_check, check_start_motion, resolve_model_dir, used_variants, variant_request)

_EOF = object()


def _wire_actions(actions) -> list[dict]:
    """The reply's actions with their "lambda" (a worker of this protocol before the name sends
    only "weight")."""
    return [{**a, "lambda": action_lambda(a)} for a in actions]


PREFERENCES = "Edit › Preferences › Add-ons › GuidedMotion"


def default_python() -> Path:
    """The checkout's .venv Python (scripts/bootstrap.sh): the worker's Python when no runtime is set up."""
    sub = ("Scripts", "python.exe") if os.name == "nt" else ("bin", "python")
    return ROOT / ".venv" / sub[0] / sub[1]


def choose_python(python=None, runtime=None, runtime_python=None) -> tuple[Path, tuple[Path, ...], str]:
    """(interpreter, folders for its PYTHONPATH after ROOT, where it came from) for the worker.

    python: a Worker Python the user set ("manual"); else runtime, the packages folder of the add-on's
    Set up runtime (guidedmotion_addon/runtime.py), on the Python that installed it ("runtime"):
    runtime_python (the Runtime Python preference: its compiled modules are for that interpreter only),
    or when None the Python running this code, Blender's own; else the checkout's .venv ("venv")."""
    if python:
        return Path(python).expanduser(), (), "manual"
    if runtime:
        return Path(runtime_python or sys.executable), (Path(runtime),), "runtime"
    return default_python(), (), "venv"


def _kill(proc: subprocess.Popen | None) -> None:
    if proc is not None and proc.poll() is None:
        proc.kill()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            pass


class WorkerBackend(Backend):
    kind = "worker"

    def __init__(self, python=None, model_dir=None, device: str = "auto", *, runtime=None, runtime_python=None,
                 start_timeout: float = 300.0, hello_timeout: float = 60.0, stall_timeout: float = 300.0,
                 cancel_grace: float = 15.0):
        """python: the worker's interpreter (None: automatic, choose_python); runtime: the add-on's runtime
        packages folder, used with runtime_python (None: this Python) when `python` is None. stall_timeout:
        longest silence (no progress, no reply) before the worker counts as stuck."""
        self.python, self.paths, self.source = choose_python(python, runtime, runtime_python)
        self.model_dir = resolve_model_dir(model_dir)
        self.device = device
        self.start_timeout, self.hello_timeout = start_timeout, hello_timeout
        self.stall_timeout, self.cancel_grace = stall_timeout, cancel_grace
        self._proc: subprocess.Popen | None = None
        self._inbox: queue.Queue = queue.Queue()
        self._stderr: collections.deque = collections.deque(maxlen=60)
        self._ids = itertools.count(1)
        self._lock = threading.Lock()  # one request at a time: the worker serves sequentially
        self.info: dict = {}
        self.last_pid: int | None = None
        self._stderr_thread: threading.Thread | None = None

    # ------------------------------------------------------------------------- process life
    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    @property
    def warm(self) -> bool:
        """Whether the model is loaded (a request now does not wait for the worker to start)."""
        return self.running and bool(self.info)

    def load(self) -> None:
        """Start the worker and wait until its model is loaded (what the first request would wait for)."""
        with self._lock:
            self._ensure()

    def _stderr_tail(self, n: int = 12) -> str:
        lines = [ln for ln in list(self._stderr)[-n:] if ln.strip()]
        return ("\n" + "\n".join(lines)) if lines else ""

    def _died(self, what: str) -> BackendError:
        proc, self._proc = self._proc, None
        if proc is None:  # close() got there first
            return BackendError(f"the worker was stopped because the backend was closed {what}".rstrip())
        code = proc.wait(5)
        if self._stderr_thread is not None:
            self._stderr_thread.join(2)  # its last words (a traceback) are what the user needs
        how = f"was killed by signal {-code}" if code is not None and code < 0 else f"exited with code {code}"
        return BackendError(f"the worker ({self.python}) {how} {what}; it restarts on the next request."
                            f"{self._stderr_tail()}")

    def environment(self) -> dict:
        """The worker's environment: ROOT (core's folder) and the runtime's packages on PYTHONPATH."""
        env = dict(os.environ)
        ours = [str(ROOT)] + [str(p) for p in self.paths]
        env["PYTHONPATH"] = os.pathsep.join(ours + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
        env["PYTHONUNBUFFERED"] = "1"
        for var in ("PYTHONHOME", "PYTHONSTARTUP"):  # Blender's own would break another interpreter
            env.pop(var, None)
        return env

    def _start(self) -> None:
        if self.source == "runtime" and not all(p.is_dir() for p in self.paths):
            raise BackendError(f"the runtime folder {self.paths[0]} is gone: press Set up runtime in {PREFERENCES}")
        if not self.python.is_file() or not os.access(self.python, os.X_OK):
            if self.source == "runtime":  # the Runtime Python it was set up with was removed since
                raise BackendError(f"the runtime's Python {self.python} is gone: set Runtime Python in {PREFERENCES} "
                                   "to a Python with pip and press Set up runtime again")
            if self.source == "venv":  # automatic, and neither a runtime nor a checkout's .venv
                raise BackendError(f"No runtime for the model yet: press Set up runtime in {PREFERENCES} (it "
                                   "installs torch and the model's other packages for Blender's Python), or set "
                                   "Worker Python there to a Python that has them")
            raise BackendError(f"worker Python {self.python} not found: run scripts/bootstrap.sh to make the "
                               "project's .venv, or set the worker Python to one with GuidedMotion installed")
        env = self.environment()
        cmd = [str(self.python), "-m", "core.worker", "--model", str(self.model_dir), "--device", self.device]
        try:
            proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    cwd=str(ROOT), env=env, start_new_session=True)
        except OSError as exc:
            raise BackendError(f"cannot start the worker {self.python}: {exc.strerror}") from None
        self._proc, self._inbox, self._stderr = proc, queue.Queue(), collections.deque(maxlen=60)
        self.last_pid = proc.pid
        weakref.finalize(self, _kill, proc)  # no orphan worker outlives its client
        threading.Thread(target=self._read_replies, args=(proc, self._inbox), daemon=True,
                         name="guidedmotion-worker-stdout").start()
        self._stderr_thread = threading.Thread(target=self._read_stderr, args=(proc, self._stderr), daemon=True,
                                               name="guidedmotion-worker-stderr")
        self._stderr_thread.start()
        hello = self._next(self.hello_timeout, "to start (no hello)")
        if hello.get("type") != "hello":
            raise self._fail(f"sent {hello.get('type')!r} instead of hello")
        if hello.get("protocol") != PROTOCOL:
            _kill(proc)
            self._proc = None
            raise BackendError(f"the worker speaks protocol {hello.get('protocol')} but this add-on speaks {PROTOCOL}: "
                               "update the project in the worker's environment (or the add-on) so they match")
        ready = self._next(self.start_timeout, "to load the model")
        if ready.get("type") == "fatal":
            self._died("")
            if self.source == "runtime" and ready.get("kind") == "missing_package":
                raise BackendError(f"the runtime in {self.paths[0]} lacks {', '.join(ready.get('missing') or [])}: "
                                   f"press Set up runtime in {PREFERENCES} again")
            raise BackendError(ready.get("message", "the worker could not start"))
        if ready.get("type") != "ready":
            raise self._fail(f"sent {ready.get('type')!r} instead of ready")
        self.info = {k: v for k, v in ready.items() if k != "type"}

    def _fail(self, what: str) -> BackendError:
        if self._proc is not None:
            _kill(self._proc)
        return self._died(f"after it {what}")

    @staticmethod
    def _read_replies(proc, inbox) -> None:
        try:
            while True:
                msg = read_message(proc.stdout)
                if msg is None:
                    break
                inbox.put(msg)
        except (ProtocolError, OSError, ValueError) as exc:
            inbox.put(({"type": "garbled", "message": str(exc)}, {}))
        inbox.put(_EOF)

    @staticmethod
    def _read_stderr(proc, sink) -> None:
        for raw in iter(proc.stderr.readline, b""):
            sink.append(raw.decode("utf-8", "replace").rstrip())

    def _next(self, timeout: float, waiting_for: str):
        """The next message header (arrays stashed in self._arrays); kills the worker on timeout."""
        try:
            msg = self._inbox.get(timeout=timeout)
        except queue.Empty:
            _kill(self._proc)
            raise self._died(f"after it took longer than {timeout:.0f} s {waiting_for}; it was stuck and was killed") \
                from None
        if msg is _EOF:
            raise self._died(f"while waiting for it {waiting_for}")
        header, self._arrays = msg
        if header.get("type") == "garbled":
            raise self._fail(f"sent a garbled message ({header['message']})")
        return header

    def _ensure(self) -> None:
        if not self.running:
            self._proc = None
            self._start()

    # ------------------------------------------------------------------------------ requests
    def _send(self, header: dict, arrays=None) -> None:
        try:
            self._proc.stdin.write(encode_message(header, arrays))
            self._proc.stdin.flush()
        except (BrokenPipeError, OSError, ValueError):
            raise self._died("before it took the request") from None

    def _request(self, header: dict, arrays=None, progress=None, cancel=None):
        should_stop = cancel_check(cancel)
        if should_stop is not None and should_stop():
            # Cancelled before it was sent: a short request could otherwise finish before the cancel lands.
            raise GenerationCancelled("generation cancelled before it started")
        with self._lock:
            self._ensure()
            rid = next(self._ids)
            self._send({**header, "id": rid}, arrays)
            try:
                return self._await(rid, header["type"], progress, cancel)
            except BaseException:
                # e.g. the progress callback raised: stop the worker's work on this request too
                if self.running:
                    try:
                        self._send({"type": "cancel", "id": rid})
                    except BackendError:
                        pass
                raise

    def _await(self, rid: int, what: str, progress, cancel):
        cancel_sent = None
        last_heard = time.monotonic()
        should_stop = cancel_check(cancel)
        while True:
            now = time.monotonic()
            if should_stop is not None and cancel_sent is None and should_stop():
                self._send({"type": "cancel", "id": rid})
                cancel_sent = now
            if cancel_sent is not None and now - cancel_sent > self.cancel_grace:
                _kill(self._proc)
                self._died("")
                raise GenerationCancelled("generation cancelled (the worker did not stop in time and was killed)")
            if now - last_heard > self.stall_timeout:
                _kill(self._proc)
                raise self._died(f"after {self.stall_timeout:.0f} s without a word (stuck); it was killed")
            try:
                msg = self._inbox.get(timeout=0.1)
            except queue.Empty:
                continue
            if msg is _EOF:
                raise self._died(f"during a {what} request")
            reply, arrays_in = msg
            last_heard = time.monotonic()
            if reply.get("type") == "garbled":
                raise self._fail(f"sent a garbled message ({reply['message']})")
            if reply.get("id") not in (rid, None):
                continue  # a late reply to a request that was given up on
            kind = reply.get("type")
            if kind == "progress":
                if progress is not None:
                    progress(reply.get("level", ""), int(reply.get("step", 0)), int(reply.get("total", 0)))
            elif kind == "result":
                return reply, arrays_in
            elif kind == "error":
                if reply.get("kind") == "cancelled":
                    raise GenerationCancelled("generation cancelled")
                if reply.get("kind") == "ValueError":
                    raise ValueError(reply.get("message", ""))
                if reply.get("kind") == "unknown_take":
                    raise UnknownTake(reply.get("message", ""))
                raise BackendError(f"the worker failed: {reply.get('kind')}: {reply.get('message')}",
                                   details=reply.get("traceback") or "")

    # ----------------------------------------------------------------------------- interface
    def check(self) -> dict:
        reply, _ = self._request({"type": "check"})
        return {"backend": self.kind, **{k: v for k, v in reply.items() if k not in ("type", "id")}}

    def parse(self, text: str) -> dict:
        reply, _ = self._request({"type": "parse", "text": text})
        return {"actions": _wire_actions(reply["actions"]), "graph": reply["graph"], "frames": reply.get("frames")}

    def generate(self, text, lambdas=None, seed=0, n_frames=None, steps=(50, 50, 50), local_actions=None,
                 n_variants=None, variants=None, foot_lock=True, placement=None, progress=None,
                 cancel=None, start_motion=None, loop=False, in_place=False) -> GenerationOutput:
        start = check_start_motion(start_motion, loop)
        request = dict(text=text, lambdas=lambdas, seed=seed, n_frames=n_frames, steps=tuple(steps),
                       local_actions=local_actions, n_variants=n_variants, variants=variants, foot_lock=foot_lock,
                       placement=placement, start_motion=start, loop=bool(loop), in_place=bool(in_place))
        picked, n_variants = variant_request(variants, n_variants)
        arrays = {f"local:{int(k)}": np.asarray(v, dtype=np.float32) for k, v in (local_actions or {}).items()}
        header = {"type": "generate", "text": text, "seed": int(seed), "steps": [int(s) for s in steps],
                  "n_frames": None if n_frames is None else int(n_frames), "n_variants": n_variants,
                  "foot_lock": bool(foot_lock)}
        if placement is not None:
            header["placement"] = str(placement)
        if picked is not None:
            header["variants"] = {str(k): v for k, v in picked.items()}
        if lambdas is not None:
            header["lambdas"] = ({str(k): float(v) for k, v in lambdas.items()} if isinstance(lambdas, dict)
                                 else [float(v) for v in lambdas])
        if loop:
            header["loop"] = True
        if in_place:
            header["in_place"] = True
        if start is not None:
            arrays["start_motion"] = start
        reply, arrays_in = self._request(header, arrays or None, progress, cancel)
        # a worker from before these fields would ignore them without a word
        for name, asked in (("loop", bool(loop)), ("in_place", bool(in_place)), ("continued", start is not None)):
            if asked and not reply.get(name):
                raise BackendError(f"the worker ignored {name.replace('_', ' ')}: it is older than this add-on; "
                                   "update the project in the worker's environment")
        out = self._output(reply, arrays_in, seed)
        out.request, out.loop, out.in_place = request, bool(loop), bool(in_place)
        return out

    def _edit(self, take_id, edit, progress=None, cancel=None) -> GenerationOutput:
        header = {"type": "edit", "take": take_id, "action": int(edit["action"])}
        if edit.get("seed") is not None:
            header["seed"] = int(edit["seed"])
        lambdas = edit.get("lambdas")
        if lambdas is not None:
            header["lambdas"] = ({str(k): float(v) for k, v in lambdas.items()} if isinstance(lambdas, dict)
                                 else [float(v) for v in lambdas] if isinstance(lambdas, list) else float(lambdas))
        try:
            reply, arrays_in = self._request(header, None, progress, cancel)
        except BackendError as exc:
            if "unknown request type 'edit'" in str(exc):
                raise BackendError("the worker cannot edit takes (Redo): it is older than this add-on; update the "
                                   "project in the worker's environment") from None
            raise
        return self._output(reply, arrays_in, 0)

    def _output(self, reply, arrays_in, seed) -> GenerationOutput:
        actions = _wire_actions(reply["actions"])
        return GenerationOutput(
            joints=arrays_in["joints"], lambdas=reply["lambdas"], actions=actions, timings=reply.get("timings", {}),
            action_ranges=[(int(s), int(e)) for s, e in reply.get("action_ranges") or []],
            local_actions=[arrays_in.get(f"local:{i}") for i in range(len(actions))],
            variants=used_variants(reply.get("variants")), seed=reply.get("seed", seed), fps=reply.get("fps", 20),
            placement=reply.get("placement", "whole"), take_id=str(reply.get("take") or ""))

    def render_preview(self, joints, path, label: str = "", fps: float = 20) -> Path:
        reply, _ = self._request({"type": "preview", "path": str(path), "label": label, "fps": fps},
                                 {"joints": np.asarray(joints, dtype=np.float32)})
        return Path(reply["path"])

    def encode_sentences(self, texts):
        _, arrays = self._request({"type": "encode", "texts": list(texts)})
        return arrays["embeddings"]

    def close(self, timeout: float = 5.0) -> None:
        """Stop the worker: politely when idle; a worker busy with another thread's request is killed
        (that request then fails with BackendError) rather than making the caller wait for it."""
        proc = self._proc
        if proc is None:
            return
        if not self._lock.acquire(timeout=0.5):
            _kill(proc)
            self._proc = None
            return
        try:
            if proc.poll() is None:
                try:
                    proc.stdin.write(encode_message({"type": "shutdown"}))
                    proc.stdin.flush()
                    proc.stdin.close()
                    proc.wait(timeout)
                except (OSError, ValueError, subprocess.TimeoutExpired):
                    _kill(proc)
            self._proc = None
        finally:
            self._lock.release()
