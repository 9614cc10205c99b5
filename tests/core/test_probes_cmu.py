"""Probe checks of the CMU families: each passes on real CMU clips of its family and fails on clips
of the others; the wordings parse into one action of the family's verb class; the CLI runs them."""
from __future__ import annotations

import json
import os
import re
from pathlib import Path

import pytest

from core.eval import probe_checks as C
from core.eval import probes as P
from core.eval.probe_prompts import CMU_WORDINGS, VERB_CLASSES

ROOT = Path(__file__).resolve().parents[2]
SRC = Path(os.environ.get("GM_CMU_SRC", ROOT.parent / "shared" / "data" / "cmu-mocap"))
BUILT = ROOT / ".cache" / "datasets" / "cmu"

# family -> an item of its own that the check must pass (the mirrored copy too)
OWN = {
    "jump": "cmu_118_08_h0", "squat": "cmu_23_14_w0", "kick": "cmu_74_04_h0", "sit down": "cmu_13_05_h0",
    "walk backwards": "cmu_136_29_h0", "side-step": "cmu_78_29_h0", "spin around": "cmu_102_11_h0",
    "pick up": "cmu_63_30_h0", "throw": "cmu_79_35_h1", "punch": "cmu_02_05_h0", "lie down": "cmu_140_02_w0",
    "get up": "cmu_114_02_h1", "hop on one leg": "cmu_132_27_h0",
}
# (check, clip's family) pairs where the check rightly passes too: a hop on one leg is a jump, and
# the lie-down take (140_02) also gets up, walks backwards on the floor and has a wrist near it
OVERLAPS = {("jump", "hop on one leg"), ("get up", "lie down"), ("walk backwards", "lie down"),
            ("pick up", "lie down")}


def _trial(name: str) -> str:
    return re.fullmatch(r"M?cmu_(\d+_\d+)_[hw]\d+", name).group(1)


@pytest.fixture(scope="module")
def cmu_root(tmp_path_factory) -> Path:
    """A small CMU build of the trials above (from the source, so it runs on a fresh machine);
    the full build when the source is not there."""
    if (SRC / "texts.jsonl").is_file():
        from core.data.cmu import CMUSettings, build_cmu

        out = tmp_path_factory.mktemp("cmu") / "cmu"
        trials = tuple(sorted({_trial(n) for n in OWN.values()}))
        build_cmu(CMUSettings(src=str(SRC), out=str(out), trials=trials, workers=1), log=lambda msg: None)
        return out
    if (BUILT / "meta.json").is_file():
        return BUILT
    pytest.fail(f"neither the CMU source ({SRC}) nor a built folder ({BUILT}) is here")


@pytest.fixture(scope="module")
def clips(cmu_root):
    return {c.name: c for c in C.load_cmu(cmu_root, ("train", "val", "test"))}


def test_the_items_are_labelled_with_their_family(clips):
    for fam, name in OWN.items():
        assert fam in clips[name].families, (name, clips[name].families)
        assert fam in clips[f"M{name}"].families


@pytest.mark.parametrize("family", C.CMU_FAMILIES)
def test_check_passes_its_own_clips_and_fails_the_others(clips, family):
    for name in (OWN[family], f"M{OWN[family]}"):
        r = C.check_cmu(family, clips[name].joints)
        assert r.passed, (family, name, r.reason)
    for other, name in OWN.items():
        if other == family or (family, other) in OVERLAPS or family in clips[name].mentioned:
            continue
        r = C.check_cmu(family, clips[name].joints)
        assert not r.passed, (family, "passed on", other, name, r.reason)


def test_probes_check_dispatches_the_cmu_families(clips):
    j = clips[OWN["kick"]].joints
    assert P.check("kick", j).passed and not P.check("squat", j).passed
    with pytest.raises(ValueError, match="unknown"):
        C.check_cmu("walk", j)


def test_labels_read_the_descriptions():
    fams, any_fams = C.cmu_families_of(["a person jumps up and down", "someone jumps in place",
                                        "a man does jumping jacks"])
    assert fams == ["jump"] and any_fams == ["jump"]
    assert C.cmu_families_of(["a man does jumping jacks"]) == ([], [])
    assert not C.names_action("sit down", "a person does sit-ups")
    assert not C.names_action("throw", "a person catches a ball thrown by someone")
    assert C.names_action("get up", "a person lying on the floor gets up")
    assert not C.names_action("get up", "a person gets up from a chair")   # not from the floor
    assert C.names_action("walk backwards", "a man walks backwards slowly")
    assert C.names_action("hop on one leg", "a girl hops on her left foot")


def test_windows_of_long_trials_are_left_out():
    names = {"cmu_01_01_w0", "cmu_01_01_w1", "cmu_02_02_w0", "Mcmu_01_01_w0", "Mcmu_01_01_w1", "cmu_03_03_h0"}
    assert C._whole_trial_windows(names) == {"cmu_01_01_w0", "cmu_01_01_w1", "Mcmu_01_01_w0", "Mcmu_01_01_w1"}


