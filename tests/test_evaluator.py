"""The evaluator model, its files, its contrastive training (learning, resuming) and the shipped one."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from core.eval.evaluator import Evaluator, EvaluatorConfig, duplicate_mask, info_nce
from core.eval import train_evaluator as te

ROOT = Path(__file__).resolve().parents[1]
TINY = EvaluatorConfig(width=32, layers=1, heads=2, ff=64, latent_dim=16, dropout=0.1, max_frames=64)


def _model(seed=0, cfg=TINY):
    torch.manual_seed(seed)
    return Evaluator(cfg, mean=np.zeros(263), std=np.ones(263))


def test_padding_does_not_change_the_embedding():
    m = _model().eval()
    rng = np.random.default_rng(0)
    a = rng.normal(size=(37, 263)).astype(np.float32)
    b = rng.normal(size=(60, 263)).astype(np.float32)
    alone = m.encode_motions([a])
    together = m.encode_motions([a, b])
    np.testing.assert_allclose(alone[0], together[0], atol=1e-5)
    assert together.shape == (2, 16)
    np.testing.assert_allclose(np.linalg.norm(together, axis=1), 1.0, atol=1e-5)
    assert not np.allclose(together[0], together[1])


def test_long_clips_are_cut_and_bad_shapes_rejected():
    m = _model()
    rng = np.random.default_rng(1)
    long = rng.normal(size=(100, 263)).astype(np.float32)
    np.testing.assert_allclose(m.encode_motions([long]), m.encode_motions([long[:64]]), atol=1e-6)
    with pytest.raises(ValueError, match=r"\(T, 263\)"):
        m.encode_motions([np.zeros((10, 22, 3))])
    with pytest.raises(ValueError, match="unknown evaluator config keys"):
        EvaluatorConfig.from_json(json.dumps({"width": 8, "colour": "red"}))


def test_normalisation_uses_the_stored_statistics():
    rng = np.random.default_rng(2)
    mean, std = rng.normal(size=263), rng.uniform(0.5, 2.0, size=263)
    torch.manual_seed(0)
    m = Evaluator(TINY, mean=mean, std=std)
    x = rng.normal(size=(30, 263)).astype(np.float32)
    plain = _model(0)  # same weights, identity statistics
    np.testing.assert_allclose(m.encode_motions([x * std + mean]), plain.encode_motions([x]), atol=1e-4)


def test_save_load_round_trip(tmp_path):
    m = _model(3)
    x = np.random.default_rng(3).normal(size=(25, 263)).astype(np.float32)
    m.save(tmp_path / "ev", manifest={"note": "test"})
    back = Evaluator.from_pretrained(tmp_path / "ev")
    np.testing.assert_array_equal(m.encode_motions([x]), back.encode_motions([x]))
    emb = torch.randn(4, TINY.text_dim)
    torch.testing.assert_close(m.eval().encode_text_embeddings(emb), back.encode_text_embeddings(emb))
    assert json.loads((tmp_path / "ev" / "manifest.json").read_text())["note"] == "test"
    with pytest.raises(FileNotFoundError, match="train one with"):
        Evaluator.from_pretrained(tmp_path / "missing")


def test_info_nce_and_duplicate_filter():
    z = torch.nn.functional.normalize(torch.randn(6, 8), dim=-1)
    aligned = info_nce(z, z, 0.1)
    shuffled = info_nce(z, z.roll(1, 0), 0.1)
    assert aligned < shuffled
    # pairs 0 and 1 share a caption: neither is the other's negative
    emb = torch.randn(6, 5)
    emb[1] = emb[0]
    dup = duplicate_mask(emb, 0.99)
    assert dup[0, 1] and dup[1, 0] and not dup[0, 2]
    by_label = duplicate_mask(torch.randn(3, 5), 2.0, labels=["walk", "walk", "run"])
    assert by_label[0, 1] and not by_label[0, 2]
    t = z.clone()
    t[1] = z[0]  # text 1 equals text 0: without the filter, motion 0 is pulled from its duplicate
    assert info_nce(z, t, 0.1, dup) < info_nce(z, t, 0.1)


# ----------------------------------------------------------------------------- training
CLASSES = ["a person walks forward", "someone jumps up and down", "a person waves the right hand",
           "a person bows politely", "someone runs in a circle", "a person kicks with the left leg"]


def _synthetic_items(n_per_class=8, seed=0):
    """Motions whose feature pattern depends on the class; the class's caption describes them."""
    protos = np.random.default_rng(123).normal(size=(len(CLASSES), 263)).astype(np.float32)
    rng = np.random.default_rng(seed)
    items = []
    for c, text in enumerate(CLASSES):
        for k in range(n_per_class):
            t = int(rng.integers(24, 48))
            f = 0.3 * protos[c] + rng.normal(size=(t, 263)).astype(np.float32)
            items.append({"name": f"c{c}_{k}", "features": f, "length": t, "text": text, "captions": [text]})
    return items


