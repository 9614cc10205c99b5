"""VAE training: checkpoint/resume identity, weight loading errors, manifests, losses, an overfit run
on real HumanML3D clips, and the CLI end to end."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from core.models.vae import MotionVAE, VAEConfig, vae_preset
from core.train.common import (
    CheckpointError, WeightsError, data_hash, find_checkpoint, load_checkpoint, load_weights, save_checkpoint,
    save_weights, write_manifest,
)
from core.train.vae import VAELoss, VAETrainConfig, VAETrainer, load_normalization, load_recipe, load_trained_vae

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True, scope="module")
def one_thread(one_torch_thread):
    yield


@pytest.fixture(scope="module")
def ref_clips(hml3d_ref):
    """Overlapping windows of the real HumanML3D sample 012314, normalised with the dataset's Mean/Std."""
    feats = np.load(hml3d_ref / "new_joint_vecs" / "012314.npy", allow_pickle=False).astype(np.float32)
    mean, std = load_normalization(hml3d_ref)
    x = (feats - mean) / std
    clips = [x[s: s + n] for s, n in [(0, 96), (20, 80), (40, 120), (60, 64), (10, 150), (90, 79)]]
    return clips, mean, std


def _trainer(out, clips, mean, std, resume=False, **train_kw):
    tc = VAETrainConfig(**{"batch_size": 4, "crop_min": 32, "crop_max": 80, "warmup_steps": 3, "lr": 1e-3,
                           "epochs": 100, "val_clips": 2, "latent_scale_clips": 4, "checkpoint_minutes": 1e6,
                           **train_kw})
    cfg = vae_preset("tiny", "action", dropout=0.1)  # dropout on: the RNG must be restored on resume
    val = clips[:2] if isinstance(clips, list) else [clips[0], clips[1]]   # DatasetClips has no slices
    return VAETrainer(cfg, tc, clips, val, mean, std, out, resume=resume, log=lambda s: None)


def test_resume_continues_identically(tmp_path, ref_clips):
    clips, mean, std = ref_clips
    # 6 clips, batch 4 -> 2 batches per epoch; stopping at step 5 interrupts an epoch in the middle
    a = _trainer(tmp_path / "a", clips, mean, std)
    a.train(max_steps=8)
    b = _trainer(tmp_path / "b", clips, mean, std)
    b.train(max_steps=5)
    assert json.loads((tmp_path / "b" / "checkpoint" / "state.json").read_text())["state"]["batch"] == 1
    b2 = _trainer(tmp_path / "b", clips, mean, std, resume=True)
    b2.train(max_steps=8)
    full = [s["total"] for s in a.step_losses]
    assert [s["total"] for s in b.step_losses] == full[:5]
    assert [s["total"] for s in b2.step_losses] == full[5:]
    for (n, p), (_, q) in zip(a.model.named_parameters(), b2.model.named_parameters()):
        assert torch.equal(p, q), n
    assert b2.state["step"] == 8 and b2.state["epoch"] == 4 and b2.state["batch"] == 0
    # final/ is a usable model with the latent scale written into its config
    vae = load_trained_vae(tmp_path / "b" / "final")
    cfg = json.loads((tmp_path / "b" / "final" / "config.json").read_text())
    assert cfg["latent_scale"] > 0 and cfg["latent_scale"] != 1.0
    metrics = json.loads((tmp_path / "b" / "final" / "metrics.json").read_text())
    assert {"rel_cm", "global_cm", "end_global_cm"} <= set(metrics["val"])
    assert isinstance(vae, MotionVAE)
    # latent_scale = std of mu over the first latent_scale_clips train clips: z / scale has unit std
    from core.train.vae import latent_std
    assert latent_std(vae, clips[:4]) == pytest.approx(cfg["latent_scale"], rel=1e-5)
    # the epoch sums interrupted at step 5 were carried over: the epoch-3 mean is over both its batches
    ep3 = b2.state["history"][2]["train"]["total"]
    assert ep3 == pytest.approx((full[4] + full[5]) / 2, rel=1e-9)


