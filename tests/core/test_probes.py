"""Prompt probes: wordings unlike the caption tables, checks calibrated on real Bandai clips, plumbing."""
from __future__ import annotations

import json
import os
import re
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from core.eval import probes as P
from core.eval.probe_prompts import VERB_CLASSES, WORDINGS, side_of

ROOT = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("GM_BANDAI", ROOT / ".cache" / "datasets" / "bandai"))


@pytest.fixture(scope="module")
def data() -> Path:
    if not (DATA / "test.txt").is_file():
        pytest.fail(f"built dataset not found at {DATA}; build it with "
                    "`python -m core.data build-bandai --out .cache/datasets/bandai` (or set GM_BANDAI)")
    return DATA


@pytest.fixture(scope="module")
def test_clips(data):
    return P.load_real(data, "test")


def _clip(clips, prefix: str):
    for c in clips:
        if c.name.startswith(prefix):
            return c
    raise AssertionError(f"no test clip starting with {prefix!r}")


# --------------------------------------------------------------------------- wordings

def _table_strings(obj, out: set) -> None:
    if isinstance(obj, str):
        out.add(obj)
    elif isinstance(obj, dict):
        for k, v in obj.items():
            _table_strings(k, out)
            _table_strings(v, out)
    elif isinstance(obj, (list, tuple, set, frozenset)):
        for v in obj:
            _table_strings(v, out)


POSSESSIVES = ("his", "her", "their", "its", "the", "one's", "my", "your")


def caption_phrases() -> set[str]:
    """Every phrase of core.data.captions, read off the module: its module-level tables (whatever
    they are called or wherever they are imported from, so new paraphrase tables count too), what
    its public phrase functions return for both sides and all angles, with the placeholders
    ({poss}, {dir}, {side}) filled in every way."""
    import inspect

    import core.data.captions as cap

    raw: set[str] = set()
    for name, value in vars(cap).items():
        if name.startswith("_"):
            continue
        if isinstance(value, (dict, list, tuple, set, frozenset)):
            _table_strings(value, raw)
        elif inspect.isfunction(value) and len(inspect.signature(value).parameters) == 1:
            for arg in ["left", "right", *map(float, range(-360, 361, 5))]:
                try:
                    _table_strings(value(arg), raw)
                except Exception:   # noqa: BLE001  a function that takes other arguments: skip it
                    pass
    dirs = sorted({p for a in range(-180, 181, 5) for p in cap.direction_phrases(float(a))}
                  | set(getattr(cap, "IN_PLACE", [])) | {""})
    out: set[str] = set()
    for p in raw:
        todo = [p]
        for key, values in (("{poss}", POSSESSIVES), ("{dir}", dirs), ("{side}", ("left", "right"))):
            todo = [t.replace(key, v) for t in todo for v in values] if any(key in t for t in todo) else todo
        out.update(" ".join(t.split()).lower() for t in todo)
    return {p for p in out if p and "{" not in p}


def modifier_phrases() -> set[str]:
    """The tables' subjects, manners and travel directions: words a wording may share with the
    captions ("a man", "to the left"); what must differ is the action phrase."""
    import core.data.captions as cap

    out = {s.lower() for s in cap.SUBJECTS}
    out |= {m.lower() for ms in getattr(cap, "STYLES", {}).values() for m in ms}
    out |= {d.lower() for a in range(-180, 181, 5) for d in cap.direction_phrases(float(a))}
    out |= {d.lower() for d in getattr(cap, "IN_PLACE", [])}
    return {" ".join(p.replace("{poss}", q).split()) for p in out for q in POSSESSIVES}


