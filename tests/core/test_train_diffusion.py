"""Diffusion training stage + export on a tiny fixture dataset, loaded back through the pipeline."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from core.models.vae import MotionVAE, vae_preset
from core.train.common import atomic_write_json, save_weights

ROOT = Path(__file__).resolve().parents[2]
CAPTIONS = [
    "a person walks forward then sits down",
    "a man jumps up and down",
    "someone waves the right hand slowly",
    "a person turns around and walks back",
    "a person kicks with the left leg",
    "the man crouches then stands up",
]


@pytest.fixture(scope="module")
def run_and_data(tmp_path_factory, hml3d_ref):
    """A 6-clip HumanML3D-layout folder cut from the reference sample, and random tiny VAEs
    written as trained-stage outputs (RUN/vae_<level>/final)."""
    root = tmp_path_factory.mktemp("diffusion")
    data, run = root / "data", root / "run"
    feats = np.load(hml3d_ref / "new_joint_vecs" / "012314.npy", allow_pickle=False).astype(np.float32)
    (data / "new_joint_vecs").mkdir(parents=True)
    (data / "texts").mkdir()
    names = []
    for i, (s, n) in enumerate([(0, 96), (20, 80), (40, 120), (60, 64), (10, 150), (90, 79)]):
        name = f"clip{i:02d}"
        np.save(data / "new_joint_vecs" / f"{name}.npy", feats[s: s + n])
        (data / "texts" / f"{name}.txt").write_text(f"{CAPTIONS[i]}#x#0.0#0.0\n{CAPTIONS[(i + 1) % 6]}#x#0.0#0.0\n")
        names.append(name)
    (data / "train.txt").write_text("\n".join(names[:5]) + "\n")
    (data / "val.txt").write_text(names[5] + "\n")
    (data / "test.txt").write_text(names[5] + "\n")
    for f in ("Mean.npy", "Std.npy"):
        (data / f).write_bytes((hml3d_ref / f).read_bytes())
    torch.manual_seed(0)
    for lvl in ("motion", "action", "specific"):
        cfg = vae_preset("tiny", lvl, latent_scale=0.5)
        final = run / f"vae_{lvl}" / "final"
        save_weights(final / "model.safetensors", MotionVAE(cfg))
        atomic_write_json(final / "config.json", cfg.to_dict())
    return run, data


def _train(run, data, *extra):
    from core.train.__main__ import main

    return main(["diffusion", "--config", str(ROOT / "configs" / "diffusion_tiny.json"), "--data", str(data),
                 "--run", str(run), "--threads", "1", *extra])


def test_train_export_and_generate(run_and_data, tmp_path):
    run, data = run_and_data
    assert _train(run, data, "--epochs", "2") == 0
    final = run / "diffusion" / "final"
    metrics = json.loads((final / "metrics.json").read_text())
    assert metrics["epoch"] == 2 and len(metrics["history"]) == 2
    assert {"motion", "action", "specific", "total"} <= set(metrics["val"])
    cfg = json.loads((final / "config.json").read_text())
    assert cfg["vae_action"]["latent_scale"] == 0.5
    cache = run / "diffusion" / "cache"
    assert (cache / "latents_train.safetensors").is_file() and (cache / "text_train.safetensors").is_file()
    manifest = json.loads((final / "manifest.json").read_text())
    assert manifest["stage"] == "diffusion" and manifest["data_hash"].startswith("sha256:")

    from core.train.__main__ import main
    out = tmp_path / "model"
    assert main(["export", "--run", str(run), "--out", str(out), "--fp16"]) == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["dtype"] == "float16" and "diffusion" in man["stages"] and man["random"] is False
    assert "CC BY-NC 4.0" in (out / "LICENSE").read_text() and "2306.08861" in (out / "LICENSE").read_text()

    from core.models.io import load_model, stored_keys
    from core.pipeline import GuidedMotionPipeline
    from core.train.diffusion import load_trained_diffusion

    loaded = load_model(out)
    ref = load_trained_diffusion(run)
    ref_sd, got = ref.state_dict(), loaded.model.state_dict()
    keys = stored_keys(loaded.model)
    assert len(keys) > 100
    for k in keys:  # fp16 on disk, fp32 in memory, equal up to fp16 rounding
        assert got[k].dtype == torch.float32
        assert torch.allclose(got[k], ref_sd[k], atol=1e-3, rtol=1e-3), k
    mean = np.load(data / "Mean.npy")
    assert np.allclose(loaded.mean.numpy(), mean)
    pipe = GuidedMotionPipeline.from_pretrained(out, device="cpu")
    r = pipe.generate("a person walks forward then sits down", seed=0, steps=(3, 3, 3))
    assert r.joints.shape[1:] == (22, 3) and np.isfinite(r.joints).all()
    assert 40 <= len(r.joints) <= 196  # the fitted length rule, clipped

    # A VAE whose encoder trained after the diffusion stage: export refuses it and says what to run.
    import shutil
    moved = tmp_path / "moved"
    shutil.copytree(run, moved, ignore=shutil.ignore_patterns("cache", "checkpoint"))
    vcfg = moved / "vae_specific" / "final" / "config.json"
    vcfg.write_text(json.dumps({**json.loads(vcfg.read_text()), "latent_scale": 0.7}))
    with pytest.raises(ValueError, match="not the VAE that diffusion was trained on.*diffusion_specific"):
        load_trained_diffusion(moved)
    assert main(["export", "--run", str(moved), "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()


def test_resume_continues_identically(run_and_data, tmp_path):
    import shutil

    run, data = run_and_data
    a, b = tmp_path / "a", tmp_path / "b"
    for r in (a, b):
        for lvl in ("motion", "action", "specific"):
            shutil.copytree(run / f"vae_{lvl}", r / f"vae_{lvl}")
    _train(a, data, "--max-steps", "3")
    _train(b, data, "--max-steps", "2")
    _train(b, data, "--max-steps", "3", "--resume")
    from safetensors.torch import load_file

    wa = load_file(str(a / "diffusion" / "final" / "model.safetensors"))
    wb = load_file(str(b / "diffusion" / "final" / "model.safetensors"))
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_errors_say_what_to_do(run_and_data, tmp_path):
    run, data = run_and_data
    with pytest.raises(FileNotFoundError, match="train the motion VAE first"):
        _train(tmp_path / "empty", data)
    with pytest.raises(SystemExit, match="data folder not found"):
        _train(run, tmp_path / "nodata")
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        import shutil
        r = tmp_path / "fresh"
        for lvl in ("motion", "action", "specific"):
            shutil.copytree(run / f"vae_{lvl}", r / f"vae_{lvl}")
        _train(r, data, "--resume")
    from core.train.export import export_model
    with pytest.raises(FileNotFoundError, match="train the diffusion stage first|normalisation"):
        export_model(tmp_path / "empty", tmp_path / "out", data=data)


@pytest.mark.slow
def test_torchrun_two_processes(run_and_data, tmp_path):
    """The same script under torchrun (2 CPU processes, gloo): trains and writes a usable final/."""
    import os
    import shutil
    import subprocess
    import sys

    run, data = run_and_data
    r = tmp_path / "ddp"
    for lvl in ("motion", "action", "specific"):
        shutil.copytree(run / f"vae_{lvl}", r / f"vae_{lvl}")
    if (run / "diffusion" / "cache").is_dir():  # skip the text precompute when an earlier test made it
        shutil.copytree(run / "diffusion" / "cache", r / "diffusion" / "cache")
    torchrun = Path(sys.executable).parent / "torchrun"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    out = subprocess.run([str(torchrun), "--standalone", "--nproc_per_node", "2", "-m", "core.train", "diffusion",
                          "--config", str(ROOT / "configs" / "diffusion_tiny.json"), "--data", str(data),
                          "--out", str(r), "--max-steps", "2", "--device", "cpu"],  # torchrun claims --run
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    from core.train.diffusion import load_trained_diffusion

    model = load_trained_diffusion(r)
    assert json.loads((r / "diffusion" / "final" / "metrics.json").read_text())["step"] == 2
    assert all(torch.isfinite(p).all() for p in model.parameters())


def test_cache_reuses_text_when_a_vae_changes(run_and_data, tmp_path):
    import shutil

    from core.train.diffusion import build_cache, load_vaes

    run, data = run_and_data
    r = tmp_path / "c"
    for lvl in ("motion", "action", "specific"):
        shutil.copytree(run / f"vae_{lvl}", r / f"vae_{lvl}")
    logs = []
    first = build_cache(r, data, "train", load_vaes(r), "minilm", log=logs.append)
    again = build_cache(r, data, "train", load_vaes(r), "minilm", log=logs.append)
    assert torch.equal(first.latents["action"], again.latents["action"])
    assert any("latents from the cache" in m for m in logs) and any("caption graphs from the cache" in m for m in logs)
    # a retrained action VAE: latents recomputed, captions not re-encoded
    torch.manual_seed(5)
    cfg = vae_preset("tiny", "action", latent_scale=0.5)
    save_weights(r / "vae_action" / "final" / "model.safetensors", MotionVAE(cfg))
    logs.clear()
    third = build_cache(r, data, "train", load_vaes(r), "minilm", log=logs.append)
    assert any("encoded" in m and "clips" in m for m in logs)
    assert not any("parsed and encoded" in m for m in logs)
    assert not torch.equal(third.latents["action"], first.latents["action"])
    assert torch.equal(third.latents["motion"], first.latents["motion"])
    assert len(third.graphs) == len(first.graphs) and len(first) == 5


def _trained_and_exported(run_and_data, tmp_path):
    """A copy of the fixture run with a 2-step diffusion stage, exported (inference parts only)."""
    import shutil

    from core.train.__main__ import main

    run, data = run_and_data
    r = tmp_path / "run"
    for lvl in ("motion", "action", "specific"):
        shutil.copytree(run / f"vae_{lvl}", r / f"vae_{lvl}")
    _train(r, data, "--max-steps", "2")
    first = tmp_path / "first"
    assert main(["export", "--run", str(r), "--out", str(first)]) == 0
    return r, data, first


def test_export_with_the_diffusion_of_a_folder(run_and_data, tmp_path, capsys):
    """After a decoder-only VAE stage: the denoisers come from the earlier folder, the VAEs from the
    run; a VAE whose latent scale moved is refused (its denoisers learnt another latent space)."""
    from safetensors.torch import load_file

    from core.models.io import load_model, vae_part_keys
    from core.train.__main__ import main

    r, data, first = _trained_and_exported(run_and_data, tmp_path)
    # a decoder-only stage: VAE_s's decoder moves, its encoder and latent scale do not
    vfinal = r / "vae_specific" / "final"
    w = load_file(str(vfinal / "model.safetensors"))
    dec = vae_part_keys(load_model(first).model.vaes["specific"], "decoder")
    w[dec[0]] = w[dec[0]] + 0.25
    save_weights(vfinal / "model.safetensors", w)
    again = tmp_path / "again"
    assert main(["export", "--run", str(r), "--out", str(again), "--full", "--diffusion-from", str(first)]) == 0
    a, b = load_model(first), load_model(again)
    sa, sb = a.model.state_dict(), b.model.state_dict()
    for k in sa:
        if k.startswith("vaes.specific.") and k[len("vaes.specific."):] == dec[0]:
            assert torch.allclose(sb[k], sa[k] + 0.25), k
        elif not k.startswith(("vaes.motion.", "vaes.specific.")):
            assert torch.equal(sa[k], sb[k]), k
    assert b.model.parts["vae_specific"] == "full" and b.model.parts["vae_motion"] == "full"
    man = json.loads((again / "manifest.json").read_text())
    assert man["diffusion_from"]["folder"] == str(first)
    moved = man["diffusion_from"]["vae_max_change_fp16"]
    assert moved["action"] == 0.0 and moved["motion"] is None and 0.2 < moved["specific"] < 0.3
    assert man["stages"]["diffusion"]["exported_from"] == str(first)
    assert np.allclose(b.mean.numpy(), a.mean.numpy())
    # a VAE re-trained with its encoder (another latent scale) is refused, with what to do
    cfg = json.loads((r / "vae_action" / "final" / "config.json").read_text())
    cfg["latent_scale"] = 0.5 + 1e-6
    atomic_write_json(r / "vae_action" / "final" / "config.json", cfg)
    capsys.readouterr()
    assert main(["export", "--run", str(r), "--out", str(tmp_path / "no"), "--diffusion-from", str(first)]) == 2
    err = capsys.readouterr().err
    assert "vae_action" in err and "re-run the diffusion stage" in err and not (tmp_path / "no").exists()


def test_train_one_level_from_a_folder(run_and_data, tmp_path, capsys):
    """--init-from + --train-levels: after VAE_s trained with its encoder (a new latent space), only
    the specific denoiser re-trains; the GAT and the other denoisers stay bit-identical, the config
    keeps the folder's word bag and length rule, and the export names where the stage started."""
    from safetensors.torch import load_file

    from core.models.io import load_model
    from core.train.__main__ import main

    r, data, first = _trained_and_exported(run_and_data, tmp_path)
    # VAE_s re-trained with its encoder: new weights, another latent scale
    torch.manual_seed(7)
    cfg = vae_preset("tiny", "specific", latent_scale=0.7)
    save_weights(r / "vae_specific" / "final" / "model.safetensors", MotionVAE(cfg))
    atomic_write_json(r / "vae_specific" / "final" / "config.json", cfg.to_dict())
    # the action denoiser alone cannot be re-fitted: the specific one would see the new latents untrained
    with pytest.raises(SystemExit, match="specific"):
        _train(r, data, "--stage", "diffusion_a", "--init-from", str(first), "--train-levels", "action",
               "--max-steps", "1")
    for bad, says in ((["--train-levels", "specific"], "needs --init-from"),
                      (["--init-from", str(first), "--train-levels", "hands"], "comma list of motion"),
                      (["--stage", "vae_specific"], "plain folder name")):
        capsys.readouterr()
        with pytest.raises(SystemExit):
            _train(r, data, *(["--stage", "diffusion_s"] if "--stage" not in bad else []), *bad, "--max-steps", "1")
        assert says in capsys.readouterr().err
    assert _train(r, data, "--stage", "diffusion_s", "--init-from", str(first), "--train-levels", "specific",
                  "--max-steps", "2", "--lr", "1e-2") == 0
    before = load_model(first).model
    after = load_file(str(r / "diffusion_s" / "final" / "model.safetensors"))
    kept = moved = 0
    for k, v in before.state_dict().items():
        if k.startswith("vaes."):
            continue
        if k.startswith("denoisers.specific."):
            moved += not torch.equal(after[k], v)
        else:
            assert torch.equal(after[k], v), k
            kept += 1
    assert kept > 10 and moved > 5
    scfg = json.loads((r / "diffusion_s" / "final" / "config.json").read_text())
    fcfg = json.loads((first / "config.json").read_text())
    assert scfg["vae_specific"]["latent_scale"] == 0.7 and scfg["vae_action"] == fcfg["vae_action"]
    assert scfg["words"] == fcfg["words"] and scfg["length"] == fcfg["length"]
    # resumable like the full stage
    assert _train(r, data, "--stage", "diffusion_s", "--init-from", str(first), "--train-levels", "specific",
                  "--max-steps", "3", "--resume") == 0
    assert json.loads((r / "diffusion_s" / "final" / "metrics.json").read_text())["step"] == 3
    # DIR replaced after the stage trained (as when the stage's export is copied over it): the export
    # still names the diffusion stage it started from
    fman = json.loads((first / "manifest.json").read_text())
    started = fman["stages"]["diffusion"]
    fman["stages"]["diffusion"] = {"command": "something else"}
    atomic_write_json(first / "manifest.json", fman)
    out = tmp_path / "out"
    assert main(["export", "--run", str(r), "--out", str(out), "--diffusion-stage", "diffusion_s",
                 "--cfg-scale", '{"motion": 2.5, "action": 2.5, "specific": 1.5}']) == 0
    lm = load_model(out)
    assert lm.config.vae("specific").latent_scale == 0.7
    assert lm.config.guidance_scale("specific") == 1.5 and lm.config.guidance_scale("motion") == 2.5
    for bad in ('{"specific": 1.5}', "strong", "-1"):   # every level, a number, > 0
        capsys.readouterr()
        assert main(["export", "--run", str(r), "--out", str(tmp_path / "no"), "--diffusion-stage", "diffusion_s",
                     "--cfg-scale", bad]) == 2
        assert "cfg" in capsys.readouterr().err and not (tmp_path / "no").exists()
    d = json.loads((out / "manifest.json").read_text())["stages"]["diffusion"]
    assert d["init_from"] == str(first) and d["train_levels"] == ["specific"] and d["stage"] == "diffusion_s"
    assert d["init_stage"] == started and "diffusion" in d["init_stage"]["command"]
    assert main(["export", "--run", str(r), "--out", str(tmp_path / "no"), "--diffusion-stage", "nothing"]) == 2


