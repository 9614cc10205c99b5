"""The evaluator model, its files, its contrastive training (learning, resuming) and the shipped one."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from core.eval.evaluator import Evaluator, EvaluatorConfig, duplicate_mask, info_nce
from core.eval import train_evaluator as te

ROOT = Path(__file__).resolve().parents[2]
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
    with pytest.raises(ValueError, match="another recipe"):
        te.train(data, tmp_path / "split", work=tmp_path / "w_split", max_epochs=4, **{**kw, "lr": 1e-4})
    man = json.loads((tmp_path / "full" / "manifest.json").read_text())
    assert man["training"]["epochs_done"] == 3 and "CC BY-NC 4.0" in (tmp_path / "full" / "LICENSE").read_text()


def test_training_runs_through_the_shared_loop_and_resumes_mid_epoch(tmp_path, sentence_encoder):
    """The evaluator trains through core.train.loop.TrainLoop with core.train.common's checkpoints:
    stopped inside an epoch and resumed by a new trainer, it ends with the weights and the epoch
    losses of a run that was never stopped, and every epoch logs its loss."""
    from core.train.common import find_checkpoint
    from core.train.loop import TrainLoop

    items, val = _synthetic_items(4), _synthetic_items(1, seed=1)   # 24 clips: 3 batches of 8 an epoch
    tcfg = te.EvaluatorTrainConfig(batch_size=8, lr=3e-3, epochs=2)

    def trainer(name, log):
        return te.EvaluatorTrainer(TINY, tcfg, items, val, te.SentenceCache(sentence_encoder), tmp_path / f"o_{name}",
                                   tmp_path / f"w_{name}", data=tmp_path, minutes=5, threads=1, command=None, log=log)

    lines = []
    whole = trainer("whole", lines.append)
    assert isinstance(whole.loop, TrainLoop)
    whole.train(2)
    epoch_lines = [ln for ln in lines if ln.startswith("epoch ")]
    assert len(epoch_lines) == 2 and all("loss=" in ln and "val top1=" in ln for ln in epoch_lines)
    cut = trainer("cut", lambda *_: None)
    cut.loop.run(epochs=2, max_steps=4)   # stops after the first batch of epoch 2
    assert (cut.state["epoch"], cut.state["batch"], cut.state["step"]) == (1, 1, 4)
    assert find_checkpoint(tmp_path / "w_cut" / "checkpoint") is not None
    said = []
    again = trainer("cut", said.append)
    assert again.state["step"] == 4 and any(s.startswith("resumed from") for s in said)
    again.train(2)
    a, b = whole.model.state_dict(), again.model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert [r["train"] for r in again.state["history"]] == [r["train"] for r in whole.state["history"]]
    man = json.loads((tmp_path / "o_cut" / "manifest.json").read_text())
    assert man["training"]["steps"] == 6 and [r["epoch"] for r in man["history"]] == [1, 2]
    assert man["data_hash"] == "missing"   # core.train.common.data_hash: no dataset files in tmp_path
    (tmp_path / "w_old").mkdir()
    (tmp_path / "w_old" / "state.json").write_text("{}")   # the evaluator's former checkpoint layout
    with pytest.raises(ValueError, match="older evaluator trainer"):
        trainer("old", lambda *_: None)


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


# ----------------------------------------------------------------------------- the table, end to end
CAPTIONS = ["a person walks forward", "a person waves the right hand", "someone bows then walks forward",
            "a person walks forward, then waves, then bows"]


def _mini_dataset(root: Path, ref_dir: Path, n: int = 12) -> Path:
    """A HumanML3D-layout folder cut from the real reference sample (windows of its 170 frames)."""
    from core.motion.features import joints_to_features

    ref = np.load(ref_dir / "new_joints" / "012314.npy", allow_pickle=False)
    for d in ("new_joints", "new_joint_vecs", "texts", "actions"):
        (root / d).mkdir(parents=True, exist_ok=True)
    names = []
    for i in range(n):
        complex_ = i % 4 == 3
        length = 170 if complex_ else 60 + 8 * i
        j = ref[:length].copy()
        j[..., [0, 2]] -= j[:1, :1, [0, 2]]
        name = f"clip{i:03d}"
        np.save(root / "new_joints" / f"{name}.npy", j)
        np.save(root / "new_joint_vecs" / f"{name}.npy", joints_to_features(j))
        cap = CAPTIONS[i % 4]
        (root / "texts" / f"{name}.txt").write_text(f"{cap}#x#0.0#0.0\n{cap} slowly#x#0.0#0.0\n")
        acts = [{"text": "walks forward", "verb": "walk", "start": 0, "end": 60},
                {"text": "waves", "verb": "wave", "start": 60, "end": 120},
                {"text": "bows", "verb": "bow", "start": 120, "end": 169}] if complex_ else []
        (root / "actions" / f"{name}.json").write_text(json.dumps({"actions": acts}))
        names.append(name)
    (root / "test.txt").write_text("\n".join(names) + "\n")
    return root


def _random_run(run: Path, model_dir: Path) -> Path:
    """A training-run folder (RUN/vae_<level>/final) with full random VAEs of the model's config."""
    from core.models.config import GuidedMotionConfig
    from core.models.vae import MotionVAE
    from core.train.common import save_weights

    cfg = GuidedMotionConfig.from_json(model_dir / "config.json")
    for i, level in enumerate(("motion", "action", "specific")):
        torch.manual_seed(i)
        vae = MotionVAE(cfg.vae(level))
        final = run / f"vae_{level}" / "final"
        final.mkdir(parents=True)
        (final / "config.json").write_text(json.dumps(cfg.vae(level).to_dict()))
        save_weights(final / "model.safetensors", vae)
    return run