def collisions(text: str, phrases: set[str]) -> list[str]:
    """Action phrases of the tables that occur verbatim in `text`: any phrase of >= 2 words that
    is not a subject, manner or direction, or a one-word phrase that is the whole predicate after
    a subject ("a person bows")."""
    import core.data.captions as cap

    low = " ".join(text.lower().split())
    actions = phrases - modifier_phrases()
    hits = [p for p in actions if len(p.split()) >= 2 and re.search(rf"(?<![\w-]){re.escape(p)}(?![\w-])", low)]
    subjects = {s.lower() for s in cap.SUBJECTS} | {"a man", "a woman", "someone", "a person"}
    return hits + [p for p in actions if len(p.split()) == 1 and any(low == f"{s} {p}" for s in subjects)]


def test_caption_phrases_are_read_from_the_module():
    phrases = caption_phrases()
    # spot checks that the collector sees the tables and the phrase functions
    assert {"raises the right hand", "bows", "turns left", "straight ahead"} <= phrases
    assert any(p.startswith("walks ") for p in phrases)
    assert "raises the right hand" in collisions("a person raises the right hand slowly", phrases)
    assert "bows" in collisions("a person bows", phrases)
    assert collisions("a man veers to the left", phrases) == []   # "to the left" is only a direction


def test_no_probe_wording_uses_a_caption_table_phrase():
    phrases = caption_phrases()
    bad = [(fam, t, collisions(t, phrases)) for fam, texts in WORDINGS.items() for t in texts]
    bad = [b for b in bad if b[2]]
    assert not bad, f"probe wordings that repeat caption-table phrases: {bad}"


def test_every_family_has_three_distinct_wordings_naming_its_side():
    assert set(WORDINGS) == set(P.FAMILY_LABELS)
    for fam, texts in WORDINGS.items():
        assert len(texts) >= 3 and len(set(texts)) == len(texts), fam
        side = side_of(fam)
        for t in texts:
            words = set(re.findall(r"[a-z]+", t.lower()))
            if side in ("left", "right"):
                assert side in words and ({"left", "right"} - {side}).isdisjoint(words), t
            elif side == "both":
                assert "both" in words and not words & {"left", "right"}, t
            else:
                assert not words & {"left", "right", "both"}, t


@pytest.mark.parametrize("family,text", [(f, t) for f, ts in WORDINGS.items() for t in ts])
def test_wording_parses_into_one_action_of_its_verb_class(family, text):
    ok, note = P.parse_wording(text, family)
    assert ok, f"{text!r}: {note}"
    assert note.split()[0] in VERB_CLASSES[family.split()[0]]


def test_parse_check_rejects_wrong_wordings():
    assert not P.parse_wording("a person walks forward and then bows", "walk")[0]   # two actions
    assert not P.parse_wording("a person bows", "walk")[0]                          # wrong class
    ok, note = P.parse_wording("a person raises both hands", "raise left")
    assert not ok and "left" in note                                                 # wrong side


# --------------------------------------------------------------------------- checks on real clips

def test_mirrored_clip_labels_swap_sides(data):
    assert P.clip_label("Mdataset-2_raise-up-left-hand_active_001") == "raise-up-right-hand"
    assert P.clip_label("dataset-2_walk-turn-left_normal_001_w1") == "walk-turn-left"
    assert P.clip_label("Mdataset-1_bow_tired_001") == "bow"
    with pytest.raises(ValueError, match="Bandai"):
        P.clip_label("comp_test_0001")
    # the dataset's own captions of a mirrored clip name the swapped side
    caption = (data / "texts" / "Mdataset-2_raise-up-left-hand_active_001.txt").read_text().lower()
    assert "right" in caption and "left" not in caption


def test_recordings_turning_against_their_label_are_left_out(data, tmp_path):
    src = "dataset-2_walk-turn-left_normal_001"
    names = [src, f"M{src}", f"{src}_w0", "dataset-2_walk_normal_001", "comp_test_0000"]
    (tmp_path / "new_joints").mkdir()
    joints = np.load(data / "new_joints" / "dataset-2_walk_normal_001.npy")
    for n in names:
        np.save(tmp_path / "new_joints" / f"{n}.npy", joints)
    (tmp_path / "test.txt").write_text("\n".join(names) + "\n")
    assert [c.name for c in P.load_real(tmp_path, "test")] == names[:4]   # compositions never count
    meta = {"summary": {"turns_against_label": {src: "labelled walk-turn-left but turns right"}}}
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    assert [c.name for c in P.load_real(tmp_path, "test")] == ["dataset-2_walk_normal_001"]


