"""A quick look at a motion: a strip of stick-figure frames drawn into a PNG (matplotlib, Agg).

    python -m core.render_preview --prompt "a person walks forward then waves" --out walk.png
    python -m core.render_preview --prompt "..." --compare-lambda walk=0,walk=2 --out cmp.png
    python -m core.render_preview --joints motion.npy --out motion.png

Each row is one motion: `panels` frames evenly spread over the clip, side view (the horizontal
axis is the body's initial facing direction, so forward motion goes to the right), the ground
line, and the root's trail up to that frame; the last panel is a top view of the whole root path.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from core.lambda_args import parse_lambda_items
from core.motion.skeleton import FPS, JOINT_NAMES, KINEMATIC_CHAIN

PANEL_W_IN = 1.7
PANEL_H_IN = 2.6
DPI = 100
# chain colours: right leg, left leg, spine, right arm, left arm (HumanML3D's chain order)
CHAIN_COLOURS = ("#d62728", "#1f77b4", "#333333", "#ff7f0e", "#17becf")
_HIPS = (JOINT_NAMES.index("left_hip"), JOINT_NAMES.index("right_hip"))


def figure_size_px(panels: int, rows: int, dpi: int = DPI) -> tuple[int, int]:
    """(width, height) in pixels of a preview with `panels` frames (+1 top view) per row."""
    return int(round((panels + 1) * PANEL_W_IN * dpi)), int(round(rows * PANEL_H_IN * dpi))


def _check_joints(joints) -> np.ndarray:
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (22, 3):
        raise ValueError(f"joints must be (T, 22, 3) in metres (SMPL-22 order), got shape {j.shape}")
    if j.shape[0] < 1 or not np.all(np.isfinite(j)):
        raise ValueError("joints are empty or hold NaN/inf")
    return j


def side_axes(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit XZ vectors (forward, lateral) from the first frame's hips: forward = up x (right - left),
    as HumanML3D's processing defines the facing direction."""
    across = joints[0, _HIPS[1]] - joints[0, _HIPS[0]]
    fwd = np.array([across[2], 0.0, -across[0]])
    n = np.linalg.norm(fwd)
    fwd = fwd / n if n > 1e-6 else np.array([0.0, 0.0, 1.0])
    lat = np.array([fwd[2], 0.0, -fwd[0]])
    return fwd, lat


