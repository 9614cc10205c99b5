"""The built folder's LICENSE (the data's CC BY-NC 4.0 terms) and README (what was built, how)."""
from __future__ import annotations

from pathlib import Path

CITATION = """@misc{kobayashi2023motion,
  title={Motion Capture Dataset for Practical Use of AI-based Motion Editing and Stylization},
  author={Makito Kobayashi and Chen-Chieh Liao and Keito Inoue and Sentaro Yojima and Masafumi Takahashi},
  year={2023}, eprint={2306.08861}, archivePrefix={arXiv}, primaryClass={cs.CV}
}"""


def _licence_text(src: Path) -> str:
    for p in [src / "LICENSE-dataset-1", src / "LICENSE-dataset-2", *sorted(src.glob("Bandai-Namco-Research-Motiondataset-*/LICENSE"))]:
        if p.is_file():
            return p.read_text(encoding="utf-8")
    return "Creative Commons Attribution-NonCommercial 4.0 International (CC BY-NC 4.0)\nhttps://creativecommons.org/licenses/by-nc/4.0/legalcode\n"


def write_card(out: Path, src: Path, settings, summary: dict) -> None:
    header = (
        "This folder is derived from the Bandai-Namco Research Motion Datasets 1 and 2\n"
        "(c) 2022 Bandai Namco Research Inc., licensed under CC BY-NC 4.0 (terms below).\n"
        "Changes: converted to the HumanML3D representation, cut into windows, mirrored,\n"
        "joined into compositions, and captioned automatically.\n"
        "Cite: Kobayashi et al. 2023, arXiv 2306.08861.\n\n"
    )
    (out / "LICENSE").write_text(header + _licence_text(Path(src)), encoding="utf-8")
    items, comps = summary["items"], summary["compositions"]
    readme = f"""# Bandai-Namco motions in the HumanML3D format

Built by `python -m core.data build-bandai` (GuidedMotion) from `{src}`.

**Licence: CC BY-NC 4.0** (non-commercial use only; see `LICENSE`). Source data
(c) 2022 Bandai Namco Research Inc. If you use it, cite:

```
{CITATION}
```

## Layout (HumanML3D's)
- `new_joint_vecs/<name>.npy` (T, 263) features; `new_joints/<name>.npy` (T, 22, 3) metres, 20 fps,
  recovered from the features as HumanML3D does.
- `texts/<name>.txt`: `caption#word/POS tokens#start#end` (0.0 0.0 = whole sequence).
- `actions/<name>.json`: the local actions and the frames (of `new_joints`, end exclusive) each occupies.
- `train.txt` / `val.txt` / `test.txt`; `Mean.npy` / `Std.npy` over the train split; `meta.json`.

## How it was made
- Clips: {summary['converted_clips']} of {summary['source_clips']} converted; items train/val/test
  {items['train']}/{items['val']}/{items['test']}; compositions {comps['train']}/{comps['val']}/{comps['test']}.
- Clips shorter than {settings.min_frames} frames are dropped (HumanML3D's 40-frame minimum would lose most
  raise-hand clips); clips longer than {settings.max_frames} frames are cut into equal consecutive windows
  (`_w<k>`), each captioned on its own.
- Mirror: {'yes' if settings.mirror else 'no'} (`M` prefix, left/right swapped in joints and captions).
- Captions come from the content and style labels (style as the manner), {settings.captions_per_clip} per
  sequence with varied wording. Walks, runs and turns are captioned from the root path (travel direction
  relative to the facing, turn angle), not from the label alone: some labels are wrong.
- Splits by recording (dataset, content, style, take): windows and mirrors of a take share its split;
  compositions use only clips of their own split. Ratios {list(settings.ratios)}, recordings ordered by a hash seeded with {settings.seed}.
- Compositions: {settings.comp_min_actions}-{settings.comp_max_actions} local actions (clips; a walk that turns
  counts two) joined with {settings.overlap}-frame
  cross-fades (each clip turned and moved to continue the root path), each aiming at a length drawn in
  [{settings.comp_min_frames}, {settings.max_frames}] frames (walks and runs are cropped to fit; gestures stay whole).
- Mean/Std: over the train split (clips and compositions), std averaged within each HumanML3D feature group
  (as HumanML3D's own script does); a group with std ~0 gets 1.
"""
    (out / "README.md").write_text(readme, encoding="utf-8")