def test_turn_sign_on_real_walk_turn_clips(test_clips):
    left = [c for c in test_clips if c.label == "walk-turn-left"]
    right = [c for c in test_clips if c.label == "walk-turn-right"]
    assert left and right
    assert np.median([P.measure(c.joints).turn_deg for c in left]) > 45     # + = left
    assert np.median([P.measure(c.joints).turn_deg for c in right]) < -45
    c = _clip(test_clips, "dataset-2_walk-turn-left")
    assert P.check("turn left", c.joints).passed and not P.check("turn right", c.joints).passed
    m = _clip(test_clips, "Mdataset-2_walk-turn-left")   # its mirror turns right
    assert P.check("turn right", m.joints).passed and not P.check("turn left", m.joints).passed


# one clip of the class passes, one of a neighbouring class fails
CASES = [
    ("walk", "dataset-2_walk_normal", "dataset-2_run_normal"),
    ("run", "dataset-2_run_normal", "dataset-2_walk_normal"),
    ("raise right", "dataset-2_raise-up-right-hand_normal", "dataset-2_raise-up-left-hand_normal"),
    ("raise left", "dataset-2_raise-up-left-hand_normal", "dataset-2_raise-up-both-hands_normal"),
    ("raise both", "dataset-2_raise-up-both-hands_normal", "dataset-2_wave-both-hands_normal"),
    ("wave right", "dataset-2_wave-right-hand_normal", "dataset-2_raise-up-right-hand_normal"),
    ("wave left", "dataset-2_wave-left-hand_normal", "dataset-2_wave-right-hand_normal"),
    ("wave both", "dataset-2_wave-both-hands_normal", "dataset-2_wave-left-hand_normal"),
    ("bow", "dataset-1_bow", "dataset-2_raise-up-both-hands_normal"),
]


@pytest.mark.parametrize("family,own,other", CASES)
def test_check_on_a_real_clip_of_its_class_and_of_another(test_clips, family, own, other):
    a, b = _clip(test_clips, own), _clip(test_clips, other)
    assert P.check(family, a.joints).passed, (a.name, P.check(family, a.joints).reason)
    assert not P.check(family, b.joints).passed, (b.name, P.check(family, b.joints).reason)


def test_calibration_on_the_test_split(test_clips):
    cal = P.calibrate(test_clips)
    for fam, c in cal.items():
        assert c.real_n >= 5, fam
        assert c.real_pass >= 0.9, (fam, c.real_pass)
        assert c.false_positive <= 0.03, (fam, c.false_positive)
        assert c.frames > 10


def test_checks_hold_on_the_val_split_too(data):
    # thresholds were set on the test split; the val split is a check that they are not fitted to it
    clips = P.load_real(data, "val")
    cal = P.calibrate(clips)
    pooled_real = sum(c.real_pass * c.real_n for c in cal.values()) / sum(c.real_n for c in cal.values())
    assert pooled_real >= 0.9
    assert max(c.false_positive for c in cal.values()) <= 0.05


def test_reversals_count_swings_not_jitter():
    t = np.arange(100) / 20.0
    wave = 0.1 * np.sin(2 * np.pi * 1.0 * t)   # 5 cycles: 10 turning points, each followed by >= 2 cm back
    assert P.reversals(wave, 0.02) == 10
    assert P.reversals(wave[:86], 0.02) == 8   # ends on the extreme at t = 4.25 s: no return, no reversal
    rng = np.random.default_rng(0)
    assert P.reversals(rng.uniform(-0.009, 0.009, 200), 0.02) == 0
    assert P.reversals(np.linspace(0, 1, 50), 0.02) == 0