def test_decoder_only_fine_tune_keeps_the_latent_space(tmp_path, ref_clips):
    clips, mean, std = ref_clips
    a = _trainer(tmp_path / "d", clips, mean, std, lr_schedule="cosine")
    a.train(max_steps=4)
    before = {n: p.detach().clone() for n, p in a.model.named_parameters()}
    scale = json.loads((tmp_path / "d" / "final" / "config.json").read_text())["latent_scale"]
    b = _trainer(tmp_path / "d", clips, mean, std, resume=True, lr_schedule="cosine")
    b.freeze_encoder()
    b.train(max_steps=8, restart_lr=1e-3)
    enc = {id(p) for p in b.model.encoder_parameters()}
    changed = {n for n, p in b.model.named_parameters() if not torch.equal(p, before[n])}
    assert changed and not any(id(p) in enc for n, p in b.model.named_parameters() if n in changed)
    assert {n.split(".")[0] for n in changed} >= {"decoder", "head"}
    # the exported latent scale (std of the encoder's mu) is the same, so a diffusion stage stays valid
    assert json.loads((tmp_path / "d" / "final" / "config.json").read_text())["latent_scale"] == pytest.approx(
        scale, rel=1e-9)  # threads may sum in another order
    # a later resume keeps the encoder frozen without being told again
    c = _trainer(tmp_path / "d", clips, mean, std, resume=True, lr_schedule="cosine")
    assert c.state["decoder_only"] and not any(p.requires_grad for p in c.model.encoder_parameters())
    assert c.state["restart"] == {"start": 4, "end": 8, "lr": 1e-3}
    # --encoder-too: the encoder trains again (and stays so on the next resume)
    c.unfreeze_encoder()
    c.train(max_steps=10, restart_lr=1e-3)
    moved = {n for n, p in c.model.named_parameters() if not torch.equal(p, before[n])}
    assert any(id(p) in {id(q) for q in c.model.encoder_parameters()} for n, p in c.model.named_parameters()
               if n in moved)
    d = _trainer(tmp_path / "d", clips, mean, std, resume=True, lr_schedule="cosine")
    assert not d.state["decoder_only"] and all(p.requires_grad for p in d.model.encoder_parameters())


def test_resume_without_checkpoint_says_what_to_do(tmp_path, ref_clips):
    clips, mean, std = ref_clips
    with pytest.raises(FileNotFoundError, match="run without --resume"):
        _trainer(tmp_path / "none", clips, mean, std, resume=True)


def test_resume_with_another_config_is_refused(tmp_path, ref_clips):
    clips, mean, std = ref_clips
    _trainer(tmp_path / "r", clips, mean, std).train(max_steps=1)
    tc = VAETrainConfig(batch_size=4, crop_min=32, crop_max=80, val_clips=2)
    with pytest.raises((ValueError, CheckpointError), match="config"):
        VAETrainer(vae_preset("tiny", "specific"), tc, clips, clips[:2], mean, std, tmp_path / "r", resume=True,
                   log=lambda s: None)


def test_checkpoint_swap_survives_a_crash_between_renames(tmp_path):
    torch.manual_seed(0)
    m = torch.nn.Linear(4, 3)
    opt = torch.optim.AdamW(m.parameters(), lr=1e-3)
    m(torch.randn(2, 4)).sum().backward()
    opt.step()
    ck = tmp_path / "checkpoint"
    save_checkpoint(ck, model=m, optimizer=opt, state={"step": 1})
    os.replace(ck, tmp_path / "checkpoint.old")  # as if killed after the first rename
    assert find_checkpoint(ck) == tmp_path / "checkpoint.old"
    m2 = torch.nn.Linear(4, 3)
    opt2 = torch.optim.AdamW(m2.parameters(), lr=0.5)
    st = load_checkpoint(ck, model=m2, optimizer=opt2)
    assert st == {"step": 1}
    assert torch.equal(m2.weight, m.weight)
    assert opt2.param_groups[0]["lr"] == 1e-3 and opt2.param_groups[0]["betas"] == (0.9, 0.999)
    torch.testing.assert_close(opt2.state_dict()["state"][0]["exp_avg"], opt.state_dict()["state"][0]["exp_avg"])
    with pytest.raises(CheckpointError, match="start without --resume"):
        load_checkpoint(tmp_path / "elsewhere", model=m2)


def test_load_weights_names_what_is_wrong(tmp_path):
    torch.manual_seed(0)
    small = MotionVAE(vae_preset("tiny", "motion"))
    path = tmp_path / "m.safetensors"
    save_weights(path, small, dtype=torch.float16)
    fresh = MotionVAE(vae_preset("tiny", "motion"))
    load_weights(path, fresh)  # fp16 file into an fp32 module
    assert fresh.to_mu.weight.dtype == torch.float32
    torch.testing.assert_close(fresh.to_mu.weight, small.to_mu.weight, rtol=1e-3, atol=1e-3)

    with pytest.raises(WeightsError, match=r"shape mismatch.*dist_queries: file \(4, 32\) vs model \(8, 32\)"):
        load_weights(path, MotionVAE(vae_preset("tiny", "action")))
    sd = {k: v for k, v in small.state_dict().items() if k != "to_mu.bias"}
    sd["extra.thing"] = torch.zeros(2)
    save_weights(path, sd)
    with pytest.raises(WeightsError) as e:
        load_weights(path, MotionVAE(vae_preset("tiny", "motion")))
    assert "1 missing key(s): to_mu.bias" in str(e.value) and "1 unexpected key(s): extra.thing" in str(e.value)
    assert "config.json" in str(e.value)
    with pytest.raises(WeightsError, match="not found"):
        load_weights(tmp_path / "absent.safetensors", small)
    (tmp_path / "junk.safetensors").write_bytes(b"not a tensor file")
    with pytest.raises(WeightsError, match="cannot read"):
        load_weights(tmp_path / "junk.safetensors", small)
    # prefix selects one part of a combined file
    save_weights(path, {f"vae.{k}": v for k, v in small.state_dict().items()} | {"other.w": torch.zeros(1)})
    load_weights(path, MotionVAE(vae_preset("tiny", "motion")), prefix="vae.")


