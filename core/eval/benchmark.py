"""Run the evaluation: embed real, reconstructed and generated motion and score every row.

Rows (paper Tab. 1/3/4 style): real motion; VAE reconstruction at each level; generated without
guidance (every λ = 0); generated with local-action guidance (the GAT weights); the same on the
complex subset (>= 3 local actions, >= 150 frames). Generation is the expensive part, so it runs
once per clip (the caption drawn with the run's seed, the real clip's length); the repetitions
redraw what the metrics sample: captions of real/reconstructed clips, R-Precision batches and
Diversity/MModality subsets. The CI therefore covers metric sampling, not generation noise.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from core.eval import footskate, metrics
from core.eval.testset import EvalClip, pick_captions

_log = logging.getLogger(__name__)

LEVELS = ("motion", "action", "specific")


@dataclass
class Settings:
    reps: int = 20
    seed: int = 0
    steps: tuple = (50, 50, 50)
    limit: int | None = None          # test clips in every row, real to generated (None: all)
    complex_limit: int | None = None  # complex clips generated (None: all)
    mm_texts: int = 8                 # texts used for MModality ...
    mm_gens: int = 20                 # ... with this many generations each
    mm_pairs: int = metrics.MMODALITY_PAIRS
    diversity_pairs: int = metrics.DIVERSITY_PAIRS
    ctrl_prompts: int = 4             # prompts (>= 2 local actions) for the controllability sweep
    generate: bool = True             # False: only real + VAE rows


@dataclass
class Row:
    name: str
    n: int
    top: list                 # [(mean, ci)] * 3
    fid: tuple
    mm_dist: tuple
    diversity: tuple
    mmodality: tuple | None
    skate: float
    note: str = ""
    reference: bool = False   # the real clips themselves: FID 0 by definition


@dataclass
class Report:
    rows: list[Row]
    recon_errors: dict = field(default_factory=dict)   # level -> {"root_relative_cm", "global_cm"}
    controllability: object = None
    info: dict = field(default_factory=dict)


class Scorer:
    """Holds the evaluator, the real clips and their embeddings; scores one set of motions."""

    def __init__(self, evaluator, clips: list[EvalClip], settings: Settings):
        self.ev = evaluator
        self.clips = clips
        self.s = settings
        self.real_z = evaluator.encode_motions([c.features for c in clips])
        captions = sorted({t for c in clips for t in c.captions})
        self._text_z = dict(zip(captions, evaluator.encode_texts(captions)))

    def text_z(self, texts) -> np.ndarray:
        missing = sorted({t for t in texts if t not in self._text_z})
        if missing:
            self._text_z.update(zip(missing, self.ev.encode_texts(missing)))
        return np.stack([self._text_z[t] for t in texts])

    def score(self, name: str, idx: list[int], motion_z: np.ndarray, *, texts: list[str] | None,
              skate: float, mm_z: np.ndarray | None = None, note: str = "", reference: bool = False) -> Row:
        """`idx`: which real clips these motions stand for (FID reference, captions);
        `texts`: fixed captions (generated rows) or None (captions redrawn every repetition)."""
        real = self.real_z[idx]
        sub = [self.clips[i] for i in idx]
        tops, mmd, div, mmod = [], [], [], []
        fid = metrics.fid(motion_z, real) if len(idx) > 1 else float("nan")
        for r in range(self.s.reps):
            rng = np.random.default_rng([self.s.seed, r])
            caps = texts if texts is not None else pick_captions(sub, rng)
            tz = self.text_z(caps)
            m = metrics.r_precision(motion_z, tz, rng=rng)
            tops.append(m.top_k)
            mmd.append(m.mm_dist)
            div.append(metrics.diversity(motion_z, n_pairs=self.s.diversity_pairs, rng=rng)[0])
            if mm_z is not None:
                mmod.append(metrics.multimodality(mm_z, n_pairs=self.s.mm_pairs, rng=rng))
        tops = np.array(tops)
        return Row(name, len(idx), [metrics.mean_ci(tops[:, k]) for k in range(3)], (fid, 0.0),
                   metrics.mean_ci(mmd), metrics.mean_ci(div), metrics.mean_ci(mmod) if mmod else None,
                   skate, note, reference)


def _skate(features_list, joints_list) -> float:
    return footskate.mean_foot_skating(
        joints_list, [footskate.contacts_from_features(f)[: len(j) - 1] for f, j in zip(features_list, joints_list)])


def full_vaes(model, run=None, device="cpu", log=None) -> dict:
    """{level: MotionVAE with encoder and decoder}. A model folder written for generation leaves
    out VAE_m and VAE_s's encoder; those come from the training run (`run`, e.g. runs/default):
    only a run whose encoder is the model's (the same latent scale), and with the model's own
    decoder where the folder has one, so the row scores the shipped decoder and not the run's."""
    log = log or _log.info
    vaes = {lvl: model.vaes[lvl] for lvl in LEVELS if model.parts.get(f"vae_{lvl}", "full") == "full"}
    missing = [lvl for lvl in LEVELS if lvl not in vaes]
    if missing and run is not None:
        from core.models.io import load_trained_vae, vae_part_keys

        for lvl in missing:
            final = Path(run) / f"vae_{lvl}" / "final"
            if not (final / "model.safetensors").is_file():
                continue
            vae = load_trained_vae(final, device=str(device))
            ours = model.vaes[lvl]
            if not math.isclose(vae.cfg.latent_scale, ours.cfg.latent_scale, rel_tol=1e-9):
                log(f"[eval] VAE {lvl}: {final} is another training run's (latent scale {vae.cfg.latent_scale:.6f}, "
                    f"the model's {ours.cfg.latent_scale:.6f}): no reconstruction row for it")
                continue
            if model.parts.get(f"vae_{lvl}") == "decoder":
                state = ours.state_dict()
                vae.load_state_dict({k: state[k] for k in vae_part_keys(ours, "decoder")}, strict=False)
            vaes[lvl] = vae
            log(f"[eval] VAE {lvl}: encoder from {final}")
    return vaes