def _copy_vaes(run, dest):
    import shutil

    for lvl in ("motion", "action", "specific"):
        shutil.copytree(run / f"vae_{lvl}", dest / f"vae_{lvl}")
    return dest


def _write_norm(run, mean, std, levels=("motion", "action", "specific")):
    for lvl in levels:
        save_weights(run / f"vae_{lvl}" / "final" / "normalization.safetensors",
                     {"mean": torch.as_tensor(mean, dtype=torch.float32), "std": torch.as_tensor(std, dtype=torch.float32)})


def test_latents_and_export_use_the_vaes_normalization(run_and_data, tmp_path):
    """A data folder rebuilt after the VAEs trained has another Mean/Std: the latents are encoded with
    the pair the VAEs stored, and the export ships that pair, not the data folder's."""
    import shutil

    from core.models.io import load_model
    from core.train.__main__ import main
    from core.train.diffusion import build_cache, load_vaes

    run, data = run_and_data
    mean, std = np.load(data / "Mean.npy"), np.load(data / "Std.npy")
    vmean, vstd = mean + 0.5 * std, std * 1.25            # what "the VAEs were trained with"
    plain = build_cache(_copy_vaes(run, tmp_path / "plain"), data, "train", load_vaes(run), "minilm", log=lambda m: None)
    r = _copy_vaes(run, tmp_path / "r")
    _write_norm(r, vmean, vstd)
    logs = []
    ours = build_cache(r, data, "train", load_vaes(r), "minilm", log=logs.append)
    assert any("differ from the VAEs'" in m for m in logs)
    # the same latents as from a data folder whose own Mean/Std are the VAEs' pair
    d2 = tmp_path / "data2"
    shutil.copytree(data, d2)
    np.save(d2 / "Mean.npy", vmean.astype(np.float32))
    np.save(d2 / "Std.npy", vstd.astype(np.float32))
    same = build_cache(_copy_vaes(run, tmp_path / "same"), d2, "train", load_vaes(run), "minilm", log=lambda m: None)
    for lvl in ("motion", "action", "specific"):
        assert torch.allclose(ours.latents[lvl], same.latents[lvl], atol=1e-6), lvl
        assert not torch.allclose(ours.latents[lvl], plain.latents[lvl], atol=1e-3), lvl
    _train(r, data, "--max-steps", "1")
    assert main(["export", "--run", str(r), "--out", str(tmp_path / "out")]) == 0
    lm = load_model(tmp_path / "out")
    assert np.allclose(lm.mean.numpy(), vmean, atol=1e-6) and np.allclose(lm.std.numpy(), vstd, atol=1e-6)
    # levels trained on different builds cannot share one normalisation: refused, with what to do
    _write_norm(r, mean, std, levels=("action",))
    with pytest.raises(SystemExit, match="vae_action was trained with another Mean/Std"):
        main(["export", "--run", str(r), "--out", str(tmp_path / "no")])


