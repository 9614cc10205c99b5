"""The shipped recipe (scripts/train_default.sh) end to end on a tiny fixture: dataset from real
Bandai-Namco clips → the three VAE stages → the diffusion stage → export → the pipeline loads the
folder and generates. Same script and stages as the default model, tiny configs and step counts."""
from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
CLIPS = ("dataset-1_walk_sad_002", "dataset-1_bow_masculinity_001", "dataset-1_walk-back_musical_001",
         "dataset-1_dash_tired_001", "dataset-1_bye_sad_001", "dataset-1_walk-right_normal_001")

pytestmark = pytest.mark.slow


def test_recipe_trains_every_stage_and_loads_through_the_pipeline(tmp_path, bandai_src):
    data, run, model = tmp_path / "data", tmp_path / "run", tmp_path / "model"
    swing_cfg = json.loads((ROOT / "configs" / "vae_tiny.json").read_text())
    swing_cfg.setdefault("train", {})["swing_weight"] = 1.0     # the tiny recipe with the swing term on
    (tmp_path / "vae_tiny_swing.json").write_text(json.dumps(swing_cfg))
    env = {**os.environ, "GM_BANDAI": str(bandai_src), "GM_DATA": str(data), "GM_RUN": str(run),
           "GM_MODEL_OUT": str(model), "GM_VAE_CONFIG": "configs/vae_tiny.json",
           "GM_DIFF_CONFIG": "configs/diffusion_tiny.json",
           "GM_BUILD_ARGS": f"--clips {','.join(CLIPS)} --compositions 4 --workers 1",
           "GM_TRAIN_ARGS": "--threads 1 --epochs 100", "HF_HUB_OFFLINE": "1",
           # every stage trains a few steps: the warm restart and the decoder-only stage continue them
           "GM_VAE_STEPS_MOTION": "2", "GM_VAE_STEPS_ACTION": "2", "GM_VAE_STEPS_SPECIFIC": "2",
           "GM_DIFF_STEPS": "2", "GM_DIFF_RESTART_STEPS": "4", "GM_DEC_STEPS": "4", "GM_FEET_STEPS": "6",
           "GM_FEET2_STEPS": "8", "GM_HANDS_RESTARTS": "3e-4:10 2e-4:12", "GM_SPEC_STEPS": "2",
           "GM_SPEC_RESTARTS": "3e-4:4",
           "GM_FEET_CONFIG": "configs/vae_tiny.json", "GM_HANDS_CONFIG": "configs/vae_tiny.json",
           # the tiny fixture has no wave clip to boost
           "GM_WAVES_CONFIG": "configs/vae_tiny.json", "GM_WAVES_STEPS": "2", "GM_WAVES_RESTARTS": "2e-4:4",
           "GM_SWING_CONFIG": str(tmp_path / "vae_tiny_swing.json"), "GM_SWING_STEPS": "2",
           # the default stages, in their order, plus the optional ones (diffusion_restart, and VAE_s
           # again with the waves boosted, then φ_s re-fitted to it)
           "GM_STAGES": "data vae_motion vae_action vae_specific vae_specific_decoder vae_specific_feet "
                        "vae_specific_feet2 vae_specific_hands diffusion diffusion_restart vae_specific_waves "
                        "vae_specific_swing diffusion_specific export"}
    proc = subprocess.run(["bash", str(ROOT / "scripts" / "train_default.sh")], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    for stage in ("data", "vae_motion", "vae_action", "vae_specific", "diffusion", "diffusion_restart",
                  "vae_specific_decoder", "vae_specific_feet", "vae_specific_feet2", "vae_specific_hands",
                  "vae_specific_waves", "vae_specific_swing", "diffusion_specific", "export"):
        assert f"== {stage}" in proc.stdout

    # RUN/vae_specific/final is vae_specific_swing's: 2 steps of the decoder from a fresh optimizer,
    # on vae_specific_waves's (4 steps), whose encoder and latent scale it keeps
    for level, steps in (("motion", 2), ("action", 2), ("specific", 2)):
        metrics = json.loads((run / f"vae_{level}" / "final" / "metrics.json").read_text())
        assert metrics["step"] == steps and np.isfinite(metrics["val"]["global_cm"])
    assert json.loads((run / "swing" / "from" / "metrics.json").read_text())["step"] == 4
    slog = (run / "swing" / "vae_specific" / "train.log").read_text()
    assert f"weights from {run / 'swing' / 'from'}" in slog and "swing=" in slog
    from safetensors.numpy import load_file
    from core.models.vae import MotionVAE
    before, after = (load_file(str(p / "model.safetensors")) for p in (run / "swing" / "from", run / "vae_specific" / "final"))
    enc = [k for k in before if k.split(".", 1)[0] in MotionVAE.ENCODER_PARTS]
    assert enc and all(np.array_equal(before[k], after[k]) for k in enc)
    assert any(not np.array_equal(before[k], after[k]) for k in before if k not in enc)
    scale = lambda p: json.loads((p / "config.json").read_text())["latent_scale"]
    assert scale(run / "swing" / "from") == scale(run / "vae_specific" / "final")
    hands = json.loads((run / "waves" / "from" / "metrics.json").read_text())
    assert hands["step"] == 12   # what it started from: the hands stage's final/
    wlog = (run / "waves" / "vae_specific" / "train.log").read_text()
    assert f"weights from {run / 'waves' / 'from'}" in wlog and "warm restart at step 2" in wlog
    log = (run / "vae_specific" / "train.log").read_text()
    assert "decoder only from step 2" in log and "warm restart at step 4" in log and "warm restart at step 6" in log
    # vae_specific_hands: the encoder trains again from step 8, two restarts in turn
    assert "warm restart at step 8" in log and "warm restart at step 10" in log
    assert "warm restart at step 2" in (run / "diffusion" / "train.log").read_text()
    manifest = json.loads((model / "manifest.json").read_text())
    assert manifest["random"] is False and "diffusion" in manifest["stages"]
    # the export picks diffusion_specific (it finished after the diffusion stage): φ_s re-fitted on
    # vae_specific_waves's latents, the GAT, φ_m and φ_a the diffusion stage's
    d = manifest["stages"]["diffusion"]
    assert d["stage"] == "diffusion_specific" and d["train_levels"] == ["specific"]
    assert d["init_from"] == str(run / "diffusion" / "final")
    assert json.loads((run / "diffusion" / "final" / "metrics.json").read_text())["step"] == 4   # + the restart
    spec = json.loads((run / "diffusion_specific" / "final" / "manifest.json").read_text())
    assert spec["train_levels"] == ["specific"] and spec["init_from"] == str(run / "diffusion" / "final")
    assert "warm restart at step 2" in (run / "diffusion_specific" / "train.log").read_text()
    assert json.loads((run / "diffusion_specific" / "final" / "metrics.json").read_text())["step"] == 4
    cfg = json.loads((model / "config.json").read_text())
    assert cfg["vae_specific"] == json.loads((run / "vae_specific" / "final" / "config.json").read_text())
    assert cfg["cfg_scale"] == {"motion": 1.25, "action": 2.5, "specific": 1.25}
    # --full: every encoder is kept, so the folder evaluates all VAE levels on its own
    assert set(manifest["parts"].values()) == {"full"}
    assert "CC BY-NC 4.0" in (model / "LICENSE").read_text()

    from core.pipeline import GuidedMotionPipeline

    pipe = GuidedMotionPipeline.from_pretrained(model, device="cpu")
    res = pipe.generate("a person walks forward, then bows", seed=0, steps=(3, 3, 3), n_frames=60)
    assert res.joints.shape == (60, 22, 3) and np.isfinite(res.joints).all()
    again = pipe.generate("a person walks forward, then bows", seed=0, steps=(3, 3, 3), n_frames=60)
    assert np.array_equal(res.joints, again.joints)

    # re-run: the finished warm-restart stages are skipped (not an error), the others resume as finished
    env["GM_STAGES"] = "vae_specific_decoder vae_specific_feet2 vae_specific_hands vae_specific_waves diffusion_specific"
    proc = subprocess.run(["bash", str(ROOT / "scripts" / "train_default.sh")], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    # the loop's line for the first run of vae_specific_waves and of diffusion_specific, too
    assert proc.stdout.count("already at step") == 8
    assert json.loads((run / "vae_specific" / "final" / "metrics.json").read_text())["step"] == 4

    # a diffusion retrain on the folder's VAEs, in a new run: the VAE stages come from the folder
    run2, model2 = tmp_path / "run2", tmp_path / "model2"
    env.update({"GM_RUN": str(run2), "GM_MODEL_OUT": str(model2), "GM_VAES_FROM": str(model),
                "GM_STAGES": "vaes_from_model diffusion export"})
    proc = subprocess.run(["bash", str(ROOT / "scripts" / "train_default.sh")], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    man2 = json.loads((model2 / "manifest.json").read_text())
    assert man2["stages"]["vae_specific"]["command"] == manifest["stages"]["vae_specific"]["command"]
    assert man2["stages"]["vae_specific"]["seeded_from"] == str(model)
    assert "seeded_from" not in man2["stages"]["diffusion"]
    assert json.loads((model2 / "config.json").read_text())["vae_specific"] == cfg["vae_specific"]
    res2 = GuidedMotionPipeline.from_pretrained(model2, device="cpu").generate(
        "a person walks forward, then bows", seed=0, steps=(3, 3, 3), n_frames=60)
    assert res2.joints.shape == (60, 22, 3) and np.isfinite(res2.joints).all()
