"""core.models.weights: the same weights always give the same bytes."""
from __future__ import annotations

import torch
from safetensors import safe_open
from safetensors.torch import load_file

from core.models.weights import save_weights


def test_the_same_weights_give_the_same_file(tmp_path):
    tensors = {"b.weight": torch.arange(6, dtype=torch.float32).view(2, 3), "a.bias": torch.ones(3)}
    meta = {"format": "guidedmotion-model/2", "part": "full", "component": "vae_action", "level": "x"}
    files = []
    for i in range(6):  # safetensors writes metadata in hash order: without sorting, these differ
        save_weights(tmp_path / f"w{i}.safetensors", tensors, metadata=meta, dtype=torch.float16)
        files.append((tmp_path / f"w{i}.safetensors").read_bytes())
    assert all(f == files[0] for f in files)
    back = load_file(str(tmp_path / "w0.safetensors"))
    assert back.keys() == tensors.keys() and back["b.weight"].dtype == torch.float16
    assert torch.equal(back["b.weight"].float(), tensors["b.weight"])
    with safe_open(str(tmp_path / "w0.safetensors"), "pt") as f:
        assert f.metadata() == meta


def test_written_files_get_the_usual_mode(tmp_path):
    """Not mkstemp's 0600: a model folder written by one user stays readable by others, as a file
    written with open() would be (mode 0666 less the process's umask)."""
    import os
    import stat

    from core.models.weights import atomic_write_json

    mask = os.umask(0)
    os.umask(mask)
    save_weights(tmp_path / "a.safetensors", {"x": torch.zeros(2)})
    atomic_write_json(tmp_path / "a.json", {"a": 1})
    with open(tmp_path / "plain", "w"):
        pass
    want = stat.S_IMODE((tmp_path / "plain").stat().st_mode)
    assert want == 0o666 & ~mask
    for name in ("a.safetensors", "a.json"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == want, name