def test_vae_rows_need_full_vaes(tmp_path):
    from core.eval.benchmark import full_vaes
    from core.models import save_random_model
    from core.models.io import load_model

    folder = save_random_model(tmp_path / "model", preset="tiny")
    model = load_model(folder).model
    assert sorted(full_vaes(model, None, log=lambda *_: None)) == ["action"]  # the only full VAE in the folder
    vaes = full_vaes(model, _random_run(tmp_path / "run", folder), log=lambda *_: None)
    assert sorted(vaes) == ["action", "motion", "specific"]
    assert vaes["action"] is model.vaes["action"]
    # the run gives VAE_s's encoder; the decoder scored is the model folder's own
    ours, theirs = model.vaes["specific"].state_dict(), vaes["specific"].state_dict()
    assert torch.equal(theirs["head.weight"], ours["head.weight"])
    assert not torch.equal(theirs["to_mu.weight"], ours["to_mu.weight"])   # the folder has no encoder: random
    # a run of another training (another latent space) gives no row rather than a wrong one
    other = _random_run(tmp_path / "other", folder)
    cfg = json.loads((other / "vae_specific" / "final" / "config.json").read_text())
    (other / "vae_specific" / "final" / "config.json").write_text(json.dumps({**cfg, "latent_scale": 1.5}))
    said = []
    assert sorted(full_vaes(model, other, log=said.append)) == ["action", "motion"]
    assert any("another training run" in m for m in said)


