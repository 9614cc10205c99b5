"""The model worker: a persistent process serving GuidedMotionPipeline over stdin/stdout.

    python -m core.worker --model DIR --device auto

Blender's own Python has no torch, so the Blender side (blender_ops.worker_client) starts this
process from an environment that has it, keeps it warm and talks the protocol described in
docs/WORKER_PROTOCOL.md: each message is a 4-byte little-endian header length, a UTF-8 JSON
header, then the raw bytes of the arrays the header lists (little-endian float32, shape and dtype
in the header). The framing half of this module imports only the standard library (and numpy
when arrays are present), because the Blender side imports it too.
"""
from __future__ import annotations

import argparse
import importlib.util
import io
import json
import os
import queue
import struct
import sys
import threading
import time
import traceback

from core.lambda_args import action_dicts, action_keyed

PROTOCOL = 2  # 2: generate takes variants / n_variants / local_paths, returns action_ranges
MAX_HEADER = 16 * 1024 * 1024
REQUIRED = ("numpy", "torch", "safetensors", "transformers", "spacy")
MAX_HELD = 8  # results kept for `edit` requests (the oldest goes first)
_LEN = struct.Struct("<I")


class ProtocolError(RuntimeError):
    """The byte stream is not a well-formed message (truncated, oversized, bad JSON)."""


# ---------------------------------------------------------------------------------------- framing

def encode_message(header: dict, arrays: dict | None = None) -> bytes:
    """One message: header JSON (with an "arrays" list describing each array) + array bytes."""
    header = dict(header)
    blobs = []
    if arrays:
        import numpy as np

        specs = []
        for name, value in arrays.items():
            a = np.ascontiguousarray(value, dtype="<f4")
            specs.append({"name": name, "dtype": "<f4", "shape": list(a.shape), "nbytes": a.nbytes})
            blobs.append(a.tobytes())
        header["arrays"] = specs
    raw = json.dumps(header, separators=(",", ":"), allow_nan=False).encode("utf-8")
    return _LEN.pack(len(raw)) + raw + b"".join(blobs)


def _read_exact(stream, n: int) -> bytes:
    chunks, got = [], 0
    while got < n:
        chunk = stream.read(n - got)
        if not chunk:
            break
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


def read_message(stream):
    """(header, arrays) from a binary stream, or None at a clean end of stream."""
    head = _read_exact(stream, _LEN.size)
    if not head:
        return None
    if len(head) < _LEN.size:
        raise ProtocolError("stream ended inside a message length")
    (n,) = _LEN.unpack(head)
    if n > MAX_HEADER:
        raise ProtocolError(f"header of {n} bytes is larger than {MAX_HEADER}: not a worker message")
    raw = _read_exact(stream, n)
    if len(raw) < n:
        raise ProtocolError(f"stream ended inside a header ({len(raw)} of {n} bytes)")
    try:
        header = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProtocolError(f"header is not JSON: {exc}") from None
    if not isinstance(header, dict) or "type" not in header:
        raise ProtocolError("header must be a JSON object with a 'type'")
    arrays = {}
    for spec in header.pop("arrays", []):
        if spec.get("dtype") != "<f4":
            raise ProtocolError(f"array {spec.get('name')!r}: only little-endian float32 ('<f4') is used")
        data = _read_exact(stream, int(spec["nbytes"]))
        if len(data) < int(spec["nbytes"]):
            raise ProtocolError(f"stream ended inside array {spec['name']!r}")
        import numpy as np

        arrays[spec["name"]] = np.frombuffer(data, dtype="<f4").reshape(spec["shape"]).astype(np.float32)
    return header, arrays


# ------------------------------------------------------------------------------------------ server

def missing_packages() -> list[str]:
    return [m for m in REQUIRED if importlib.util.find_spec(m) is None]


class _Out:
    """Serialised writes to the protocol stream (the reader thread and the main loop both send)."""

    def __init__(self, stream):
        self._stream, self._lock = stream, threading.Lock()

    def send(self, header: dict, arrays: dict | None = None) -> None:
        data = encode_message(header, arrays)
        with self._lock:
            self._stream.write(data)
            self._stream.flush()