def test_vaes_from_model_seed_a_diffusion_run(run_and_data, tmp_path, capsys):
    """`vaes-from-model`: a --full folder's VAEs become RUN/vae_*/final (weights, config, the folder's
    Mean/Std), a diffusion stage trains on them, and the export keeps the folder's normalisation."""
    from core.models.io import load_model
    from core.train.__main__ import main
    from core.train.diffusion import load_vaes

    run, data = run_and_data
    r = _copy_vaes(run, tmp_path / "src")
    _write_norm(r, np.load(data / "Mean.npy") + 0.1, np.load(data / "Std.npy"))
    _train(r, data, "--max-steps", "1")
    full, slim = tmp_path / "full", tmp_path / "slim"
    assert main(["export", "--run", str(r), "--out", str(full), "--full"]) == 0
    assert main(["export", "--run", str(r), "--out", str(slim)]) == 0
    seeded = tmp_path / "seeded"
    assert main(["vaes-from-model", "--model", str(full), "--run", str(seeded)]) == 0
    lm, vaes = load_model(full), load_vaes(seeded)
    for lvl in ("motion", "action", "specific"):
        ref = lm.model.vaes[lvl].state_dict()
        got = vaes[lvl].state_dict()
        assert all(torch.equal(ref[k], got[k]) for k in ref), lvl
        assert vaes[lvl].cfg.latent_scale == lm.model.cfg.vae(lvl).latent_scale
        man = json.loads((seeded / f"vae_{lvl}" / "final" / "manifest.json").read_text())
        assert man["seeded_from"] == str(full) and man["stage"] == f"vae_{lvl}"
    _train(seeded, data, "--max-steps", "1")
    assert main(["export", "--run", str(seeded), "--out", str(tmp_path / "again")]) == 0
    assert torch.equal(load_model(tmp_path / "again").mean, lm.mean)
    # what cannot work says what to do, and writes nothing
    capsys.readouterr()
    with pytest.raises(SystemExit, match="exists: give another --run, or --force"):
        main(["vaes-from-model", "--model", str(full), "--run", str(seeded)])
    with pytest.raises(SystemExit, match="export the run with --full"):
        main(["vaes-from-model", "--model", str(slim), "--run", str(tmp_path / "none")])
    assert not (tmp_path / "none").exists()