def test_manifest_and_data_hash(tmp_path, hml3d_ref):
    d = tmp_path / "data"
    shutil.copytree(hml3d_ref, d, ignore=shutil.ignore_patterns("new_*"))
    h1 = data_hash(d)
    man = write_manifest(tmp_path / "manifest.json", data_dir=d, command=["python", "-m", "core.train", "vae"],
                         epochs=3, losses={"feat": 0.1})
    on_disk = json.loads((tmp_path / "manifest.json").read_text())
    assert on_disk == man
    assert man["command"] == "python -m core.train vae" and man["epochs"] == 3 and man["losses"] == {"feat": 0.1}
    assert man["git_commit"] == "unknown" or len(man["git_commit"]) == 40
    assert h1.startswith("sha256:")
    # the same data built again elsewhere: other build seconds, source path and mtimes, same hash
    meta = {"settings": {"src": "/a", "seed": 0, "source": {"index.csv": [10, 111]}}, "summary": {"seconds": {"total": 5.0}}}
    (d / "meta.json").write_text(json.dumps(meta))
    h_meta = data_hash(d)
    assert h_meta != h1
    meta["settings"].update(src="/b", source={"index.csv": [10, 222]})
    meta["summary"]["seconds"] = {"total": 9.0}
    (d / "meta.json").write_text(json.dumps(meta, indent=2))
    assert data_hash(d) == h_meta
    for changed in ({"seed": 1}, {"source": {"index.csv": [11, 222]}}):  # another build setting or source
        (d / "meta.json").write_text(json.dumps({**meta, "settings": {**meta["settings"], **changed}}))
        assert data_hash(d) != h_meta
    (d / "meta.json").write_text(json.dumps(meta))
    std = np.load(d / "Std.npy")
    np.save(d / "Std.npy", std * 2)
    assert data_hash(d) != h_meta
    assert data_hash(tmp_path / "empty") == "missing"


def test_loss_terms(ref_clips):
    clips, mean, std = ref_clips
    x = torch.from_numpy(np.stack([clips[0][:64], clips[1][:64]]))
    mask = torch.ones(2, 64, dtype=torch.bool)
    mu = torch.zeros(2, 4, 16)
    logvar = torch.zeros(2, 4, 16)
    loss = VAELoss(VAETrainConfig(root_weight=4.0, joint_weight=1.0, vel_weight=1.0), mean, std)
    total, terms = loss(x, x, mask, mu, logvar)
    assert float(total) == 0.0 and float(terms["j_global"]) == 0.0
    # the same error costs more on a root channel than on an ordinary one
    bump = torch.zeros_like(x)
    bump[..., 1] = 0.5
    _, t_root = loss(x + bump, x, mask, mu, logvar)
    bump2 = torch.zeros_like(x)
    bump2[..., 100] = 0.5
    _, t_other = loss(x + bump2, x, mask, mu, logvar)
    assert float(t_root["feat"]) == pytest.approx(4 * float(t_other["feat"]), rel=1e-5)
    # a root-velocity error drifts the global trajectory: the global joint error grows, the local one does not
    assert float(t_root["j_global"]) > 0.01 and float(t_root["j_local"]) == 0.0
    # padding is ignored
    mask2 = mask.clone()
    mask2[1, 40:] = False
    junk = x.clone()
    junk[1, 40:] = 100.0
    _, t_pad = loss(x, junk, mask2, mu, logvar)
    assert float(t_pad["total"]) == 0.0


def test_recipes_parse_for_every_level():
    for name in ("vae_tiny", "vae_small", "vae_paper"):
        for level, q in (("motion", 2), ("action", 4), ("specific", 8)):
            cfg, tc = load_recipe(ROOT / "configs" / f"{name}.json", level)
            assert cfg.num_tokens == q and tc.batch_size > 0
    cfg, _ = load_recipe(ROOT / "configs" / "vae_paper.json", "action")
    assert (cfg.layers, cfg.heads, cfg.ff, cfg.latent_dim) == (9, 4, 1024, 256)