@torch.inference_mode()
def reconstruct(vae, mean: torch.Tensor, std: torch.Tensor, clips: list[EvalClip], batch_size: int = 32) -> list[np.ndarray]:
    """Encode + decode real clips with one VAE (posterior mean) -> un-normalised features."""
    out: list = [None] * len(clips)
    mx = vae.cfg.max_frames
    dev = mean.device
    order = np.argsort([len(c.features) for c in clips], kind="stable")  # little padding per batch
    for s in range(0, len(order), batch_size):
        idx = order[s:s + batch_size]
        lengths = [min(len(clips[i].features), mx) for i in idx]
        t = max(lengths)
        x = torch.zeros(len(idx), t, mean.shape[0], device=dev)
        mask = torch.zeros(len(idx), t, dtype=torch.bool, device=dev)
        for r, (i, n) in enumerate(zip(idx, lengths)):
            x[r, :n] = (torch.as_tensor(clips[i].features[:n], device=dev) - mean) / std
            mask[r, :n] = True
        mu, _ = vae.encode(x, mask)
        rec = vae.decode(mu, mask) * std + mean
        for r, (i, n) in enumerate(zip(idx, lengths)):
            out[i] = rec[r, :n].float().cpu().numpy()
    return out


def joint_errors(pred_feats, true_feats) -> dict:
    """Mean joint position error (cm) of reconstructed vs real features, root-relative and global
    (global includes the drift of the integrated root velocities)."""
    from core.motion.features import features_to_joints

    rel, glob = [], []
    for p, t in zip(pred_feats, true_feats):
        n = min(len(p), len(t))
        jp, jt = features_to_joints(p[:n]), features_to_joints(t[:n])
        glob.append(np.linalg.norm(jp - jt, axis=-1).mean())
        rel.append(np.linalg.norm((jp - jp[:, :1]) - (jt - jt[:, :1]), axis=-1).mean())
    return {"root_relative_cm": 100 * float(np.mean(rel)), "global_cm": 100 * float(np.mean(glob))}


def _subset(n: int, limit: int | None, seed: int) -> list[int]:
    if limit is None or limit >= n:
        return list(range(n))
    return sorted(np.random.default_rng([seed, 7]).choice(n, limit, replace=False).tolist())