def test_sampling_weights_hold_the_compositions_share():
    from core.train.diffusion import sampling_weights

    names = ([f"comp_train_{i:05d}" for i in range(30)] + [f"dataset-1_bow_normal_{i:03d}" for i in range(2)]
             + [f"dataset-1_walk_normal_{i:03d}" for i in range(8)])
    natural = sampling_weights(names, 0.5)
    assert natural[:30].sum() == pytest.approx(0.75)          # their share of the items
    held = sampling_weights(names, 0.5, comp_share=0.4)
    assert held.sum() == pytest.approx(1.0) and held[:30].sum() == pytest.approx(0.4)
    assert np.allclose(held[:30], held[0])
    # among the single clips the class balance is unchanged: bow 2 clips, walk 8 -> per clip 2x
    assert held[30] / held[32] == pytest.approx(2.0) and natural[30] / natural[32] == pytest.approx(2.0)
    with pytest.raises(ValueError, match="comp_share"):
        sampling_weights(names, 0.5, comp_share=1.0)


def test_recipe_reads_key_sets_the_levels_node_kinds(tmp_path):
    from core.train.diffusion import load_recipe

    vaes = {lvl: vae_preset("tiny", lvl) for lvl in ("motion", "action", "specific")}
    root = Path(__file__).resolve().parents[2]
    cfg, _ = load_recipe(root / "configs" / "diffusion_small.json", vaes)   # the shipped recipe
    assert cfg.denoiser("motion").node_kinds == (0, 1)
    assert cfg.denoiser("action").node_kinds == (0, 1) and cfg.denoiser("specific").node_kinds == (0, 1, 2)
    cfg, _ = load_recipe(root / "configs" / "diffusion_tiny.json", vaes)    # no "reads": the paper's
    assert cfg.denoiser("motion").node_kinds == (0,) and cfg.denoiser("motion").reads is None
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"preset": "tiny", "reads": {"global": [0, 1]}}))
    with pytest.raises(ValueError, match="must map levels"):
        load_recipe(bad, vaes)