@pytest.mark.slow  # ~8 s on an idle 2-core machine, 20 s when it is shared
def test_eval_cli_on_a_random_model(tmp_path, hml3d_ref, capsys):
    from core.eval.__main__ import main
    from core.eval.table import BEGIN, END
    from core.models import save_random_model

    data = _mini_dataset(tmp_path / "data", hml3d_ref)
    model = save_random_model(tmp_path / "model", preset="tiny")  # generation-only folder: no VAE_m/VAE_s encoder
    _random_run(tmp_path / "run", model)
    _model(0).save(tmp_path / "ev")
    results = tmp_path / "RESULTS.md"
    results.write_text("# Results\n\nIntro kept.\n")
    args = ["--model", str(tmp_path / "model"), "--evaluator", str(tmp_path / "ev"), "--data", str(data),
            "--reps", "3", "--limit", "4", "--complex-limit", "2", "--steps", "2,2,2", "--mm-texts", "2",
            "--mm-gens", "2", "--ctrl-prompts", "1", "--results", str(results), "--json", str(tmp_path / "r.json"),
            "--vae-run", str(tmp_path / "run")]
    assert main(args) == 0
    out = capsys.readouterr().out
    for row in ["Real motion", "VAE reconstruction (motion)", "VAE reconstruction (action)",
                "VAE reconstruction (specific)", "Generated, λ = 0, decoder output (no foot hold)",
                "Generated, no guidance", "Generated, local-action guidance",
                "Complex subset: real", "Complex subset: guided", "Controllability: Spearman"]:
        assert row in out, row
    table = [ln for ln in out.splitlines() if ln.startswith("| Real motion")][0].split("|")
    assert table[2].strip() == "4" and table[6].strip() == "0 (ref.)"  # --limit 4 applies to every row
    assert "4 of 12 test clips in every row" in out
    # the real row's MModality: the 12 clips share 4 captions, 3 clips each (different windows of one take)
    assert float(table[9].split("±")[0]) > 0 and "(4 captions with two or more clips)" in out
    text = results.read_text()
    assert "Intro kept." in text and text.count(BEGIN) == 1 and "--steps 2,2,2" in text
    assert text.count(END) == 1 and "Generated, local-action guidance" in text
    numbers = json.loads((tmp_path / "r.json").read_text())
    real, rec_s = numbers["rows"][0], numbers["rows"][3]
    assert real["n"] == 4 and real["reference"] and rec_s["name"] == "VAE reconstruction (specific)"
    assert [r["n"] for r in numbers["rows"]][-3:] == [2, 2, 2]  # the complex subset: --complex-limit 2
    assert rec_s["fid"][0] > 0 and set(numbers["recon_errors"]) == {"motion", "action", "specific"}
    assert len(numbers["controllability"]["curves"]) == 2  # 2 actions of the one prompt swept
    # both readings: the take's distance and the action's own stretch (what `timed` pulls toward)
    assert all(len(cv["stretch"]) == 5 for cv in numbers["controllability"]["curves"])
    assert "On each action's own stretch" in out and "model placement timed" in out


def test_results_block_is_replaced_not_appended(tmp_path):
    from core.eval.table import BEGIN, write_results

    p = tmp_path / "RESULTS.md"
    p.write_text("# Results\n\nIntro.\n")
    kw = dict(command="python -m core.eval", date="2026-12-12", model="m", evaluator="e", data="d")
    write_results(p, "first table", **kw)
    p.write_text(p.read_text() + "\n## Notes after\n")
    write_results(p, "second table", **kw)
    text = p.read_text()
    assert text.count(BEGIN) == 1 and "second table" in text and "first table" not in text
    assert text.index("Intro.") < text.index(BEGIN) < text.index("## Notes after")


def test_eval_cli_reports_missing_inputs(tmp_path, capsys):
    from core.eval.__main__ import main
    from core.models import save_random_model

    save_random_model(tmp_path / "model", preset="tiny")
    assert main(["--model", str(tmp_path / "model"), "--evaluator", str(tmp_path / "none"), "--data", str(tmp_path)]) == 2
    assert "train one with" in capsys.readouterr().err
    _model(0).save(tmp_path / "ev")
    assert main(["--model", str(tmp_path / "model"), "--evaluator", str(tmp_path / "ev"), "--data", str(tmp_path)]) == 2
    assert "test.txt not found" in capsys.readouterr().err