def test_body_frame_travel_of_a_backwards_walk():
    import numpy as np

    j = np.zeros((41, 22, 3))
    j[:, 1, 0], j[:, 2, 0] = 0.1, -0.1            # hips: left at +X, so the body faces +Z
    j[:, 16, 0], j[:, 17, 0] = 0.2, -0.2
    j[:, :, 2] -= np.linspace(0, 2, 41)[:, None]  # moves to -Z: backwards
    j[:, :, 1] = 1.0
    j[:, 15, 1] = 1.6
    m = C.measure_cmu(j)
    assert m.back == pytest.approx(2.0, abs=1e-6) and m.side < 0.01
    assert C.check_cmu("walk backwards", measures=m).passed and not C.check_cmu("side-step", measures=m).passed


# --------------------------------------------------------------------------- wordings

@pytest.mark.parametrize("family,text", [(f, t) for f, ts in CMU_WORDINGS.items() for t in ts])
def test_cmu_wording_parses_into_one_action_of_its_verb_class(family, text):
    ok, note = P.parse_wording(text, family)
    assert ok, f"{text!r}: {note}"
    assert note.split()[0] in VERB_CLASSES[family]


def test_every_cmu_family_has_three_distinct_wordings():
    assert list(CMU_WORDINGS) == C.CMU_FAMILIES
    for fam, texts in CMU_WORDINGS.items():
        assert len(texts) >= 3 and len(set(texts)) == len(texts), fam


def test_wordings_are_not_the_cmu_descriptions():
    """No four words in a row of a wording (its subject left out) occur in a description of a
    clip of its family (the full build's test split, or the small build's clips)."""
    root = BUILT if (BUILT / "meta.json").is_file() else None
    if root is None:
        pytest.skip("needs the built CMU folder")
    clips = C.load_cmu(root, ("test",))
    bad = []
    for fam, texts in CMU_WORDINGS.items():
        descs = [d.lower() for c in clips if fam in c.families for d in C.descriptions(root, c.name)]
        for t in texts:
            words = re.findall(r"[a-z']+", t.lower())[1:]
            grams = [" ".join(words[i:i + 4]) for i in range(max(1, len(words) - 3))]
            bad += [(fam, t, g) for g in grams if any(re.search(rf"\b{re.escape(g)}\b", d) for d in descs)]
    assert not bad


# --------------------------------------------------------------------------- CLI

def test_cli_real_only_cmu(cmu_root, tmp_path, capsys):
    from core.eval.__main__ import main

    out = tmp_path / "c.json"
    assert main(["probes", "--real-only", "--families", "cmu", "--cmu-data", str(cmu_root), "--json", str(out)]) == 0
    table = capsys.readouterr().out
    for fam in C.CMU_FAMILIES:
        assert f"| {fam} |" in table
    d = json.loads(out.read_text())
    assert [f["family"] for f in d["families"]] == C.CMU_FAMILIES
    assert d["info"]["cmu_real_pass_matrix"]["jump"]["own"][1] >= 2
    assert main(["probes", "--real-only", "--families", "cmu", "--cmu-data", str(tmp_path)]) == 2
    assert "build-cmu" in capsys.readouterr().err
    assert P._families("all") == P.FAMILIES + C.CMU_FAMILIES and P._families("bandai") == P.FAMILIES
    assert P._families("jump,walk") == ["jump", "walk"]


def test_generated_report_for_cmu_families(cmu_root, tmp_path):
    from core.models import save_random_model
    from core.pipeline import GuidedMotionPipeline

    pipe = GuidedMotionPipeline.from_pretrained(save_random_model(tmp_path / "m"), device="cpu", num_threads=1)
    cal = P.calibrate_cmu(C.load_cmu(cmu_root, ("train", "val", "test")))
    res = P.probe_generated(pipe, cal, families=["jump", "kick"], seeds=[0], steps=(2, 2, 2))
    assert [r.takes for r in res] == [len(CMU_WORDINGS["jump"]), len(CMU_WORDINGS["kick"])]
    rep = P.ProbeReport(res, "generated", {"seeds": 1, "steps": [2, 2, 2], "length": "x"})
    md = P.markdown(rep)
    assert "CMU families:" in md and "Overall:" not in md and "| jump | a man springs up off the ground |" in md
    js = P.to_json(rep)
    assert "cmu" in js and "met" not in js and js["cmu"]["targets"]["families"] == 10


def test_recon_mode_for_cmu_families(cmu_root, tmp_path, capsys):
    """--recon runs the CMU families on encode -> decode of their clips: the real rate from the
    clips' own features, a random decoder failing the jump."""
    from core.eval.__main__ import main
    from tests.core.test_probes import _random_vae_run

    run = _random_vae_run(tmp_path / "run", "specific", cmu_root)
    vae, mean, std = P.load_vae(run, "specific")
    clips = C.load_cmu(cmu_root, ("train", "val", "test"))
    cal = P.calibrate_cmu(clips)
    res = P.probe_recon_cmu(vae, mean, std, cmu_root, clips, families=["jump", "kick"], calibration=cal)
    assert [r.family for r in res] == ["jump", "kick"]
    assert res[0].calibration.real_n >= 2 and res[0].calibration.real_pass >= 0.5
    assert res[0].recon_pass == 0.0
    out = tmp_path / "r.json"
    assert main(["probes", "--recon", str(run), "--families", "jump", "--cmu-data", str(cmu_root),
                 "--cmu-splits", "train,val,test", "--json", str(out)]) == 0
    assert "| jump |" in capsys.readouterr().out
    assert json.loads(out.read_text())["families"][0]["recon_pass"] == 0.0