def test_length_rule_per_verb_sequence():
    """A prompt of several actions whose verb sequence the training captions hold lasts that
    sequence's median length (the data's "walks forward, then turns left" is one ~106-frame clip,
    not a walk plus a turn); other sequences keep the sum of the verbs' lengths; fewer than three
    items behind a sequence give no entry."""
    from types import SimpleNamespace

    from core.graph import parse
    from core.models.config import LengthConfig
    from core.train.diffusion import fit_length_rule

    caps = ["a person walks forward", "a person turns left", "a person bows",
            "a person walks forward, then turns left", "a person walks forward, then bows"]
    graphs = [parse(c) for c in caps]
    assert [a.verb for a in graphs[3].actions] == ["walk", "turn"]
    items = [(140, 0), (150, 0), (144, 0), (80, 1), (84, 1), (82, 1), (96, 2), (90, 2), (93, 2),
             (100, 3), (106, 3), (112, 3), (170, 4), (175, 4)]
    table = SimpleNamespace(lengths=[n for n, _ in items], item_captions=[[c] for _, c in items], graphs=graphs)
    rule = fit_length_rule(table, LengthConfig(max_frames=300))
    assert rule.per_sequence == {"walk>turn": 106.0}          # walk>bow: two items only
    assert rule.predict_graph(graphs[3]) == 106
    assert rule.predict_graph(graphs[4]) == 144 + 93 - 10      # the per-verb sum, less one cross-fade
    assert rule.predict_graph(graphs[0]) == 144
    assert LengthConfig.from_dict(rule.to_dict()) == rule
    old = {k: v for k, v in rule.to_dict().items() if k != "per_sequence"}   # a folder from before
    assert LengthConfig.from_dict(old).predict_graph(graphs[3]) == 144 + 82 - 10