def test_clip_labels_group_equivalent_captions():
    assert te.clip_label("dataset-1_walk_proud_001") == te.clip_label("dataset-1_walk_proud_002@10-90") == "walk_proud"
    assert te.clip_label("comp_train_00012") is None and te.clip_label("012314") is None
    assert te.clip_label("Mdataset-2_walk-turn-left_active_001_w1") == "walk-turn-right_active"  # mirrored
    same = duplicate_mask(torch.eye(4), 2.0, labels=["walk_proud", "walk_proud", None, None])
    assert same[0, 1] and not same[2, 3] and not same[0, 2]


@pytest.mark.slow  # ~2 x 3 clips x 2 generations at 2/2/2 steps on a tiny model: a few seconds
def test_tab4_over_caption_draws_on_a_random_model(tmp_path, hml3d_ref, capsys):
    """`python -m core.eval tab4`: every draw scores the complex clips with and without guidance,
    the paired change is computed within each draw, the block lands in the results file once, and
    inputs it cannot use are refused with what to do."""
    from core.eval.__main__ import main
    from core.eval.tab4 import BEGIN
    from core.models import save_random_model

    data = _mini_dataset(tmp_path / "data", hml3d_ref)
    model = save_random_model(tmp_path / "model", preset="tiny")
    _model(0).save(tmp_path / "ev")
    results = tmp_path / "RESULTS.md"
    results.write_text("# Results\n\nIntro kept.\n")
    base = ["tab4", "--model", str(model), "--evaluator", str(tmp_path / "ev"), "--data", str(data),
            "--steps", "2,2,2", "--threads", "1"]
    assert main(base + ["--draws", "2", "--json", str(tmp_path / "t.json"), "--results", str(results)]) == 0
    out = capsys.readouterr().out
    for row in ["| real |", "| no guidance (λ = 0) |", "| local-action guidance |", "| guided vs unguided, paired |"]:
        assert row in out, row
    assert "3 complex clips × 2 draws" in out
    numbers = json.loads((tmp_path / "t.json").read_text())
    assert len(numbers["draws"]) == 2 and numbers["info"]["clips"] == 3
    for d in numbers["draws"]:
        assert d["fid_unguided"] > 0 and d["fid_guided"] > 0
        assert d["fid_change"] == pytest.approx(d["fid_guided"] / d["fid_unguided"] - 1)
        assert d["top3_gain"] == pytest.approx(d["top3_guided"] - d["top3_unguided"])
    gains = [d["top3_gain"] for d in numbers["draws"]]
    assert numbers["summary"]["top3_gain"][0] == pytest.approx(np.mean(gains))
    assert numbers["met"]["top3"] == (np.mean(gains) >= 0.05)
    assert main(base + ["--draws", "2", "--results", str(results)]) == 0
    text = results.read_text()
    assert "Intro kept." in text and text.count(BEGIN) == 1 and "--draws 2" in text
    capsys.readouterr()
    assert main(base + ["--draws", "1"]) == 2
    assert "draws must be at least 2" in capsys.readouterr().err
    (data / "test.txt").write_text("clip000\nclip001\n")   # no multi-action clip left
    assert main(base + ["--draws", "2"]) == 2
    assert "complex (multi-action) clip" in capsys.readouterr().err


def test_evaluator_licence_credits_cmu_when_trained_on_it(tmp_path):
    """An evaluator trained on a folder that holds the CMU build carries the CMU credits and the
    descriptions' terms beside the Bandai-Namco ones; one trained on Bandai-Namco alone does not."""
    import json

    both, bandai = tmp_path / "both", tmp_path / "bandai"
    for d, settings in ((both, {"kind": "combined", "parts": [{"kind": "bandai"}, {"kind": "cmu"}]}),
                        (bandai, {"kind": "bandai"})):
        d.mkdir()
        (d / "meta.json").write_text(json.dumps({"settings": settings}))
    joined, alone = te.evaluator_licence(both), te.evaluator_licence(bandai)
    assert alone == te.DATA_LICENCE and "CC BY-NC 4.0" in alone
    assert joined.startswith(te.DATA_LICENCE) and "mocap.cs.cmu.edu" in joined and "HumanML3D" in joined