def _draw_frame(ax, joints: np.ndarray, t: int, fwd: np.ndarray, span: tuple[float, float]) -> None:
    h = joints[..., [0, 2]] @ fwd[[0, 2]]  # horizontal coordinate along the facing direction
    y = joints[..., 1]
    centre = h[t, 0]
    ax.axhline(0.0, color="#8c8c8c", lw=1.0)
    ax.plot(h[: t + 1, 0] - centre, np.full(t + 1, 0.005), color="#2ca02c", lw=1.5, alpha=0.7)
    ax.plot(h[: t + 1, 0] - centre, y[: t + 1, 0], color="#2ca02c", lw=0.6, ls=":", alpha=0.6)
    for chain, colour in zip(KINEMATIC_CHAIN, CHAIN_COLOURS):
        ax.plot(h[t, chain] - centre, y[t, chain], color=colour, lw=2.0, solid_capstyle="round")
    ax.plot([h[t, 15] - centre], [y[t, 15]], "o", color="#333333", ms=4)
    ax.set_xlim(-span[0], span[0])
    ax.set_ylim(-0.05, span[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xticks([])
    ax.set_yticks([])


def _draw_top(ax, joints: np.ndarray, fwd: np.ndarray, lat: np.ndarray) -> None:
    root = joints[:, 0]
    a = (root - root[0])[:, [0, 2]] @ fwd[[0, 2]]
    b = (root - root[0])[:, [0, 2]] @ lat[[0, 2]]
    ax.plot(a, b, color="#2ca02c", lw=1.5)
    ax.plot([a[0]], [b[0]], "o", color="#2ca02c", ms=4)
    ax.plot([a[-1]], [b[-1]], "s", color="#d62728", ms=4)
    r = max(0.5, float(np.abs(np.concatenate([a, b])).max()) * 1.15)
    ax.set_xlim(-r, r)
    ax.set_ylim(-r, r)
    ax.set_aspect("equal", adjustable="box")
    ax.set_title("root path (top)", fontsize=7)
    ax.set_xticks([])
    ax.set_yticks([])


def render_rows(motions, out, *, labels=None, panels: int = 8, fps: float = FPS, dpi: int = DPI,
                title: str | None = None) -> Path:
    """Draw one row per motion ((T, 22, 3) arrays) and save a PNG of `figure_size_px` pixels."""
    import matplotlib

    matplotlib.use("Agg", force=True)  # headless and deterministic; never a GUI backend
    import matplotlib.pyplot as plt

    if len(motions) == 0:
        raise ValueError("nothing to draw: give at least one motion")
    if panels < 1:
        raise ValueError(f"panels must be >= 1, got {panels}")
    ms = [_check_joints(m) for m in motions]
    labels = list(labels) if labels is not None else [""] * len(ms)
    if len(labels) != len(ms):
        raise ValueError(f"{len(labels)} labels for {len(ms)} motions")
    # one scale for every panel so rows compare: the widest pose spread and the tallest pose
    half = max(0.6, max(float(np.abs(m[..., [0, 2]] - m[:, :1, [0, 2]]).max()) for m in ms) * 1.1)
    top = max(1.0, max(float(m[..., 1].max()) for m in ms) * 1.08)
    w, h = figure_size_px(panels, len(ms), dpi)
    fig, axes = plt.subplots(len(ms), panels + 1, figsize=(w / dpi, h / dpi), dpi=dpi, squeeze=False)
    for r, (m, label) in enumerate(zip(ms, labels)):
        fwd, lat = side_axes(m)
        frames = np.linspace(0, len(m) - 1, panels).round().astype(int)
        for c, t in enumerate(frames):
            _draw_frame(axes[r, c], m, int(t), fwd, (half, top))
            axes[r, c].set_title(f"{t / fps:.1f} s", fontsize=7)
        _draw_top(axes[r, panels], m, fwd, lat)
        if label:
            axes[r, 0].set_ylabel(label, fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.subplots_adjust(left=0.03, right=0.99, bottom=0.02, top=0.86 if title else 0.9, wspace=0.08, hspace=0.25)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi, format="png", metadata={"Software": None})
    plt.close(fig)
    return out


# ----------------------------------------------------------------------------- CLI
parse_lambdas = parse_lambda_items  # the CLI's --lambda / --compare-lambda items


def parse_compare(values) -> tuple[dict, dict]:
    """`walk=0,walk=2` or two arguments `walk=0 walk=2` (join several actions with '+')."""
    parts = [p for v in values for p in str(v).split(",") if p.strip()]
    if len(parts) != 2:
        raise ValueError(f"--compare-lambda wants exactly two settings, e.g. walk=0,walk=2; got {values!r}")
    return parse_lambdas([parts[0]]), parse_lambdas([parts[1]])


def _load_motion_file(path: str) -> np.ndarray:
    a = np.load(path, allow_pickle=False)
    if a.ndim == 2 and a.shape[1] == 263:
        from core.motion.features import features_to_joints

        return features_to_joints(a.astype(np.float32))
    return _check_joints(a)


def _label(lambdas: dict | None, result) -> str:
    """Row label: the weights the pipeline used, by verb when it reports them."""
    used = getattr(result, "lambdas", None)
    graph = getattr(result, "graph", None)
    if used is not None and graph is not None and len(graph.actions) == len(used):
        return "λ " + ", ".join(f"{a.verb}={w:.2f}" for a, w in zip(graph.actions, used))
    if not lambdas:
        return "λ default"
    return "λ " + ", ".join(f"{k}={v:g}" for k, v in lambdas.items())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m core.render_preview", description=__doc__.split("\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--prompt", help="text to generate from (needs a model)")
    src.add_argument("--joints", help="a .npy motion: (T, 22, 3) joints or (T, 263) features")
    ap.add_argument("--model", default=None, help="model folder (default: models/default)")
    ap.add_argument("--lambda", dest="lambdas", action="append", default=[], metavar="VERB=W",
                    help="guidance weight for an action (repeat; 0 switches it off)")
    ap.add_argument("--compare-lambda", nargs="+", default=None, metavar="SETTING",
                    help="two settings drawn one above the other, e.g. walk=0,walk=2")
    ap.add_argument("--placement", default=None, choices=["whole", "timed"],
                    help="where an action's λ pulls (generate(placement=); default: the model's setting)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n-frames", type=int, default=None, help="motion length in frames (20 fps)")
    ap.add_argument("--steps", default="50,50,50", help="DDIM steps per level m,a,s")
    ap.add_argument("--panels", type=int, default=8, help="frames per row")
    ap.add_argument("--out", required=True, help="PNG file to write")
    args = ap.parse_args(argv)
    try:
        if args.joints:
            joints = _load_motion_file(args.joints)
            render_rows([joints], args.out, labels=[Path(args.joints).stem], panels=args.panels)
        else:
            from core.pipeline import GuidedMotionPipeline

            steps = tuple(int(s) for s in args.steps.split(","))
            if len(steps) != 3:
                raise ValueError(f"--steps wants three numbers m,a,s (e.g. 50,50,50), got {args.steps!r}")
            base = parse_lambdas(args.lambdas)
            settings = [base] if args.compare_lambda is None else [
                {**base, **s} for s in parse_compare(args.compare_lambda)]
            pipe = GuidedMotionPipeline.from_pretrained(args.model)
            motions, labels = [], []
            for lam in settings:
                res = pipe.generate(args.prompt, lambdas=lam or None, seed=args.seed,
                                    n_frames=args.n_frames, steps=steps, placement=args.placement)
                motions.append(res.joints)
                labels.append(_label(lam, res))
            where = "  (λ: each action on its own stretch)" if res.placement == "timed" else ""
            render_rows(motions, args.out, labels=labels, panels=args.panels, title=args.prompt + where)
    except (ValueError, FileNotFoundError) as e:
        print(f"render_preview: {e}", file=sys.stderr)
        return 2
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