def test_length_rule_in_sequence():
    """Where the cache knows each item's action ranges, the rule keeps the median frames of each
    verb inside items of several actions (a walk cropped to ~40 frames beside a gesture, not its
    144 alone), from the captions that name as many actions as the item holds; fewer than three
    samples give no entry; a cache from before (no ranges) gives an empty table."""
    from types import SimpleNamespace

    from core.graph import parse
    from core.models.config import LengthConfig
    from core.train.diffusion import fit_length_rule, item_action_frames

    caps = ["a person walks forward", "a person walks forward, then bows", "a person bows, then walks forward",
            "a person walks forward, then turns left, then bows"]
    graphs = [parse(c) for c in caps]
    assert [a.verb for a in graphs[3].actions] == ["walk", "turn", "bow"]
    items = [(144, [0], [144]), (130, [1], [40, 90]), (128, [1, 2], [44, 84]), (120, [2], [92, 28]),
             (150, [1, 3], [30, 60, 60])]   # this item holds three actions: caption 1 (two) is skipped
    table = SimpleNamespace(lengths=[n for n, _, _ in items], item_captions=[c for _, c, _ in items],
                            graphs=graphs, action_frames=[f for _, _, f in items])
    rule = fit_length_rule(table, LengthConfig(max_frames=300))
    # walk: 40, 44, 84 (caption 2 of item 2 reads the item bow-first), 28, 30; bow: 90, 84, 44, 92, 60
    assert rule.per_verb_in_sequence == {"walk": 40.0, "bow": 84.0}
    assert rule.turn_verbs == ["turn"]   # the data's turns (core.data.captions.TURN_VERBS), whatever their count
    assert rule.action_frames(parse("a person walks forward"), in_sequence=True) == 40
    assert rule.action_frames(parse("a person walks forward"), in_sequence=False) == rule.predict_graph(graphs[0])
    assert rule.action_frames(parse("a person turns left"), in_sequence=True) == rule.predict_graph(parse("a person turns left"))
    assert LengthConfig.from_dict(rule.to_dict()) == rule
    assert fit_length_rule(SimpleNamespace(**{**vars(table), "action_frames": None}), LengthConfig()).per_verb_in_sequence == {}
    assert item_action_frames([{"start": 0, "end": 40}, {"start": 30, "end": 200}], 150) == [40, 120]


def test_length_stage_refits_a_folder(run_and_data, tmp_path, capsys):
    """`python -m core.train length` writes the rule the diffusion stage fits into a folder's
    config.json, from the run's cache or by parsing the captions (the same rule either way), and
    refuses data the folder was not trained on."""
    import shutil

    from core.models.config import GuidedMotionConfig
    from core.train.__main__ import main

    r, data, first = _trained_and_exported(run_and_data, tmp_path)
    fitted = GuidedMotionConfig.from_json(first / "config.json").length
    cfg = json.loads((first / "config.json").read_text())
    cfg["length"] = {k: v for k, v in cfg["length"].items() if k not in ("per_sequence", "per_verb")}
    atomic_write_json(first / "config.json", cfg)
    second = tmp_path / "second"
    shutil.copytree(first, second)
    assert main(["length", "--model", str(first), "--data", str(data), "--run", str(r)]) == 0
    assert main(["length", "--model", str(second), "--data", str(data)]) == 0   # parses the captions
    out = capsys.readouterr().out
    assert "diffusion cache" in out and "parsing" in out
    a, b = (GuidedMotionConfig.from_json(f / "config.json").length for f in (first, second))
    assert a == b == fitted
    man = json.loads((first / "manifest.json").read_text())
    assert man["length_rule"]["command"].startswith("python -m core.train length --model")
    other = tmp_path / "other"
    shutil.copytree(data, other)
    (other / "train.txt").write_text("clip00\n")
    with pytest.raises(SystemExit, match="not the data"):
        main(["length", "--model", str(first), "--data", str(other)])
    with pytest.raises(SystemExit, match="is not a folder"):
        main(["length", "--model", str(first), "--data", str(data), "--run", str(tmp_path / "nowhere")])
    shutil.rmtree(r / "vae_motion")   # a run without its VAEs: no usable cache, the captions are parsed
    assert main(["length", "--model", str(second), "--data", str(data), "--run", str(r)]) == 0
    assert "parsing" in capsys.readouterr().out