def run(pipe, evaluator, clips: list[EvalClip], settings: Settings, log=None, vae_run=None) -> Report:
    """`vae_run`: training run folder holding the VAEs the model folder leaves out (runs/default)."""
    from core.motion.features import features_to_joints

    log = log or _log.info
    t_start = time.perf_counter()
    s = settings
    sc = Scorer(evaluator, clips, s)
    # one subset for every row, so real, reconstructed and generated rows compare like with like
    # (FID's small-sample bias depends on the set size)
    main_idx = _subset(len(clips), s.limit, s.seed)
    main = [clips[i] for i in main_idx]
    rows = [sc.score("Real motion", main_idx, sc.real_z[main_idx], texts=None,
                     skate=_skate([c.features for c in main], [c.joints for c in main]), reference=True)]
    # the real row's MModality: takes of the whole split that share a caption (same content and
    # style, or the same composition) spread this much; the generated rows' seeds read against it
    real_mm, real_mm_ci, real_mm_groups = metrics.same_caption_spread(
        sc.real_z, [(c.captions[0], len(c.actions)) for c in clips])
    if real_mm_groups:
        rows[0].mmodality = (real_mm, real_mm_ci)
    recon_err = {}
    vaes = full_vaes(pipe.model, vae_run, pipe.device, log)
    skipped = [lvl for lvl in LEVELS if lvl not in vaes]
    for level in LEVELS:
        if level not in vaes:
            continue
        t = time.perf_counter()
        rec = reconstruct(vaes[level], pipe.mean, pipe.std, main)
        recon_err[level] = joint_errors(rec, [c.features for c in main])
        rows.append(sc.score(f"VAE reconstruction ({level})", main_idx, evaluator.encode_motions(rec), texts=None,
                             skate=_skate(rec, [features_to_joints(f) for f in rec])))
        log(f"[eval] VAE {level}: {time.perf_counter() - t:.1f} s")
    if skipped:
        log(f"[eval] no VAE reconstruction row for {skipped}: the model folder has no encoder there"
            + ("; the run given is not this model's (above)" if vae_run is not None else
               "; pass --vae-run RUN (the training run, e.g. runs/default)"))
    report = Report(rows, recon_err, None, {"vae_levels_skipped": skipped, "real_mm_captions": real_mm_groups})
    if not s.generate:
        report.info.update({"clips": len(main_idx), "clips_available": len(clips),
                            "seconds": round(time.perf_counter() - t_start, 1)})
        return report

    # ---------------------------------------------------------------- generation
    gen_idx = main_idx
    cx_all = [i for i, c in enumerate(clips) if c.is_complex]
    cx_idx = [cx_all[i] for i in _subset(len(cx_all), s.complex_limit, s.seed)]
    todo = sorted(set(gen_idx) | set(cx_idx))
    caps = dict(zip(todo, pick_captions([clips[i] for i in todo], np.random.default_rng([s.seed, 11]))))
    gens: dict[tuple, object] = {}
    t = time.perf_counter()
    for j, i in enumerate(todo):
        k = len(pipe.parse(caps[i]).graph.actions)
        n = min(clips[i].length, pipe.cfg.max_frames)
        for guided in (False, True):
            lam = None if guided else [0.0] * k
            gens[(i, guided)] = pipe.generate(caps[i], lambdas=lam, seed=s.seed + i, n_frames=n, steps=s.steps)
        if j % 10 == 0:
            log(f"[eval] generated {j + 1}/{len(todo)} clips ({time.perf_counter() - t:.0f} s)")
    gen_seconds = time.perf_counter() - t

    mm_idx = gen_idx[: s.mm_texts]
    mm_z = {}
    t = time.perf_counter()
    for guided in (False, True):
        if not mm_idx or s.mm_gens < 2:
            mm_z[guided] = None
            continue
        per_text = []
        for i in mm_idx:
            k = len(pipe.parse(caps[i]).graph.actions)
            lam = None if guided else [0.0] * k
            n = min(clips[i].length, pipe.cfg.max_frames)
            res = [pipe.generate(caps[i], lambdas=lam, seed=10_000 * (g + 1) + i, n_frames=n, steps=s.steps)
                   for g in range(s.mm_gens)]
            per_text.append(evaluator.encode_motions([r.features for r in res]))
        mm_z[guided] = np.stack(per_text)
    mm_seconds = time.perf_counter() - t

    def gen_row(name, idx, guided, with_mm, decoded=False):
        # decoded: the decoder's own output, before the foot hold that generate() applies by default
        if decoded:
            feats = [gens[(i, guided)].decoded_features for i in idx]
            joints = [features_to_joints(f) for f in feats]
        else:
            feats = [gens[(i, guided)].features for i in idx]
            joints = [gens[(i, guided)].joints for i in idx]
        return sc.score(name, idx, evaluator.encode_motions(feats), texts=[caps[i] for i in idx],
                        skate=_skate(feats, joints), mm_z=mm_z[guided] if with_mm else None)

    rows.append(gen_row("Generated, λ = 0, decoder output (no foot hold)", gen_idx, False, False, decoded=True))
    rows.append(gen_row("Generated, no guidance (λ = 0)", gen_idx, False, True))
    rows.append(gen_row("Generated, local-action guidance", gen_idx, True, True))
    if len(cx_idx) >= 2:
        rows.append(sc.score("Complex subset: real", cx_idx, sc.real_z[cx_idx], texts=None, reference=True,
                             skate=_skate([clips[i].features for i in cx_idx], [clips[i].joints for i in cx_idx])))
        rows.append(gen_row("Complex subset: no guidance", cx_idx, False, False))
        rows.append(gen_row("Complex subset: guided", cx_idx, True, False))

    # ---------------------------------------------------------------- controllability
    ctrl = None
    t = time.perf_counter()
    if s.ctrl_prompts > 0:
        from core.eval.controllability import controllability

        multi = [i for i in gen_idx if len(pipe.parse(caps[i]).graph.actions) >= 2][: s.ctrl_prompts]
        if multi:
            ctrl = controllability(pipe, [(caps[i], min(clips[i].length, pipe.cfg.max_frames)) for i in multi],
                                   seed=s.seed, steps=s.steps)
    ctrl_seconds = time.perf_counter() - t
    report = Report(rows, recon_err, ctrl, {
        "clips": len(main_idx), "clips_available": len(clips), "complex_clips": len(cx_idx),
        "complex_available": len(cx_all), "mm_texts": len(mm_idx), "mm_gens": s.mm_gens,
        "steps": list(s.steps), "reps": s.reps, "seconds": round(time.perf_counter() - t_start, 1),
        "generation_seconds": round(gen_seconds, 1), "mmodality_seconds": round(mm_seconds, 1),
        "controllability_seconds": round(ctrl_seconds, 1), "vae_levels_skipped": skipped,
        "placement": pipe.cfg.guidance.placement, "real_mm_captions": real_mm_groups,
    })
    return report