class Server:
    def __init__(self, out: _Out, model_dir: str | None, device: str):
        self.out, self.model_dir, self.device = out, model_dir, device
        self.pipe = None
        self.requests: queue.Queue = queue.Queue()
        self.cancels: dict = {}  # request id -> threading.Event
        self.lock = threading.Lock()
        self.held: dict = {}  # take id -> MotionResult, for `edit`
        self._take_ids = 0

    # Reads stdin on its own thread, so a cancel reaches a generation that is running.
    def read_loop(self, stream) -> None:
        try:
            while True:
                msg = read_message(stream)
                if msg is None:
                    break
                header, arrays = msg
                if header["type"] == "cancel":
                    with self.lock:
                        event = self.cancels.get(header.get("id"))
                    if event is not None:
                        event.set()
                    continue
                if header["type"] != "shutdown":
                    with self.lock:
                        self.cancels[header.get("id")] = threading.Event()
                self.requests.put((header, arrays))
                if header["type"] == "shutdown":
                    return
        except ProtocolError as exc:
            self.out.send({"type": "error", "id": None, "kind": "protocol", "message": str(exc)})
        self.requests.put(({"type": "shutdown"}, {}))  # stdin closed: the client is gone

    def load(self) -> dict:
        from core.pipeline import GuidedMotionPipeline

        t0 = time.perf_counter()
        self.pipe = GuidedMotionPipeline.from_pretrained(self.model_dir, device=self.device)
        return {"model": str(self.pipe.loaded.path) if hasattr(self.pipe.loaded, "path") else self.model_dir,
                "device": str(self.pipe.device), "load_seconds": round(time.perf_counter() - t0, 3)}

    def handle(self, header: dict, arrays: dict) -> None:
        rid, kind = header.get("id"), header["type"]
        with self.lock:
            cancel = self.cancels.get(rid) or threading.Event()
        try:
            if kind == "check":
                import torch

                self.out.send({"type": "result", "id": rid, "python": sys.executable,
                               "python_version": sys.version.split()[0], "torch": torch.__version__,
                               "cuda": bool(torch.cuda.is_available()), "core": True,
                               "model": self.info, "protocol": PROTOCOL, "pid": os.getpid()})
            elif kind == "parse":
                parsed = self.pipe.parse(header["text"])
                self.out.send({"type": "result", "id": rid,
                               "actions": action_dicts(parsed.graph, parsed.lambdas, parsed.known),
                               "graph": parsed.graph.to_dict(), "frames": parsed.n_frames})
            elif kind == "generate":
                self._generate(rid, header, arrays, cancel)
            elif kind == "edit":
                self._edit(rid, header, cancel)
            elif kind == "preview":  # a PNG strip for Blender Pythons without matplotlib
                from core.render_preview import render_rows

                path = render_rows([arrays["joints"]], header["path"], labels=[header.get("label", "")],
                                   fps=float(header.get("fps", 20)))
                self.out.send({"type": "result", "id": rid, "path": str(path)})
            elif kind == "encode":
                emb = self.pipe.text_encoder.encode_sentences(list(header["texts"]))
                self.out.send({"type": "result", "id": rid}, {"embeddings": emb.detach().cpu().numpy()})
            else:
                self.out.send({"type": "error", "id": rid, "kind": "protocol",
                               "message": f"unknown request type {kind!r}"})
        except Exception as exc:  # reported, the worker keeps serving
            name = type(exc).__name__
            self.out.send({"type": "error", "id": rid, "kind": "cancelled" if name == "GenerationCancelled" else name,
                           "message": str(exc) or name, "traceback": traceback.format_exc(limit=8)})
        finally:
            with self.lock:
                self.cancels.pop(rid, None)

    def _progress(self, rid):
        last = [0.0]

        def progress(level, step, total):
            now = time.monotonic()
            if step == total or now - last[0] > 0.05:  # at most ~20 messages a second
                last[0] = now
                self.out.send({"type": "progress", "id": rid, "level": level, "step": int(step), "total": int(total)})
        return progress

    def _send_result(self, rid, r, header) -> None:
        self._take_ids += 1
        take = f"w{os.getpid()}-{self._take_ids}"
        self.held[take] = r
        while len(self.held) > MAX_HELD:
            self.held.pop(next(iter(self.held)))
        request = r.request
        actions = action_dicts(r.graph, r.lambdas, self.pipe.known_verbs(r.graph))
        ranges = None if r.action_ranges is None else [[int(s), int(e)] for s, e in r.action_ranges]
        self.out.send({"type": "result", "id": rid, "lambdas": [float(x) for x in r.lambdas], "actions": actions,
                       "timings": {k: float(v) for k, v in r.timings.items()}, "seed": r.seed, "fps": r.fps,
                       "action_ranges": ranges, "variants": list(r.variants), "n_variants": r.n_variants,
                       "placement": r.placement, "take": take,
                       "loop": bool(getattr(request, "loop", False)),
                       "in_place": bool(getattr(request, "in_place", False)),
                       "continued": getattr(request, "start_motion", None) is not None},
                      {"joints": r.joints})

    def _edit(self, rid, header, cancel) -> None:
        held = self.held.get(header.get("take"))
        if held is None:
            self.out.send({"type": "error", "id": rid, "kind": "unknown_take",
                           "message": f"the worker does not hold take {header.get('take')!r} (restarted, or more "
                                      f"than {MAX_HELD} takes since): generate it again"})
            return
        lambdas = header.get("lambdas")
        if isinstance(lambdas, (dict, list)):
            lambdas = action_keyed(lambdas, "lambdas")
        action = header.get("action")
        if isinstance(action, bool) or not isinstance(action, int):
            raise ValueError(f"edit: action must be an action's index, got {action!r}")
        r = self.pipe.edit(held, action, lambdas=lambdas, seed=header.get("seed"),
                           callback=self._progress(rid), cancel=cancel.is_set)
        self._send_result(rid, r, header)

    def _generate(self, rid, header, arrays, cancel) -> None:
        progress = self._progress(rid)

        local = {int(k.split(":", 1)[1]): v for k, v in arrays.items() if k.startswith("local:")}
        for key, path in (action_keyed(header.get("local_paths"), "local_paths") or {}).items():
            if key in local:
                raise ValueError(f"local_paths: action {key} also has a local:{key} array; give one clip per action")
            local[key] = str(path)  # a .bvh the pipeline loads with load_bvh(path, rig="auto")
        r = self.pipe.generate(header["text"], lambdas=action_keyed(header.get("lambdas"), "lambdas"),
                               seed=int(header.get("seed", 0)), n_frames=header.get("n_frames"),
                               steps=tuple(header.get("steps", (50, 50, 50))), local_actions=local or None,
                               n_variants=header.get("n_variants") or 1, variant=header.get("variant"),
                               variants=action_keyed(header.get("variants"), "variants"),
                               ranges=bool(header.get("ranges", True)), foot_lock=bool(header.get("foot_lock", True)),
                               placement=header.get("placement"), start_motion=arrays.get("start_motion"),
                               loop=bool(header.get("loop", False)), in_place=bool(header.get("in_place", False)),
                               callback=progress, cancel=cancel.is_set)
        self._send_result(rid, r, header)

    def serve(self) -> int:
        while True:
            header, arrays = self.requests.get()
            if header["type"] == "shutdown":
                self.out.send({"type": "bye", "id": header.get("id")})
                return 0
            self.handle(header, arrays)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m core.worker", description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=None, help="model folder (default: models/default)")
    ap.add_argument("--device", default="auto", help="auto | cpu | cuda")
    args = ap.parse_args(argv)
    # The protocol owns the real stdout; anything a library prints goes to stderr instead.
    proto_out = os.fdopen(os.dup(sys.stdout.fileno()), "wb", buffering=0)
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    sys.stdout = io.TextIOWrapper(os.fdopen(os.dup(sys.stderr.fileno()), "wb"), line_buffering=True)
    out = _Out(proto_out)
    out.send({"type": "hello", "protocol": PROTOCOL, "pid": os.getpid(), "python": sys.executable,
              "python_version": sys.version.split()[0]})
    missing = missing_packages()
    if missing:
        names = ", ".join(missing)
        verb = "is" if len(missing) == 1 else "are"
        out.send({"type": "fatal", "kind": "missing_package", "missing": missing,
                  "message": f"{names} {verb} not installed in {sys.executable}: run scripts/bootstrap.sh "
                             f"(or point the worker Python at the project's .venv/bin/python)"})
        return 3
    server = Server(out, args.model, args.device)
    try:
        server.info = server.load()
    except Exception as exc:
        out.send({"type": "fatal", "kind": type(exc).__name__, "message": f"cannot load the model: {exc}",
                  "traceback": traceback.format_exc(limit=8)})
        return 4
    out.send({"type": "ready", **server.info})
    reader = threading.Thread(target=server.read_loop, args=(sys.stdin.buffer,), daemon=True)
    reader.start()
    return server.serve()


if __name__ == "__main__":
    code = main()
    sys.stderr.flush()
    # Skip interpreter teardown (seconds with torch loaded): the client has its "bye" already.
    os._exit(code)