def test_init_from_adds_the_new_captions_words(run_and_data, tmp_path):
    """--init-from on captions with words DIR never saw: they join the word bag with zero rows that
    then train; DIR's words keep their rows and order; --keep-words leaves the bag as DIR has it."""
    import shutil

    from safetensors.torch import load_file

    from core.models.io import load_model
    from core.train.diffusion import WORD_EMB_KEY, extend_word_bag

    r, data, first = _trained_and_exported(run_and_data, tmp_path)
    more = tmp_path / "more"
    shutil.copytree(data, more)
    for i in range(5):   # every training clip's only caption, so every step reads the new words
        (more / "texts" / f"clip{i:02d}.txt").write_text("a person cartwheels sideways#x#0.0#0.0\n")
    (more / "meta.json").write_text('{"captions": "one more"}')   # the data identity the caches key on
    old_words = json.loads((first / "config.json").read_text())["words"]
    assert "cartwheel" not in old_words
    assert _train(r, more, "--stage", "grown", "--init-from", str(first), "--max-steps", "2", "--lr", "1e-2") == 0
    cfg = json.loads((r / "grown" / "final" / "config.json").read_text())
    assert cfg["words"][: len(old_words)] == old_words
    assert set(cfg["words"][len(old_words):]) == {"cartwheel", "sideway"}
    emb = load_file(str(r / "grown" / "final" / "model.safetensors"))[WORD_EMB_KEY]
    assert emb.shape[0] == len(cfg["words"]) + 1
    assert emb[len(old_words) + 1:].abs().sum() > 0          # the new rows learnt
    assert _train(r, more, "--stage", "kept", "--init-from", str(first), "--keep-words", "--max-steps", "1") == 0
    assert json.loads((r / "kept" / "final" / "config.json").read_text())["words"] == old_words
    # the helper itself: zero rows appended, the old ones untouched, nothing added twice
    state = {WORD_EMB_KEY: load_model(first).model.state_dict()[WORD_EMB_KEY].float()}
    words, grown = extend_word_bag(old_words, [old_words[0], "cartwheel"], state)
    assert words == old_words + ["cartwheel"]
    assert torch.equal(grown[WORD_EMB_KEY][:-1], state[WORD_EMB_KEY]) and not grown[WORD_EMB_KEY][-1].any()
    with pytest.raises(ValueError, match="rows"):
        extend_word_bag(old_words[:-1], ["cartwheel"], state)


def test_retoken_denoisers_resamples_a_level_with_another_token_count():
    """A 16-token VAE_s under denoisers trained on 8: the specific denoiser's token positions are
    resampled (ends kept), the weights load into a model of the new config, and a level that would
    start from resampled positions without training is refused."""
    from core.models.config import GuidedMotionConfig, preset
    from core.models.guidedmotion import GuidedMotion
    from core.train.diffusion import Trainable, retoken_denoisers

    cfg = preset("tiny")
    torch.manual_seed(0)
    state = Trainable(GuidedMotion(cfg)).state_dict()
    d = cfg.to_dict()
    d["vae_specific"] = {**d["vae_specific"], "num_tokens": 16}
    tokens = {"motion": d["vae_motion"]["num_tokens"], "action": d["vae_action"]["num_tokens"], "specific": 16}
    new_d, new_state = retoken_denoisers("MODEL", d, state, tokens, {"motion", "action", "specific"})
    pos, old = new_state["denoisers.specific.latent_pos"], state["denoisers.specific.latent_pos"]
    assert pos.shape == (16, old.shape[1]) and torch.equal(pos[0], old[0]) and torch.allclose(pos[-1], old[-1])
    assert new_d["denoiser_specific"]["num_tokens"] == 16
    assert torch.equal(new_state["denoisers.action.latent_pos"], state["denoisers.action.latent_pos"])
    model = GuidedMotion(GuidedMotionConfig.from_dict(new_d))
    Trainable(model).load_state_dict(new_state)   # strict: every shape matches
    assert d["denoiser_specific"]["num_tokens"] == cfg.denoiser_specific.num_tokens   # the input is not changed
    with pytest.raises(SystemExit, match="specific denoiser"):
        retoken_denoisers("MODEL", d, state, tokens, {"motion", "action"})
    # a new action-level token count reaches the specific denoiser's positions of the action latent
    d2 = {**cfg.to_dict(), "vae_action": {**cfg.to_dict()["vae_action"], "num_tokens": 6}}
    t2 = {**tokens, "specific": cfg.denoiser_specific.num_tokens, "action": 6}
    nd, ns = retoken_denoisers("MODEL", d2, state, t2, {"motion", "action", "specific"})
    assert ns["denoisers.specific.prev_pos"].shape[0] == 6 and nd["denoiser_specific"]["prev_tokens"] == 6
    Trainable(GuidedMotion(GuidedMotionConfig.from_dict(nd))).load_state_dict(ns)
    with pytest.raises(SystemExit, match="specific denoiser"):
        retoken_denoisers("MODEL", d2, state, t2, {"motion", "action"})


