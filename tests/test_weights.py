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