def test_measure_rejects_bad_joints():
    with pytest.raises(ValueError, match="22, 3"):
        P.measure(np.zeros((10, 21, 3)))
    bad = np.zeros((10, 22, 3))
    bad[3, 4, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        P.measure(bad)
    with pytest.raises(ValueError, match="unknown probe family"):
        P.check("fly", np.zeros((10, 22, 3)))


# --------------------------------------------------------------------------- plumbing

@pytest.fixture(scope="module")
def random_pipe(tmp_path_factory):
    from core.models import save_random_model
    from core.pipeline import GuidedMotionPipeline

    d = save_random_model(tmp_path_factory.mktemp("model") / "m")
    return GuidedMotionPipeline.from_pretrained(d, device="cpu", num_threads=1), d


def test_generated_probe_report(random_pipe, test_clips):
    pipe, _ = random_pipe
    cal = P.calibrate(test_clips)
    res = P.probe_generated(pipe, cal, families=["bow", "raise right"], seeds=[0, 1], steps=(2, 2, 2))
    assert [r.family for r in res] == ["bow", "raise right"]
    for r in res:
        assert r.takes == 2 * len(WORDINGS[r.family])
        assert all(len(w.passed) == 2 and len(w.reasons) == 2 and w.parse_ok for w in r.wordings)
    rep = P.ProbeReport(res, "generated", {"seeds": 2, "steps": [2, 2, 2], "length": "x"})
    md = P.markdown(rep)
    assert md.count(f"\n| bow | {cal['bow'].real_n} | ") == 1            # the summary row
    assert "| raise right | someone shoots his right arm up | shoot up | " in md  # a wording row
    js = P.to_json(rep)
    assert js["overall"] == rep.overall and len(js["families"]) == 2 and js["met"] in (True, False)
    # the same seeds give the same takes
    again = P.probe_generated(pipe, cal, families=["bow"], seeds=[0, 1], steps=(2, 2, 2))
    assert [w.reasons for w in again[0].wordings] == [w.reasons for w in res[0].wordings]


def test_cli_generated_writes_json_and_results(random_pipe, data, tmp_path, capsys):
    from core.eval.__main__ import main

    _, model = random_pipe
    out, md = tmp_path / "p.json", tmp_path / "RESULTS.md"
    md.write_text("# Results\n\nkept\n")
    rc = main(["probes", "--model", str(model), "--data", str(data), "--seeds", "1", "--steps", "2,2,2",
               "--families", "turn left", "--json", str(out), "--results", str(md)])
    assert rc == 0
    table = capsys.readouterr().out
    assert "| turn left | a man veers to his left | veer | " in table
    d = json.loads(out.read_text())
    assert [f["family"] for f in d["families"]] == ["turn left"]
    assert d["families"][0]["takes"] == len(WORDINGS["turn left"])
    text = md.read_text()
    assert "kept" in text and text.count(P.BEGIN) == 1 and "| turn left |" in text
    # --guidance reaches the pipeline: with the pull off the takes are the unguided ones
    base = ["probes", "--model", str(model), "--data", str(data), "--seeds", "1", "--steps", "2,2,2",
            "--families", "turn left", "--json", str(out)]
    assert main(base + ["--guidance", "rho=0"]) == 0
    off = json.loads(out.read_text())
    assert off["info"]["guidance"] == "rho=0" and "guidance rho=0." in capsys.readouterr().out
    pipe, _ = random_pipe
    n = off["families"][0]["frames"]
    unguided = [P.check("turn left", pipe.generate(t, seed=0, n_frames=n, steps=(2, 2, 2),
                                                   lambdas=[0.0] * len(pipe.parse(t).graph.actions)).joints).reason
                for t in WORDINGS["turn left"]]
    assert [w["reasons"][0] for w in off["families"][0]["wordings"]] == unguided
    assert main(base + ["--guidance", "rho=1"]) == 0  # a hard pull: other takes
    hard = json.loads(out.read_text())
    assert [w["reasons"][0] for w in hard["families"][0]["wordings"]] != unguided
    with pytest.raises(SystemExit):
        main(base + ["--guidance", "strength=2"])
    assert "KEY one of" in capsys.readouterr().err


def test_results_block_is_replaced_not_appended(tmp_path):
    md = tmp_path / "RESULTS.md"
    md.write_text("# Results\n\nbefore\n")
    P.write_results(md, "| first |", "cmd 1")
    P.write_results(md, "| second |", "cmd 2")
    text = md.read_text()
    assert text.count(P.BEGIN) == 1 and text.count(P.END) == 1
    assert "before" in text and "| second |" in text and "| first |" not in text


def _random_vae_run(root: Path, level: str, data: Path) -> Path:
    import torch

    from core.models.vae import MotionVAE, vae_preset
    from core.models.weights import atomic_write_json, save_weights

    final = root / f"vae_{level}" / "final"
    cfg = vae_preset("tiny", level)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        vae = MotionVAE(cfg)
    save_weights(final / "model.safetensors", vae)
    atomic_write_json(final / "config.json", cfg.to_dict())
    mean = np.load(data / "Mean.npy").astype(np.float32)
    std = np.load(data / "Std.npy").astype(np.float32)
    save_weights(final / "normalization.safetensors", {"mean": torch.from_numpy(mean), "std": torch.from_numpy(std)})
    return root


def test_recon_mode_on_a_random_vae(tmp_path, data, capsys):
    from core.eval.__main__ import main

    run = _random_vae_run(tmp_path / "run", "action", data)
    vae, mean, std = P.load_vae(run, "action")
    vae2, _, _ = P.load_vae(run / "vae_action" / "final", "action")   # the final/ folder itself
    assert vae.cfg == vae2.cfg
    clips = P.load_real(data, "test", features=True)
    res = P.probe_recon(vae, mean, std, clips, families=["walk", "bow"])
    # the real rates come from the clips' own features: the calibration's rates
    cal = P.calibrate(P.load_real(data, "test"))
    for r in res:
        assert r.calibration.real_n == cal[r.family].real_n
        assert abs(r.calibration.real_pass - cal[r.family].real_pass) < 0.05
        assert 0.0 <= r.recon_pass <= 1.0
    # a random decoder cannot bow
    assert res[1].recon_pass == 0.0
    out = tmp_path / "r.json"
    assert main(["probes", "--recon", str(run), "--level", "action", "--data", str(data),
                 "--families", "bow", "--json", str(out)]) == 0
    assert "reconstruction pass" in capsys.readouterr().out
    assert json.loads(out.read_text())["families"][0]["recon_pass"] == 0.0


def test_cli_reports_bad_inputs(tmp_path, data, capsys):
    from core.eval.__main__ import main

    assert main(["probes", "--recon", str(tmp_path), "--data", str(data)]) == 2
    assert "no VAE at" in capsys.readouterr().err
    assert main(["probes", "--real-only", "--data", str(tmp_path)]) == 2
    assert "build-bandai" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["probes", "--families", "fly"])


def test_real_only_table(data, capsys):
    from core.eval.__main__ import main

    assert main(["probes", "--real-only", "--data", str(data)]) == 0
    out = capsys.readouterr().out
    for fam in P.FAMILIES:
        assert f"| {fam} |" in out


def test_boundaries_subcommand_is_dispatched(monkeypatch):
    from core.eval.__main__ import SUBCOMMANDS, main

    assert SUBCOMMANDS["boundaries"] == "core.eval.boundaries"
    seen = []
    fake = types.ModuleType("core.eval.boundaries")
    fake.main = lambda argv: seen.append(list(argv)) or 0
    monkeypatch.setitem(sys.modules, "core.eval.boundaries", fake)
    assert main(["boundaries", "--x", "1"]) == 0
    assert seen == [["--x", "1"]]