def test_grow_denoisers_keeps_what_the_model_computes():
    """--grow: more layers and a wider feed-forward, the same outputs at the start (the added
    blocks pass their input through), every new weight reached by the gradient; a recipe that
    would widen or shrink a denoiser is refused."""
    from core.models.config import GuidedMotionConfig, LEVELS, preset
    from core.models.denoiser import Condition
    from core.models.guidedmotion import GuidedMotion
    from core.train.diffusion import Trainable, grow_denoisers

    cfg = preset("tiny")
    torch.manual_seed(0)
    small = GuidedMotion(cfg).eval()
    state = Trainable(small).state_dict()
    old = cfg.denoiser_specific
    sizes = {"width": old.width, "layers": old.layers + 2, "ff": 2 * old.ff}
    d, grown_state = grow_denoisers(cfg.to_dict(), state, sizes)
    big = GuidedMotion(GuidedMotionConfig.from_dict(d)).eval()
    Trainable(big).load_state_dict(grown_state)   # strict: every shape matches
    assert d == grow_denoisers(cfg.to_dict(), state, sizes)[0]
    for lvl in LEVELS:
        a, b = small.denoisers[lvl], big.denoisers[lvl]
        assert (b.cfg.layers, b.cfg.ff) == (old.layers + 2, 2 * old.ff)
        c = a.cfg
        z = torch.randn(3, c.num_tokens, c.latent_dim)
        cond = Condition(torch.randn(3, 4, c.width), torch.zeros(3, 4, dtype=torch.bool))
        t = torch.tensor([5, 400, 900])
        assert torch.allclose(a(z, t, cond), b(z, t, cond), atol=1e-6)
        b.train()
        b(z, t, cond).pow(2).sum().backward()
        new_block = b.encoder.layers[c.layers]
        assert new_block.self_attn.out_proj.weight.grad.abs().sum() > 0
        assert new_block.linear2.weight.grad.abs().sum() > 0
        assert b.encoder.layers[0].linear2.weight.grad[:, c.ff:].abs().sum() > 0   # the added units learn
    with pytest.raises(SystemExit, match="does not widen"):
        grow_denoisers(cfg.to_dict(), state, {**sizes, "width": 2 * old.width})
    with pytest.raises(SystemExit, match="only enlarges"):
        grow_denoisers(cfg.to_dict(), state, {"layers": old.layers - 1})


def test_grow_from_a_folder_trains_the_larger_model(run_and_data, tmp_path):
    """`diffusion --init-from DIR --grow` with a recipe of deeper denoisers: the stage's model has
    the recipe's layers; --grow without --init-from is refused with what to give."""
    from core.models.config import GuidedMotionConfig

    r, data, first = _trained_and_exported(run_and_data, tmp_path)
    recipe = json.loads((ROOT / "configs" / "diffusion_tiny.json").read_text())
    layers = json.loads((first / "config.json").read_text())["denoiser_action"]["layers"]
    recipe["denoiser"] = {"layers": layers + 1}
    (tmp_path / "deeper.json").write_text(json.dumps(recipe))
    args = ["diffusion", "--config", str(tmp_path / "deeper.json"), "--data", str(data), "--run", str(r),
            "--threads", "1", "--stage", "deeper", "--max-steps", "1"]
    from core.train.__main__ import main

    assert main([*args, "--init-from", str(first), "--grow"]) == 0
    cfg = GuidedMotionConfig.from_json(r / "deeper" / "final" / "config.json")
    assert cfg.denoiser_action.layers == layers + 1
    with pytest.raises(SystemExit):
        main([*args, "--grow"])


def test_boosts_multiply_the_class_balanced_draws(tmp_path):
    """A diffusion recipe's boost_actions draws the items whose descriptions (DATA/texts) name the
    family that much more often, and boost the items of a content class, on top of the class
    balance; without any of them every item is drawn once an epoch; an unknown family or class is
    refused."""
    from core.train.diffusion import DiffusionTrainConfig, draw_weights

    texts = {"cmu_01_01_h0": ["a person kicks with the right leg", "someone kicks high"],
             "cmu_01_02_h0": ["a person walks forward", "a man walks"],
             "cmu_02_01_h0": ["a man spins around", "a person walks in a circle"],   # half: a spin
             "dataset-1_walk_normal_001": ["a person walks"]}
    (tmp_path / "texts").mkdir()
    for n, ts in texts.items():
        (tmp_path / "texts" / f"{n}.txt").write_text("".join(f"{t}#a/DET#0.0#0.0\n" for t in ts))
    names = list(texts)
    assert draw_weights(names, DiffusionTrainConfig(), tmp_path) is None
    balanced = draw_weights(names, DiffusionTrainConfig(balance=0.5), tmp_path)
    boosted = draw_weights(names, DiffusionTrainConfig.from_dict(
        {"balance": 0.5, "boost_actions": {"kick": 4, "spin around": 2}}), tmp_path)
    assert boosted.sum() == pytest.approx(1.0)
    assert np.allclose(boosted / balanced / (boosted[1] / balanced[1]), [4, 1, 2, 1])
    only = draw_weights(names, DiffusionTrainConfig(boost_actions={"kick": 3}), tmp_path)
    assert np.allclose(only, np.array([3, 1, 1, 1]) / 6)
    both = draw_weights(names, DiffusionTrainConfig(boost={"walk": 2}, boost_actions={"kick": 3}), tmp_path)
    assert np.allclose(both, np.array([3, 1, 1, 2]) / 7)
    with pytest.raises(ValueError, match="no training item has"):
        draw_weights(names, DiffusionTrainConfig(boost={"walks": 2}), tmp_path)
    with pytest.raises(ValueError, match="boost must map content classes"):
        DiffusionTrainConfig.from_dict({"boost": ["walk"]})
    with pytest.raises(ValueError, match="boost_actions must map action families"):
        DiffusionTrainConfig.from_dict({"boost_actions": {"kicks": 2}})
    with pytest.raises(ValueError, match="no training item"):
        draw_weights(names, DiffusionTrainConfig(boost_actions={"throw": 2}), tmp_path)
