"""The stick-figure preview: real PNGs of the expected size with something drawn on them."""
from __future__ import annotations

import numpy as np
import pytest

from core import render_preview as rp


def _read_png(path):
    import matplotlib.image as mpimg

    return mpimg.imread(str(path))


def _ink(img) -> float:
    """Share of pixels that are not (nearly) white."""
    return float((img[..., :3].min(axis=-1) < 0.9).mean())


def test_strip_of_real_joints(ref_joints, tmp_path):
    out = rp.render_rows([ref_joints], tmp_path / "ref.png", labels=["012314"], panels=6)
    img = _read_png(out)
    w, h = rp.figure_size_px(6, 1)
    assert img.shape[:2] == (h, w)
    assert 0.01 < _ink(img) < 0.5
    # the left-leg chain colour (#1f77b4) is on the page: the skeleton was drawn, not just frames
    blue = np.array([0x1F, 0x77, 0xB4]) / 255
    assert (np.abs(img[..., :3] - blue).max(axis=-1) < 0.05).sum() > 50


def test_two_rows_and_differences_show(ref_joints, tmp_path):
    a = rp.render_rows([ref_joints, ref_joints], tmp_path / "same.png", panels=4)
    b = rp.render_rows([ref_joints, ref_joints[::-1].copy()], tmp_path / "diff.png", panels=4)
    ia, ib = _read_png(a), _read_png(b)
    w, h = rp.figure_size_px(4, 2)
    assert ia.shape[:2] == ib.shape[:2] == (h, w)
    half = h // 2
    # same first row, same scale (a reversed clip spans the same space): identical top halves
    np.testing.assert_array_equal(ia[:half - 20], ib[:half - 20])
    # the reversed clip in the second row draws differently
    assert _ink(1 - np.abs(ib[half:] - ia[half:])) > 0.01
    # and drawing is deterministic
    again = _read_png(rp.render_rows([ref_joints, ref_joints[::-1].copy()], tmp_path / "again.png", panels=4))
    np.testing.assert_array_equal(again, ib)


def test_facing_direction_of_reference(ref_joints):
    fwd, lat = rp.side_axes(ref_joints)
    # HumanML3D samples start facing +Z
    assert fwd[2] > 0.99 and abs(fwd[1]) == 0.0
    assert abs(float(fwd @ lat)) < 1e-9


def test_cli_joints_and_features(hml3d_ref, tmp_path):
    out = tmp_path / "j.png"
    assert rp.main(["--joints", str(hml3d_ref / "new_joints" / "012314.npy"), "--out", str(out), "--panels", "5"]) == 0
    assert _read_png(out).shape[:2] == rp.figure_size_px(5, 1)[::-1]
    out2 = tmp_path / "f.png"
    assert rp.main(["--joints", str(hml3d_ref / "new_joint_vecs" / "012314.npy"), "--out", str(out2), "--panels", "5"]) == 0
    assert _ink(_read_png(out2)) > 0.01


def test_bad_input_is_reported(tmp_path, capsys):
    with pytest.raises(ValueError, match=r"\(T, 22, 3\)"):
        rp.render_rows([np.zeros((10, 24, 3))], tmp_path / "x.png")
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((10, 5)))
    assert rp.main(["--joints", str(bad), "--out", str(tmp_path / "y.png")]) == 2
    assert "(T, 22, 3)" in capsys.readouterr().err
    assert not (tmp_path / "y.png").exists()


def test_lambda_parsing():
    assert rp.parse_lambdas(["walk=1.5", "1=0", "wave=0.5+jump=2"]) == {"walk": 1.5, 1: 0.0, "wave": 0.5, "jump": 2.0}
    assert rp.parse_compare(["walk=0,walk=2"]) == ({"walk": 0.0}, {"walk": 2.0})
    assert rp.parse_compare(["walk=0+wave=1", "walk=2"]) == ({"walk": 0.0, "wave": 1.0}, {"walk": 2.0})
    with pytest.raises(ValueError, match="VERB=WEIGHT"):
        rp.parse_lambdas(["walk"])
    with pytest.raises(ValueError, match="number"):
        rp.parse_lambdas(["walk=fast"])
    with pytest.raises(ValueError, match="exactly two"):
        rp.parse_compare(["walk=0,walk=1,walk=2"])


@pytest.mark.slow  # loads the pipeline (diffusers, MiniLM, spaCy): ~10 s idle, ~30 s on a shared machine
def test_cli_prompt_with_two_lambda_settings(tmp_path):
    from core.models import save_random_model

    model = save_random_model(tmp_path / "model", preset="tiny")
    out = tmp_path / "cmp.png"
    rc = rp.main(["--prompt", "a person walks forward then waves", "--model", str(model), "--steps", "2,2,2",
                  "--n-frames", "40", "--compare-lambda", "walk=0,walk=2", "--panels", "4", "--out", str(out)])
    assert rc == 0
    img = _read_png(out)
    assert img.shape[:2] == rp.figure_size_px(4, 2)[::-1] and _ink(img) > 0.01
    assert rp.main(["--prompt", "a person walks", "--model", str(model), "--steps", "2,2",
                    "--out", str(tmp_path / "x.png")]) == 2


def test_placement_reaches_the_take(tmp_path, monkeypatch):
    from core.models import save_random_model

    model = save_random_model(tmp_path / "model", preset="tiny")
    kw = ["--prompt", "a person walks forward then waves", "--model", str(model), "--steps", "2,2,2",
          "--n-frames", "40", "--lambda", "wave=1", "--panels", "4", "--out", str(tmp_path / "x.png")]
    drawn = []
    real = rp.render_rows
    monkeypatch.setattr(rp, "render_rows", lambda motions, out, **k: drawn.append((motions, k)) or real(motions, out, **k))
    assert rp.main(kw + ["--placement", "whole"]) == 0 and rp.main(kw) == 0  # the model's own: timed
    (whole, kw_), (timed, kt) = drawn
    assert not np.array_equal(timed[0], whole[0])  # another take, not only another title
    assert kt["title"].endswith("(λ: each action on its own stretch)") and kw_["title"] == "a person walks forward then waves"
    with pytest.raises(SystemExit):
        rp.main(kw + ["--placement", "stretch"])