@pytest.fixture(scope="module")
def sentence_encoder():
    from core.text import TextEncoder

    return TextEncoder("minilm").encode_sentences


def test_training_learns_to_match_and_resumes_exactly(tmp_path, sentence_encoder):
    items = _synthetic_items(6)
    val = _synthetic_items(1, seed=1)  # one clip per caption: no ties
    kw = dict(cfg=TINY, batch_size=12, lr=3e-3, minutes=5, encode_sentences=sentence_encoder,
              train_items=items, val_items=val, log=lambda *_: None, threads=1)
    data = tmp_path / "data"
    data.mkdir()
    before = validate_fresh(val, sentence_encoder)
    full = te.train(data, tmp_path / "full", work=tmp_path / "w_full", max_epochs=3, **kw)
    assert full["best"]["val"]["top1"] >= 0.8 and before <= 0.5  # chance: 1/6
    assert full["history"][-1]["loss"] < full["history"][0]["loss"]
    # 1 epoch, stop, then resume to 3: the same weights as 3 in one go
    te.train(data, tmp_path / "split", work=tmp_path / "w_split", max_epochs=1, **kw)
    te.train(data, tmp_path / "split", work=tmp_path / "w_split", max_epochs=3, **kw)
    a = Evaluator.from_pretrained(tmp_path / "w_full" / ".." / "full")
    b = Evaluator.from_pretrained(tmp_path / "split")
    x = [it["features"] for it in val]
    np.testing.assert_allclose(a.encode_motions(x), b.encode_motions(x), atol=1e-6)
    man = json.loads((tmp_path / "full" / "manifest.json").read_text())
    assert man["training"]["epochs_done"] == 3 and "CC BY-NC 4.0" in (tmp_path / "full" / "LICENSE").read_text()


def validate_fresh(val, encode):
    torch.manual_seed(0)
    return te.validate(Evaluator(TINY), val, te.SentenceCache(encode))["top1"]


def test_time_budget_stops_training(tmp_path, sentence_encoder):
    man = te.train(tmp_path, tmp_path / "ev", work=tmp_path / "w", cfg=TINY, batch_size=16, minutes=0.0,
                   encode_sentences=sentence_encoder, train_items=_synthetic_items(4), val_items=[],
                   log=lambda *_: None, threads=None)
    assert man["training"]["steps"] == 0 and (tmp_path / "ev" / "evaluator.safetensors").is_file()


def test_whole_clip_captions(tmp_path):
    from core.eval.testset import read_captions

    p = tmp_path / "a.txt"
    p.write_text("a person walks#a/DET person/NOUN walk/VERB#0.0#0.0\n"
                 "a person stops#a/DET person/NOUN stop/VERB#1.5#3.0\n"
                 "someone walks ahead#someone/PRON walk/VERB ahead/ADV#0.0#0.0\n")
    assert read_captions(p) == ["a person walks", "someone walks ahead"]
    p.write_text("a person stops#a/DET person/NOUN stop/VERB#1.5#3.0\n")
    assert read_captions(p) == ["a person stops"]  # only segment captions: use them


# ----------------------------------------------------------------------------- the shipped evaluator
SHIPPED = ROOT / "models" / "evaluator"


@pytest.mark.skipif(not (SHIPPED / "evaluator.safetensors").is_file(), reason="models/evaluator not trained yet")
def test_shipped_evaluator_matches_text_to_real_motion(hml3d_ref):
    ev = Evaluator.from_pretrained(SHIPPED)
    man = json.loads((SHIPPED / "manifest.json").read_text())
    assert "CC BY-NC 4.0" in (SHIPPED / "LICENSE").read_text() and "2306.08861" in (SHIPPED / "LICENSE").read_text()
    assert man["best"]["val"]["top3"] > 0.3  # far above chance (3/32) on held-out clips
    feats = np.load(hml3d_ref / "new_joint_vecs" / "012314.npy", allow_pickle=False)
    z = ev.encode_motions([feats])
    assert z.shape == (1, ev.cfg.latent_dim) and np.all(np.isfinite(z))
    assert sum(p.numel() for p in ev.parameters()) < 5_000_000
