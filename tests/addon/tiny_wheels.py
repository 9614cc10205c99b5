"""What the Set up runtime tests install: tiny wheels written here, a package index served from this
machine's loopback (slow on request, to cancel a download half-way), pip's environment cut off from
the machine's pip.conf, and guidedmotion_addon/runtime.py loaded without Blender."""
from __future__ import annotations

import base64
import hashlib
import http.server
import importlib.util
import os
import socket
import sys
import threading
import time
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def load_runtime():
    """guidedmotion_addon/runtime.py as a module of its own: the add-on's package imports bpy, the
    install logic does not."""
    name = "gm_runtime_under_test"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "guidedmotion_addon" / "runtime.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # dataclasses look their module up while the class is made
        spec.loader.exec_module(module)
    return sys.modules[name]


def make_wheel(dest: Path, name: str, version: str, requires=(), init: str | None = None,
               blob: bytes = b"") -> Path:
    """A pure-Python wheel of package `name` (module `name`, VERSION inside); `blob`: a data file of
    those bytes to make it as large (or as compressible) as a test needs."""
    dest.mkdir(parents=True, exist_ok=True)
    dist = f"{name}-{version}.dist-info"
    files: dict[str, bytes] = {f"{name}/__init__.py": (init or f"VERSION = {version!r}\n").encode()}
    if blob:
        files[f"{name}/blob.bin"] = blob
    meta = f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n" + "".join(f"Requires-Dist: {r}\n" for r in requires)
    files[f"{dist}/METADATA"] = meta.encode()
    files[f"{dist}/WHEEL"] = b"Wheel-Version: 1.0\nGenerator: tiny_wheels\nRoot-Is-Purelib: true\nTag: py3-none-any\n"
    record = []
    for path, data in files.items():
        digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
        record.append(f"{path},sha256={digest},{len(data)}")
    files[f"{dist}/RECORD"] = ("\n".join(record + [f"{dist}/RECORD,,"]) + "\n").encode()
    path = dest / f"{name}-{version}-py3-none-any.whl"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name_in_zip, data in files.items():
            z.writestr(name_in_zip, data)
    return path


def pip_env(tmp: Path, **settings: str) -> dict:
    """An environment for pip with none of this machine's pip settings (PIP_CONFIG_FILE=os.devnull
    loads no pip.conf, no PIP_* variable but `settings`), no cache, and a home of its own."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PIP_")}
    home = tmp / "home"
    home.mkdir(exist_ok=True)
    env.update(HOME=str(home), PIP_CONFIG_FILE=os.devnull, PIP_NO_CACHE_DIR="1", PIP_DISABLE_PIP_VERSION_CHECK="1")
    env.update(settings)
    return env


def closed_port() -> int:
    """A loopback port nothing listens on (connection refused)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Index:
    """A PEP 503 simple index of `wheels` on 127.0.0.1. After `arm()`, the next download of a wheel sets
    `downloading` and then trickles (chunk bytes every `pause` s), so a test can cancel it half-way;
    `dropped` is set when the client hangs up before the last byte."""

    def __init__(self, wheels: list[Path], chunk: int = 32 * 1024, pause: float = 0.1):
        self.wheels = {w.name: w for w in wheels}
        self.chunk, self.pause = chunk, pause
        self.armed = threading.Event()
        self.downloading = threading.Event()
        self.dropped = threading.Event()
        self.sent_all = threading.Event()
        index = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def log_message(self, *_args):
                pass

            def _page(self, body: bytes, kind="text/html"):
                self.send_response(200)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                return body

            def _route(self):
                parts = [p for p in self.path.split("/") if p]
                if parts[:1] == ["simple"] and len(parts) == 2:
                    links = "".join(f'<a href="/files/{n}">{n}</a>\n' for n in index.wheels
                                    if n.split("-")[0].replace("_", "-") == parts[1])
                    if links:
                        return self._page(f"<html><body>{links}</body></html>".encode()), None
                if parts[:1] == ["simple"] and len(parts) == 1:
                    return self._page(b"<html><body></body></html>"), None
                if parts[:1] == ["files"] and len(parts) == 2 and parts[1] in index.wheels:
                    data = index.wheels[parts[1]].read_bytes()
                    self.send_response(200)
                    self.send_header("Content-Type", "application/octet-stream")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    return None, data
                self.send_response(404)
                self.send_header("Content-Length", "0")
                self.end_headers()
                return None, None

            def do_HEAD(self):
                self._route()

            def do_GET(self):
                page, data = self._route()
                if page is not None:
                    self.wfile.write(page)
                if data is None:
                    return
                if not index.armed.is_set():
                    self.wfile.write(data)
                    return
                index.downloading.set()
                try:
                    for start in range(0, len(data), index.chunk):
                        self.wfile.write(data[start:start + index.chunk])
                        self.wfile.flush()
                        time.sleep(index.pause)
                    index.sent_all.set()
                except (BrokenPipeError, ConnectionResetError):
                    index.dropped.set()

        self.server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/simple"
        self._thread = threading.Thread(target=self.server.serve_forever, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *_exc):
        self.server.shutdown()
        self.server.server_close()

    def arm(self):
        self.armed.set()