@pytest.mark.slow  # ~30 s on an idle core, up to a minute on the shared machine
def test_overfit_real_clips_reconstruction_error_falls(tmp_path, ref_clips):
    clips, mean, std = ref_clips
    from core.train.vae import reconstruction_metrics
    tc = VAETrainConfig(batch_size=6, crop_min=150, crop_max=150, warmup_steps=10, lr=2e-3, epochs=10_000,
                        val_clips=6, latent_scale_clips=6, checkpoint_minutes=1e6, export_minutes=1e6)
    cfg = vae_preset("tiny", "specific", width=64, ff=128, latent_dim=32)
    tr = VAETrainer(cfg, tc, clips, clips, mean, std, tmp_path / "o", log=lambda s: None, device="cpu")
    before = reconstruction_metrics(tr.model, tr.loss, clips)
    after = tr.train(max_steps=100)["val"]
    # measured: feat 0.66 -> 0.23, local pose 17.2 -> 9.5 cm, global 143 -> 29 cm
    assert after["feat"] < 0.5 * before["feat"], (before, after)
    assert after["rel_cm"] < 0.7 * before["rel_cm"], (before, after)
    assert after["global_cm"] < 0.5 * before["global_cm"], (before, after)
    hist = tr.state["history"]
    assert hist[-1]["val"]["feat"] < hist[len(hist) // 2]["val"]["feat"] < hist[0]["val"]["feat"]


def _hml3d_folder(root: Path, hml3d_ref: Path) -> Path:
    """A small HumanML3D-layout folder cut from the reference sample (real features, made-up names)."""
    feats = np.load(hml3d_ref / "new_joint_vecs" / "012314.npy", allow_pickle=False)
    (root / "new_joint_vecs").mkdir(parents=True)
    (root / "texts").mkdir()
    names = []
    for i, (s, n) in enumerate([(0, 96), (20, 80), (40, 120), (60, 64), (10, 150), (90, 79)]):
        name = f"clip{i:02d}"
        np.save(root / "new_joint_vecs" / f"{name}.npy", feats[s: s + n])
        (root / "texts" / f"{name}.txt").write_text("a person moves.#a/DET person/NOUN move/VERB#0.0#0.0\n")
        names.append(name)
    (root / "train.txt").write_text("\n".join(names[:5]) + "\n")
    (root / "val.txt").write_text(names[5] + "\n")
    (root / "test.txt").write_text(names[5] + "\n")
    for f in ("Mean.npy", "Std.npy"):
        shutil.copy(hml3d_ref / f, root / f)
    return root


def _cli_run(tmp_path, hml3d_ref, level: str):
    """A fixture data folder, the tiny VAE CLI command for `level` on it, and a first 2-step run."""
    data = _hml3d_folder(tmp_path / "data", hml3d_ref)
    run = tmp_path / "runs"
    base = [sys.executable, "-m", "core.train", "vae", "--level", level, "--config", "configs/vae_tiny.json",
            "--data", str(data), "--run", str(run), "--threads", "1", "--epochs", "50"]
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    r = subprocess.run(base + ["--max-steps", "2"], cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    return data, run, base, env, r


@pytest.mark.slow  # three interpreter starts: ~15 s idle, a minute on the loaded machine
def test_cli_trains_resumes_and_exports(tmp_path, hml3d_ref):
    data, run, base, env, r = _cli_run(tmp_path, hml3d_ref, "specific")
    stage = run / "vae_specific"
    assert "done: epoch" in r.stdout
    r = subprocess.run(base + ["--resume", "--max-steps", "3"], cwd=ROOT, capture_output=True, text=True,
                       timeout=120, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "resumed at epoch 2 batch 0 step 2" in (stage / "train.log").read_text()
    final = stage / "final"
    cfg = VAEConfig.from_dict(json.loads((final / "config.json").read_text()))
    assert cfg.num_tokens == 8 and cfg.latent_scale > 0
    norm = load_file(str(final / "normalization.safetensors"))
    np.testing.assert_array_equal(norm["std"].numpy(), np.load(data / "Std.npy").astype(np.float32))
    man = json.loads((final / "manifest.json").read_text())
    assert man["epochs"] == 3 and man["data_hash"] == data_hash(data) and "--resume" in man["command"]
    assert "Kobayashi" in man["licence"]
    assert json.loads((final / "metrics.json").read_text())["step"] == 3
    # errors a user can act on
    r = subprocess.run(base + ["--data", str(tmp_path / "nowhere")], cwd=ROOT, capture_output=True, text=True,
                       timeout=120, env=env)
    assert r.returncode != 0 and "data folder not found" in r.stderr
    r = subprocess.run([sys.executable, "-m", "core.train", "nonsense"], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "unknown stage 'nonsense'" in r.stderr


def test_resume_keeps_the_stage_s_normalization(tmp_path, hml3d_ref):
    """A data folder rebuilt since the stage trained (another Mean/Std): --resume keeps the pair the
    stage was trained with, says so, and its final/ still holds that pair."""
    data, run, base, env, _ = _cli_run(tmp_path, hml3d_ref, "action")
    norm = run / "vae_action" / "final" / "normalization.safetensors"
    first = load_file(str(norm))
    mean, std = np.load(data / "Mean.npy"), np.load(data / "Std.npy")
    np.save(data / "Mean.npy", (mean + 0.5 * std).astype(mean.dtype))
    r = subprocess.run(base + ["--resume", "--max-steps", "3"], cwd=ROOT, capture_output=True, text=True,
                       timeout=120, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "Mean/Std differ from the ones this stage was trained with" in r.stdout
    again = load_file(str(norm))
    assert torch.equal(again["mean"], first["mean"]) and torch.equal(again["std"], first["std"])
    assert json.loads((run / "vae_action" / "final" / "metrics.json").read_text())["step"] == 3


@pytest.mark.slow  # two processes start torch: ~15 s
def test_torchrun_ddp_two_cpu_processes(tmp_path, hml3d_ref):
    data = _hml3d_folder(tmp_path / "data", hml3d_ref)
    torchrun = Path(sys.executable).with_name("torchrun")
    # --out, not --run: torchrun's own parser takes --run as an abbreviation of its --run-path
    cmd = [str(torchrun), "--nproc_per_node", "2", "-m", "core.train", "vae", "--level", "action",
           "--config", "configs/vae_tiny.json", "--data", str(data), "--out", str(tmp_path / "runs"),
           "--threads", "1", "--epochs", "2"]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    log = (tmp_path / "runs" / "vae_action" / "train.log").read_text()
    assert "2 process(es) on cpu" in log and "epoch 2 step 2" in log
    assert log.count("[vae/action]") == 1  # only rank 0 writes
    load_trained_vae(tmp_path / "runs" / "vae_action" / "final")


def _two_clips(ref_clips):
    """The first 64 frames of two reference clips as a batch, an all-valid mask, a zero posterior."""
    clips, mean, std = ref_clips
    x = torch.from_numpy(np.stack([clips[0][:64], clips[1][:64]]))
    mask = torch.ones(2, 64, dtype=torch.bool)
    return x, mask, torch.zeros(2, 4, 16), torch.zeros(2, 4, 16), mean, std


def test_foot_term_counts_only_planted_feet(ref_clips):
    x, mask, mu, logvar, mean, std = _two_clips(ref_clips)
    loss = VAELoss(VAETrainConfig(joint_weight=1.0, foot_weight=1.0), mean, std)
    _, same = loss(x, x, mask, mu, logvar)
    assert float(same["foot"]) == 0.0
    # a root that moves 2 cm/frame too fast along X carries every foot with it: ~2 cm of slide
    slide = x.clone()
    slide[..., 1] += 0.02 / torch.as_tensor(std[1])
    _, moved = loss(slide, x, mask, mu, logvar)
    assert float(moved["foot"]) > 0.005
    # ... but only where the data has the foot planted
    raw = x * torch.as_tensor(std) + torch.as_tensor(mean)
    raw[..., 259:263] = 0.0
    airborne = (raw - torch.as_tensor(mean)) / torch.as_tensor(std)
    slide_air = airborne.clone()
    slide_air[..., 1] += 0.02 / torch.as_tensor(std[1])
    _, air = loss(slide_air, airborne, mask, mu, logvar)
    assert float(air["foot"]) == 0.0 and float(air["j_global"]) > 0.0


def test_hand_term_sees_a_lost_swing_not_a_root_shift(ref_clips):
    """hand_weight: a wrist whose side-to-side swing is smoothed away costs; the whole body moved
    along the floor (the root) does not, as the term reads the wrists relative to the root."""
    x, mask, mu, logvar, mean, std = _two_clips(ref_clips)
    loss = VAELoss(VAETrainConfig(joint_weight=1.0, hand_weight=1.0), mean, std)
    _, same = loss(x, x, mask, mu, logvar)
    assert float(same["hand"]) == 0.0
    shifted = x.clone()
    shifted[..., 1] += 0.02 / torch.as_tensor(std[1])      # the root runs 2 cm a frame faster
    _, root = loss(shifted, x, mask, mu, logvar)
    assert float(root["hand"]) < 1e-6 and float(root["j_global"]) > 0.0
    # the right wrist (joint 21: root-relative channels 4 + (21 - 1) * 3 ...) swings 5 cm to each side
    raw = x * torch.as_tensor(std) + torch.as_tensor(mean)
    swing = raw.clone()
    col = 4 + (21 - 1) * 3
    swing[..., col] += 0.05 * torch.sin(torch.arange(64) * 2 * np.pi / 10)
    swing_n = (swing - torch.as_tensor(mean)) / torch.as_tensor(std)
    _, lost = loss(x, swing_n, mask, mu, logvar)            # the reconstruction misses the swing
    assert float(lost["hand"]) > 0.002


def test_swing_term_asks_for_the_swing_not_its_phase():
    """swing_weight: a wrist held still against a 2 cm, 3 Hz flick costs; the same flick a half period
    late costs far less (the per-frame hand term would charge it most); frames past the clip and a
    clip shorter than one window cost nothing; the gradient is finite where nothing moves."""
    from core.train.vae import SWING_FFT, wrist_swing_loss

    T = 100
    t = torch.arange(T, dtype=torch.float32) / 20.0
    base = torch.zeros(1, T, 22, 3)
    base[..., 0, 1] = 0.9                                  # the root, standing still
    flick = base.clone()
    flick[0, :, 21, 0] = 0.3 + 0.02 * torch.sin(2 * np.pi * 3.0 * t)
    late = base.clone()
    late[0, :, 21, 0] = 0.3 + 0.02 * torch.sin(2 * np.pi * 3.0 * t + np.pi)
    still = base.clone()
    still[0, :, 21, 0] = 0.3
    mask = torch.ones(1, T, dtype=torch.bool)
    assert float(wrist_swing_loss(flick, flick, mask)) == 0.0
    lost = float(wrist_swing_loss(still, flick, mask))
    shifted = float(wrist_swing_loss(late, flick, mask))
    assert lost > 0.002 and shifted < 0.05 * lost
    per_frame = lambda a, b: float((a[:, 1:, 21] - a[:, :-1, 21] - (b[:, 1:, 21] - b[:, :-1, 21])).abs().mean())
    assert per_frame(late, flick) > per_frame(still, flick)   # what a per-frame loss would say
    # only windows inside the clip count
    short = mask.clone()
    short[:, 60:] = False
    junk = flick.clone()
    junk[:, 60:] += torch.randn(1, T - 60, 22, 3)
    assert float(wrist_swing_loss(junk, flick, short)) == pytest.approx(0.0, abs=1e-6)
    assert float(wrist_swing_loss(still[:, : SWING_FFT - 1], flick[:, : SWING_FFT - 1], mask[:, : SWING_FFT - 1])) == 0.0
    p = still.clone().requires_grad_(True)
    wrist_swing_loss(p, still, mask).backward()
    assert torch.isfinite(p.grad).all()


def test_an_init_from_stage_resumed_before_its_final_keeps_the_init_s_normalization(tmp_path, hml3d_ref):
    """--init-from trains with the trained VAE's Mean/Std; resumed before its first final/ exists,
    the stage reads that pair back from the stage folder, not the data folder's (which differs)."""
    data, run, base, env, _ = _cli_run(tmp_path, hml3d_ref, "specific")
    src = run / "vae_specific" / "final"
    want = load_file(str(src / "normalization.safetensors"))
    mean, std = np.load(data / "Mean.npy"), np.load(data / "Std.npy")
    np.save(data / "Mean.npy", (mean + 0.5 * std).astype(mean.dtype))
    new = [a if a != str(run) else str(tmp_path / "runs2") for a in base]
    r = subprocess.run(new + ["--init-from", str(src), "--max-steps", "2"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    stage = tmp_path / "runs2" / "vae_specific"
    shutil.rmtree(stage / "final")  # as if the first run had stopped before writing final/
    r = subprocess.run(new + ["--resume", "--max-steps", "4"], cwd=ROOT, capture_output=True, text=True,
                       timeout=120, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    got = load_file(str(stage / "final" / "normalization.safetensors"))
    assert torch.equal(got["mean"], want["mean"]) and torch.equal(got["std"], want["std"])


def test_init_from_a_trained_vae_fine_tunes_its_decoder_in_a_new_run(tmp_path, hml3d_ref):
    """--init-from FINAL --decoder-only: a new stage folder starts from a trained VAE's weights, keeps
    its encoder, Mean/Std and latent scale (the data folder's Mean/Std changed since), trains the
    decoder; wrong combinations and folders are refused with what to do."""
    data, run, base, env, _ = _cli_run(tmp_path, hml3d_ref, "specific")
    src = run / "vae_specific" / "final"
    first = load_file(str(src / "model.safetensors"))
    scale = json.loads((src / "config.json").read_text())["latent_scale"]
    mean, std = np.load(data / "Mean.npy"), np.load(data / "Std.npy")
    np.save(data / "Mean.npy", (mean + 0.5 * std).astype(mean.dtype))
    new = [a if a != str(run) else str(tmp_path / "runs2") for a in base]
    r = subprocess.run(new + ["--init-from", str(src), "--decoder-only", "--max-steps", "3"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    final = tmp_path / "runs2" / "vae_specific" / "final"
    after = load_file(str(final / "model.safetensors"))
    changed = {k for k in first if not torch.equal(first[k], after[k])}
    vae = load_trained_vae(final)
    enc = {id(p) for p in vae.encoder_parameters()}
    enc_names = {n for n, p in vae.named_parameters() if id(p) in enc}
    assert changed and enc_names and not changed & enc_names, sorted(changed & enc_names)
    assert json.loads((final / "config.json").read_text())["latent_scale"] == scale
    assert torch.equal(load_file(str(final / "normalization.safetensors"))["mean"],
                       load_file(str(src / "normalization.safetensors"))["mean"])
    assert "weights from" in (tmp_path / "runs2" / "vae_specific" / "train.log").read_text()
    for extra, msg in [(["--init-from", str(src), "--resume"], "give one of them"),
                       (["--init-from", str(tmp_path / "nowhere")], "missing; give a VAE's final/ folder"),
                       (["--decoder-only"], "give --resume or --init-from")]:
        r = subprocess.run(new + extra + ["--max-steps", "1"], cwd=ROOT, capture_output=True, text=True,
                           timeout=120, env=env)
        assert r.returncode != 0 and msg in r.stderr, (extra, r.stderr[-500:])


class _NamedClips(list):
    """Clips that know their dataset item names, as DatasetClips does."""

    def __init__(self, clips, names):
        super().__init__(clips)
        self.names = list(names)


def test_boost_draws_the_boosted_class_more_often(tmp_path, ref_clips):
    from core.train.sampling import boosted_weights

    clips, mean, std = ref_clips
    names = ["Mdataset-1_wave-both-hands_active_001", "dataset-1_walk_active_001", "dataset-1_walk_sad_002",
             "comp_000001", "dataset-2_run_happy_003", "Mdataset-1_wave-left-hand_proud_004"]
    # The mirrored left wave is a right wave: boosting "wave-right-hand" weighs the last clip.
    p = boosted_weights(names, {"wave-both-hands": 4.0, "wave-right-hand": 4.0})
    assert np.allclose(p, np.array([4, 1, 1, 1, 1, 4]) / 12)
    with pytest.raises(ValueError, match=r"wave-both-hand'\].*the classes are"):
        boosted_weights(names, {"wave-both-hand": 3.0})
    with pytest.raises(ValueError, match="positive"):
        boosted_weights(names, {"walk": 0.0})
    # A style key multiplies its class's factor, for that style's clips only (the mirror keeps the style).
    p = boosted_weights(names, {"walk": 2.0, "walk/sad": 3.0, "wave-right-hand/proud": 5.0})
    assert np.allclose(p, np.array([1, 2, 6, 1, 1, 5]) / 16)
    with pytest.raises(ValueError, match=r"walk/happy'\].*class/style"):
        boosted_weights(names, {"walk/happy": 2.0})

    named = _NamedClips(clips, names)
    tr = _trainer(tmp_path / "b", named, mean, std, boost={"wave-both-hands": 20.0, "wave-right-hand": 20.0})
    draws = [i for e in range(20) for b in tr.epoch_batches(e) for i in b]
    assert len(draws) == 20 * len(clips)
    share = np.mean([i in (0, 5) for i in draws])
    assert share > 0.85   # 40/44 expected; uniform draws would give 1/3
    assert tr.epoch_batches(3) == _trainer(tmp_path / "c", named, mean, std,
                                           boost={"wave-both-hands": 20.0, "wave-right-hand": 20.0}).epoch_batches(3)
    plain = _trainer(tmp_path / "d", named, mean, std)
    assert sorted(i for b in plain.epoch_batches(0) for i in b) == list(range(len(clips)))  # every clip once
    with pytest.raises(ValueError, match="named clips"):
        _trainer(tmp_path / "e", clips, mean, std, boost={"walk": 2.0})


def test_boost_in_a_recipe_is_checked():
    with pytest.raises(ValueError, match="boost must map"):
        VAETrainConfig.from_dict({"boost": ["wave-both-hands"]})
    assert VAETrainConfig.from_dict({"boost": {"walk": 2}}).boost == {"walk": 2}


def test_resize_tokens_resamples_the_per_token_parameters():
    """--init-from a VAE with another token count: the posterior queries (mean half and log-variance
    half apart) and the decoder's token positions are resampled along the tokens, the rest kept."""
    import dataclasses

    from core.train.vae import resize_tokens

    torch.manual_seed(0)
    small = MotionVAE(vae_preset("tiny", "specific"))
    q = small.cfg.num_tokens
    big = MotionVAE(dataclasses.replace(small.cfg, num_tokens=2 * q))
    state = resize_tokens(small.state_dict(), q, 2 * q)
    big.load_state_dict(state)  # every shape fits
    old = small.state_dict()
    for name, half in (("dist_queries", slice(0, q)), ("dist_queries", slice(q, 2 * q)), ("latent_pos", slice(0, q))):
        src = old[name][half]
        dst = state[name][slice(2 * half.start, 2 * half.stop)] if name == "dist_queries" else state[name]
        assert torch.allclose(dst[0], src[0]) and torch.allclose(dst[-1], src[-1])  # the ends stay
        assert torch.allclose(dst.mean(0), src.mean(0), atol=0.2 * src.abs().max())
    assert all(torch.equal(state[k], v) for k, v in old.items() if k not in ("dist_queries", "latent_pos"))
    x, mask = torch.randn(2, 40, small.cfg.nfeats), torch.ones(2, 40, dtype=torch.bool)
    mu, _ = big.encode(x, mask)
    assert mu.shape == (2, 2 * q, small.cfg.latent_dim) and big.decode(mu, mask).shape == x.shape


def test_boost_actions_draws_items_whose_descriptions_name_the_action(tmp_path, hml3d_ref):
    """boost_actions weighs items by what their descriptions name (core.data.action_families), read
    from the folder's texts/: a kick item drawn 8 times as often, a jump-and-kick one by the larger
    factor, not the product; a family no item names, or an unknown one, is refused."""
    import shutil
    from core.train.sampling import action_factors, boosted_weights
    from core.train.vae import DatasetClips

    assert np.allclose(action_factors([["kick"], [], ["jump", "kick"], ["walk backwards"]], {"kick": 8, "jump": 2}),
                       [8, 1, 8, 1])
    with pytest.raises(ValueError, match=r"\['throw'\] that no training item"):
        action_factors([["kick"]], {"throw": 4})
    with pytest.raises(ValueError, match="positive"):
        action_factors([["kick"]], {"kick": -1})
    with pytest.raises(ValueError, match="boost_actions must map action families"):
        VAETrainConfig.from_dict({"boost_actions": {"kicks": 2}})

    root = tmp_path / "data"
    (root / "new_joint_vecs").mkdir(parents=True)
    (root / "texts").mkdir()
    for f in ("Mean.npy", "Std.npy"):
        shutil.copy(hml3d_ref / f, root / f)
    texts = {"cmu_01_01_h0": ["a person kicks with the right leg", "someone kicks high"],
             "cmu_01_02_h0": ["a person walks forward", "a man walks"],
             "cmu_01_03_h0": ["a man kicks a ball", "a person jumps"],   # half each: both families
             "cmu_01_04_h0": ["a person does jumping jacks", "someone does jumping jacks"]}
    x = np.load(hml3d_ref / "new_joint_vecs" / "012314.npy")
    for n, ts in texts.items():
        np.save(root / "new_joint_vecs" / f"{n}.npy", x[:80])
        (root / "texts" / f"{n}.txt").write_text("".join(f"{t}#a/DET#0.0#0.0\n" for t in ts))
    (root / "train.txt").write_text("\n".join(texts) + "\n")
    clips = DatasetClips(root, "train")
    assert clips.families() == [["kick"], [], ["jump", "kick"], []]
    mean, std = load_normalization(root)
    tr = _trainer(tmp_path / "run", clips, mean, std, boost_actions={"kick": 8.0})
    assert np.allclose(tr.weights, np.array([8, 1, 8, 1]) / 18)
    draws = [i for e in range(30) for b in tr.epoch_batches(e) for i in b]
    assert np.mean([i in (0, 2) for i in draws]) > 0.8   # 16/18 expected; uniform draws would give 1/2
    assert np.allclose(boosted_weights(clips.names, {}, [1, 1, 1, 3]), np.array([1, 1, 1, 3]) / 6)
    with pytest.raises(ValueError, match="no training item"):
        _trainer(tmp_path / "run2", clips, mean, std, boost_actions={"throw": 2.0})


def test_joint_mse_weighs_one_far_miss_above_many_small_ones(ref_clips):
    """joint_mse_weight: an ankle 80 cm short on 2 frames (a kick the decoder left at the knee) costs
    more than 2 cm on every frame, though the two cost about the same in L1; off, no term."""
    x, mask, mu, logvar, mean, std = _two_clips(ref_clips)
    loss = VAELoss(VAETrainConfig(joint_weight=1.0, joint_mse_weight=10.0), mean, std)
    _, same = loss(x, x, mask, mu, logvar)
    assert float(same["j_mse"]) == 0.0
    col = 4 + (8 - 1) * 3 + 1                      # the right ankle's height, root-relative
    s = torch.as_tensor(std[col])
    far, small = x.clone(), x.clone()
    far[:, 30:32, col] -= 0.8 / s
    small[..., col] -= 0.8 * 2 / 64 / s            # the same total L1, spread over the 64 frames
    _, t_far = loss(far, x, mask, mu, logvar)
    _, t_small = loss(small, x, mask, mu, logvar)
    assert float(t_far["j_local"]) == pytest.approx(float(t_small["j_local"]), rel=1e-3)
    assert float(t_far["j_mse"]) > 20 * float(t_small["j_mse"])
    _, off = VAELoss(VAETrainConfig(joint_weight=1.0), mean, std)(far, x, mask, mu, logvar)
    assert "j_mse" not in off
