"""Format a benchmark Report as markdown, and put it into docs/RESULTS.md between markers."""
from __future__ import annotations

import math
from pathlib import Path

from core.eval.benchmark import Report

BEGIN = "<!-- core.eval table: begin -->"
END = "<!-- core.eval table: end -->"
HEADER = ("| | n | R-Precision Top-1 ↑ | Top-2 ↑ | Top-3 ↑ | FID ↓ | MM-Dist ↓ | Diversity → | "
          "MModality ↑ | Foot skating ↓ |")


def _pm(v, digits: int = 3) -> str:
    if v is None:
        return "–"
    mean, ci = v
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return "–"
    return f"{mean:.{digits}f}" if ci == 0 else f"{mean:.{digits}f} ± {ci:.{digits}f}"


def metrics_table(report: Report) -> str:
    lines = [HEADER, "|" + "---|" * 10]
    for r in report.rows:
        fid = "0 (ref.)" if r.reference else _pm(r.fid)
        lines.append(f"| {r.name} | {r.n} | {_pm(r.top[0])} | {_pm(r.top[1])} | {_pm(r.top[2])} | {fid} | "
                     f"{_pm(r.mm_dist)} | {_pm(r.diversity)} | {_pm(r.mmodality)} | {r.skate:.3f} |")
    return "\n".join(lines)


def recon_table(report: Report) -> str:
    if not report.recon_errors:
        return ""
    lines = ["| VAE level | joint error, root-relative (cm) | joint error, global (cm) |", "|---|---|---|"]
    for level, e in report.recon_errors.items():
        lines.append(f"| {level} | {e['root_relative_cm']:.2f} | {e['global_cm']:.2f} |")
    return "\n".join(lines)


def controllability_lines(report: Report) -> str:
    c = report.controllability
    if c is None:
        return "Controllability: not measured (no generated prompt with >= 2 local actions, or --ctrl-prompts 0)."
    mean, ci = c.mean_ci()
    rel = ", ".join(f"{d:.3f}" for d in c.mean_distance_by_step())
    out = [f"Controllability: Spearman(λ_k, ‖VAE_a(generated) − c_k‖) = {mean:.3f} ± {ci:.3f} over "
           f"{len(c.curves)} sweeps (λ_k = 0, 0.5, 1, 1.5, 2, the others at their GAT weights); "
           f"{100 * c.share_on_target:.0f}% of sweeps "
           f"<= -0.9 (target); mean distance relative to λ_k = 0: [{rel}]."]
    by_step = c.stretch_distance_by_step()
    if by_step:
        s_mean, s_ci = c.stretch_mean_ci()
        s_rel = ", ".join(f"{d:.3f}" for d in by_step)
        out.append(f"On each action's own stretch (what `timed` guidance pulls toward; model placement "
                   f"{report.info.get('placement', '?')}): Spearman {s_mean:.3f} ± {s_ci:.3f}, "
                   f"{100 * c.stretch_share_on_target:.0f}% of sweeps <= -0.9; mean distance relative to λ_k = 0: [{s_rel}].")
    for cv in c.curves:
        d = ", ".join(f"{x:.3f}" for x in cv.distances)
        lam = ", ".join(f"{x:.3f}" for x in cv.lambdas)
        st = f"; on its stretch [{', '.join(f'{x:.3f}' for x in cv.stretch)}], Spearman {cv.stretch_spearman:.2f}" \
            if cv.stretch else ""
        out.append(f"- {cv.text!r}, action {cv.action} ({cv.verb}): λ [{lam}] → distance [{d}], "
                   f"Spearman {cv.spearman:.2f}{st}")
    return "\n".join(out)


def settings_line(report: Report) -> str:
    i = report.info
    parts = [f"{i.get('clips')} of {i.get('clips_available')} test clips in every row (one random subset)"]
    if "steps" in i:
        parts += [f"DDIM steps m/a/s = {i['steps']}",
                  f"MModality on {i['mm_texts']} texts × {i['mm_gens']} generations",
                  f"complex subset: {i['complex_clips']} of {i['complex_available']} clips",
                  f"{i['reps']} repetitions (± = 95% CI)",
                  f"time {i['seconds']} s (generation {i['generation_seconds']} s, MModality {i['mmodality_seconds']} s, "
                  f"controllability {i['controllability_seconds']} s)"]
    else:
        parts.append(f"time {i.get('seconds')} s; generated rows skipped")
    if i.get("real_mm_captions"):
        parts.append(f"real MModality: all pairs of the split's real clips that share a caption "
                     f"({i['real_mm_captions']} captions with two or more clips)")
    if i.get("vae_levels_skipped"):
        parts.append(f"no VAE reconstruction row for {', '.join(i['vae_levels_skipped'])} (the model folder "
                     "holds no encoder there, and no training run of this model was given or found)")
    return "Settings: " + "; ".join(parts) + "."


def render(report: Report) -> str:
    parts = [metrics_table(report), "", settings_line(report), ""]
    rt = recon_table(report)
    if rt:
        parts += ["VAE reconstruction error on the same clips:", "", rt, ""]
    parts.append(controllability_lines(report))
    return "\n".join(parts)


def to_json(report: Report) -> dict:
    """Plain numbers of a report (for scripts and for comparing runs)."""
    from dataclasses import asdict

    c = report.controllability
    ctrl = None
    if c is not None:
        mean, ci = c.mean_ci()
        s_mean, s_ci = c.stretch_mean_ci()
        ctrl = {"spearman_mean": mean, "spearman_ci": ci, "share_on_target": c.share_on_target,
                "stretch_spearman_mean": s_mean, "stretch_spearman_ci": s_ci,
                "stretch_share_on_target": c.stretch_share_on_target,
                "curves": [{"text": cv.text, "action": cv.action, "verb": cv.verb, "lambdas": cv.lambdas,
                            "distances": cv.distances, "spearman": cv.spearman, "stretch": cv.stretch,
                            "stretch_spearman": cv.stretch_spearman} for cv in c.curves]}
    return {"rows": [asdict(r) for r in report.rows], "recon_errors": report.recon_errors,
            "controllability": ctrl, "info": report.info}


def replace_block(path, begin: str, end: str, lines: list[str]) -> Path:
    """Put `lines` between the markers `begin` and `end` in `path`, replacing what was there
    (appended when the markers are missing; the file is created with a heading)."""
    path = Path(path)
    block = "\n".join([begin, *lines, end])
    text = path.read_text(encoding="utf-8") if path.is_file() else "# Results\n\n"
    if begin in text and end in text:
        head, rest = text.split(begin, 1)
        text = head + block + rest.split(end, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def write_results(path, body: str, *, command: str, date: str, model: str, evaluator: str, data: str) -> Path:
    """Replace the evaluation's block in `path` (created with a heading if missing)."""
    return replace_block(path, BEGIN, END, [f"Command: `{command}`  ", f"Date: {date}  ",
                                            f"Model: `{model}`; evaluator: `{evaluator}`; data: `{data}`", "", body])
