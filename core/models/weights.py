"""Weight files: atomic safetensors writes, checked loading, JSON writes. Used by inference
(core.models.io) and training (core.train) alike, so it imports neither."""
from __future__ import annotations

import json
import os
import struct
import tempfile
from pathlib import Path
from typing import Any, Mapping

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save


class WeightsError(ValueError):
    """A weight file does not fit the module it is loaded into."""



def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# mkstemp makes the file 0600; a written model or JSON gets the mode open() would give it
FILE_MODE = 0o666 & ~_umask()


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write to a temp file in the same folder, fsync, then rename over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), FILE_MODE)
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=False) + "\n").encode("utf-8"))


def _cpu_tensors(tensors: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    # safetensors refuses shared / non-contiguous storage: give it private contiguous copies.
    return {k: v.detach().to("cpu").contiguous().clone() for k, v in tensors.items()}


def _stable_safetensors(data: bytes) -> bytes:
    """The same safetensors file with its JSON header in sorted key order: safetensors writes the
    metadata in hash order, which changes from process to process, so the same weights gave
    different bytes on every export. The tensor data (and so every offset) is left as it is."""
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8:8 + n])
    text = json.dumps(header, sort_keys=True, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 8)  # the format pads the header to 8 bytes with spaces
    return struct.pack("<Q", len(text)) + text + data[8 + n:]


def save_weights(path: str | os.PathLike, tensors: Mapping[str, torch.Tensor] | torch.nn.Module,
                 metadata: Mapping[str, str] | None = None, dtype: torch.dtype | None = None) -> None:
    """Atomically save a module's state_dict (or a dict of tensors) as safetensors.
    ``dtype`` (e.g. torch.float16) casts floating tensors only."""
    if isinstance(tensors, torch.nn.Module):
        tensors = tensors.state_dict()
    out = _cpu_tensors(tensors)
    if dtype is not None:
        out = {k: (v.to(dtype) if v.is_floating_point() else v) for k, v in out.items()}
    data = save(out, metadata={str(k): str(v) for k, v in (metadata or {}).items()})
    atomic_write_bytes(path, _stable_safetensors(data))


def load_weights(path: str | os.PathLike, module: torch.nn.Module, *, prefix: str = "",
                 strict: bool = True, adapt=None) -> torch.nn.Module:
    """Load a safetensors file into ``module`` after checking names and shapes.

    ``prefix`` selects (and strips) keys such as ``"model."`` in a file holding several parts.
    ``adapt``: a function {name: tensor} -> {name: tensor} applied before the checks (e.g. a VAE's
    per-token parameters resampled to another token count).
    Raises WeightsError listing missing keys, unexpected keys and shape mismatches by name.
    Floating tensors are cast to the module's dtype (fp16 files load into fp32 modules)."""
    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"weight file not found: {path} (train the model or point to its folder)")
    try:
        raw = load_file(str(path))
    except Exception as e:  # corrupt / not safetensors
        raise WeightsError(f"cannot read {path} as safetensors: {e}") from e
    tensors = {k[len(prefix):]: v for k, v in raw.items() if k.startswith(prefix)}
    if adapt is not None:
        tensors = adapt(tensors)
    expected = module.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    mismatched = [
        f"{k}: file {tuple(tensors[k].shape)} vs model {tuple(expected[k].shape)}"
        for k in sorted(set(expected) & set(tensors)) if tensors[k].shape != expected[k].shape
    ]
    problems = []
    if mismatched:
        problems.append(f"{len(mismatched)} shape mismatch(es): " + "; ".join(mismatched[:20]))
    if missing and strict:
        problems.append(f"{len(missing)} missing key(s): " + ", ".join(missing[:20]))
    if unexpected and strict:
        problems.append(f"{len(unexpected)} unexpected key(s): " + ", ".join(unexpected[:20]))
    if problems:
        where = f" (prefix {prefix!r})" if prefix else ""
        raise WeightsError(
            f"weights in {path}{where} do not fit {type(module).__name__}: " + " | ".join(problems)
            + ". The file was probably written for another config: load it with the config.json saved beside it."
        )
    state = {}
    for k, ref in expected.items():
        if k in tensors:
            v = tensors[k]
            state[k] = v.to(ref.dtype) if v.is_floating_point() and ref.is_floating_point() else v
    module.load_state_dict(state, strict=strict)
    return module


def read_safetensors_metadata(path: str | os.PathLike) -> dict[str, str]:
    with safe_open(str(path), framework="pt") as f:
        return dict(f.metadata() or {})
