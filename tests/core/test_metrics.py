"""The T2M metrics and foot skating against closed-form and constructed cases."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.special import gammaln

from core.eval import footskate, metrics


def _sqrtm_psd(a: np.ndarray) -> np.ndarray:
    w, v = np.linalg.eigh(a)
    return (v * np.sqrt(np.clip(w, 0, None))) @ v.T


def _analytic_frechet(mu1, s1, mu2, s2) -> float:
    # symmetric form tr(S1 + S2 - 2 (S1^1/2 S2 S1^1/2)^1/2), computed by eigen-decomposition only
    r1 = _sqrtm_psd(s1)
    cross = _sqrtm_psd(r1 @ s2 @ r1)
    return float(np.sum((mu1 - mu2) ** 2) + np.trace(s1 + s2 - 2 * cross))


def _random_spd(rng, d):
    a = rng.normal(size=(d, d))
    return a @ a.T / d + 0.1 * np.eye(d)


def _mean_chi(d: int) -> float:
    return float(np.sqrt(2.0) * np.exp(gammaln((d + 1) / 2) - gammaln(d / 2)))


# ----------------------------------------------------------------------------- FID
def test_frechet_distance_diagonal_closed_form():
    mu1, mu2 = np.array([0.0, 1.0, 2.0]), np.array([1.0, 1.0, 0.0])
    v1, v2 = np.array([1.0, 4.0, 9.0]), np.array([4.0, 1.0, 1.0])
    expected = np.sum((mu1 - mu2) ** 2) + np.sum((np.sqrt(v1) - np.sqrt(v2)) ** 2)  # = 5 + 1 + 1 + 4
    assert metrics.frechet_distance(mu1, np.diag(v1), mu2, np.diag(v2)) == pytest.approx(expected, abs=1e-9)
    assert expected == pytest.approx(11.0)


def test_frechet_distance_full_covariance_matches_analytic():
    rng = np.random.default_rng(0)
    d = 6
    mu1, mu2 = rng.normal(size=d), rng.normal(size=d)
    s1, s2 = _random_spd(rng, d), _random_spd(rng, d)
    got = metrics.frechet_distance(mu1, s1, mu2, s2)
    assert got == pytest.approx(_analytic_frechet(mu1, s1, mu2, s2), rel=1e-7)
    assert metrics.frechet_distance(mu1, s1, mu1, s1) == pytest.approx(0.0, abs=1e-7)


def test_fid_of_samples_approaches_the_gaussians_distance():
    rng = np.random.default_rng(1)
    d, n = 4, 200_000
    mu1, mu2 = np.zeros(d), np.array([1.0, -0.5, 0.0, 2.0])
    s1, s2 = _random_spd(rng, d), _random_spd(rng, d)
    a = rng.multivariate_normal(mu1, s1, size=n)
    b = rng.multivariate_normal(mu2, s2, size=n)
    expected = _analytic_frechet(mu1, s1, mu2, s2)
    assert metrics.fid(a, b) == pytest.approx(expected, rel=0.02)
    # same distribution, two draws: close to zero
    assert metrics.fid(a, rng.multivariate_normal(mu1, s1, size=n)) < 0.01


def test_fid_rejects_bad_input():
    with pytest.raises(ValueError, match="2-D"):
        metrics.fid(np.zeros(5), np.zeros((5, 2)))
    with pytest.raises(ValueError, match="at least 2"):
        metrics.fid(np.zeros((1, 3)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="NaN"):
        metrics.fid(np.full((4, 3), np.nan), np.zeros((5, 3)))


# ----------------------------------------------------------------------------- R-Precision / MM-Dist
def test_r_precision_identical_embeddings_is_one():
    rng = np.random.default_rng(2)
    e = rng.normal(size=(96, 16))
    s = metrics.r_precision(e, e.copy(), rng=np.random.default_rng(0))
    np.testing.assert_allclose(s.top_k, [1.0, 1.0, 1.0])
    assert s.mm_dist == pytest.approx(0.0, abs=1e-6)
    assert s.n_used == 96 and s.batch_size == 32


def test_r_precision_derangement_scores_zero_top1():
    rng = np.random.default_rng(3)
    e = rng.normal(size=(32, 8))
    perm = np.roll(np.arange(32), 1)  # every motion gets another motion's exact description
    s = metrics.r_precision(e, e[perm])
    assert s.top_k[0] == 0.0


def test_r_precision_true_text_second_nearest():
    # pairs (a, b) far apart from other pairs: motion a = 0, b = 4; text_a = 3, text_b = 1
    motions, texts = [], []
    for p in range(16):
        o = 100.0 * p
        motions += [[o], [o + 4.0]]
        texts += [[o + 3.0], [o + 1.0]]
    s = metrics.r_precision(np.array(motions), np.array(texts))
    np.testing.assert_allclose(s.top_k, [0.0, 1.0, 1.0])
    assert s.mm_dist == pytest.approx(3.0)
    # ranked from the text side: text_a = 3 is nearer motion b = 4, text_b = 1 nearer motion a = 0
    np.testing.assert_allclose(metrics.r_precision(np.array(motions), np.array(texts), query="text").top_k,
                               [0.0, 1.0, 1.0])


def test_r_precision_query_side_matters():
    # motions 0, 10, 20, 30; their texts 0.1, 4, 14, 24. Motion side: motions 0 and 30 find their
    # own text nearest (2 of 4). Text side: only text 0.1 does; 4, 14, 24 are nearer the motion below.
    motions = np.array([[0.0], [10.0], [20.0], [30.0]])
    texts = np.array([[0.1], [4.0], [14.0], [24.0]])
    m_side = metrics.r_precision(motions, texts, top_k=1).top_k[0]
    t_side = metrics.r_precision(motions, texts, top_k=1, query="text").top_k[0]
    assert m_side == pytest.approx(0.5) and t_side == pytest.approx(0.25)
    with pytest.raises(ValueError, match="query"):
        metrics.r_precision(motions, texts, query="both")


def test_r_precision_collapsed_embeddings_score_chance():
    z = np.zeros((32, 4))
    np.testing.assert_allclose(metrics.r_precision(z, z).top_k, [1 / 32, 2 / 32, 3 / 32])


def test_r_precision_small_set_and_remainder():
    rng = np.random.default_rng(4)
    e = rng.normal(size=(70, 5))
    s = metrics.r_precision(e, e, rng=rng)
    assert s.n_used == 64 and s.batch_size == 32  # remainder of 6 dropped
    s = metrics.r_precision(e[:10], e[:10])
    assert s.n_used == 10 and s.batch_size == 10
    with pytest.raises(ValueError, match="pair up"):
        metrics.r_precision(e, e[:-1])


def test_mm_dist_constant_offset():
    rng = np.random.default_rng(5)
    m = rng.normal(size=(40, 3))
    offset = np.array([0.0, 1.2, 1.6])  # norm 2
    assert metrics.mm_dist(m, m + offset) == pytest.approx(2.0)


# ----------------------------------------------------------------------------- Diversity / MModality
def test_diversity_gaussian_expectation_and_scaling():
    rng = np.random.default_rng(6)
    d = 16
    x = rng.normal(size=(3000, d))
    div, used = metrics.diversity(x, rng=np.random.default_rng(0))
    assert used == 300
    # |x - y| for x, y ~ N(0, I): sqrt(2) * chi_d
    assert div == pytest.approx(np.sqrt(2) * _mean_chi(d), rel=0.05)
    div3, _ = metrics.diversity(3 * x, rng=np.random.default_rng(0))
    assert div3 == pytest.approx(3 * div)
    same, _ = metrics.diversity(np.ones((50, d)), rng=rng)
    assert same == 0.0


def test_diversity_small_set_uses_fewer_pairs():
    _, used = metrics.diversity(np.random.default_rng(0).normal(size=(40, 3)), rng=np.random.default_rng(0))
    assert used == 40


def test_multimodality_gaussian_expectation():
    rng = np.random.default_rng(7)
    n_texts, n_gen, d, sigma = 400, 20, 8, 0.5
    centres = rng.normal(scale=10.0, size=(n_texts, 1, d))  # far apart: only spread within a text counts
    gens = centres + sigma * rng.normal(size=(n_texts, n_gen, d))
    mm = metrics.multimodality(gens, rng=np.random.default_rng(0))
    # two independent draws of 10 of 20 coincide with probability 1/20 (T2M samples them so)
    expected = (1 - 1 / n_gen) * sigma * np.sqrt(2) * _mean_chi(d)
    assert mm == pytest.approx(expected, rel=0.05)
    with pytest.raises(ValueError, match="n_texts, n_generations"):
        metrics.multimodality(gens[0], rng=rng)


def test_same_caption_spread_reads_only_shared_captions():
    rng = np.random.default_rng(3)
    d, sigma = 8, 0.5
    keys, feats = [], []
    for g in range(300):                      # 300 captions, 2-5 takes each, far apart
        c = rng.normal(scale=10.0, size=d)
        for _ in range(int(rng.integers(2, 6))):
            keys.append(("take", g))
            feats.append(c + sigma * rng.normal(size=d))
    for s in range(50):                       # captions of one clip: no pair, not counted
        keys.append(("single", s))
        feats.append(rng.normal(scale=10.0, size=d))
    mean, ci, n = metrics.same_caption_spread(np.array(feats), keys)
    assert n == 300 and 0 < ci < 0.05
    assert mean == pytest.approx(sigma * np.sqrt(2) * _mean_chi(d), rel=0.03)   # all pairs: no self-pairs
    mean, ci, n = metrics.same_caption_spread(np.array(feats[-50:]), keys[-50:])
    assert n == 0 and np.isnan(mean)
    with pytest.raises(ValueError, match="N keys"):
        metrics.same_caption_spread(np.array(feats), keys[:-1])


def test_mean_ci():
    m, ci = metrics.mean_ci([1.0, 2.0, 3.0, 4.0])
    assert m == 2.5
    assert ci == pytest.approx(1.96 * np.sqrt(1.25) / 2)


# ----------------------------------------------------------------------------- foot skating
def _standing(t: int) -> np.ndarray:
    j = np.zeros((t, 22, 3), dtype=np.float32)
    j[:, :, 1] = 1.0  # everything off the floor ...
    j[:, footskate.FOOT_JOINTS, 1] = 0.02  # ... except the feet
    return j


def test_planted_feet_do_not_skate():
    assert footskate.foot_skating_ratio(_standing(40)) == 0.0


def test_sliding_foot_skates():
    j = _standing(41)
    j[:, 10, 0] = np.arange(41) * 0.05  # left toe slides 5 cm per frame on the floor
    assert footskate.foot_skating_ratio(j) == 1.0
    half = _standing(41)
    half[:21, 10, 0] = np.arange(21) * 0.05  # slides for 20 of the 40 transitions, then stops
    half[21:, 10, 0] = 1.0
    assert footskate.foot_skating_ratio(half) == pytest.approx(20 / 40)
    slow = _standing(41)
    slow[:, 10, 0] = np.arange(41) * 0.01  # 1 cm per frame: under the 2.5 cm threshold
    assert footskate.foot_skating_ratio(slow) == 0.0


def test_lifted_or_flagged_off_foot_is_a_step_not_a_skate():
    j = _standing(41)
    j[:, 10, 0] = np.arange(41) * 0.05
    j[:, 10, 1] = 0.3  # in the air
    assert footskate.foot_skating_ratio(j) == 0.0
    j[:, 10, 1] = 0.02
    flags = np.ones((41, 4))
    flags[:, 1] = 0.0  # left toe flagged as not in contact
    assert footskate.foot_skating_ratio(j, flags) == 0.0
    assert footskate.foot_skating_ratio(j, np.ones((40, 4))) == 1.0


def test_foot_skating_rejects_bad_shapes():
    with pytest.raises(ValueError, match=r"\(T, 22, 3\)"):
        footskate.foot_skating_ratio(np.zeros((10, 24, 3)))
    with pytest.raises(ValueError, match="contacts"):
        footskate.foot_skating_ratio(_standing(10), np.zeros((5, 4)))


def test_real_reference_motion_skates_little(hml3d_ref):
    joints = np.load(hml3d_ref / "new_joints" / "012314.npy", allow_pickle=False)
    feats = np.load(hml3d_ref / "new_joint_vecs" / "012314.npy", allow_pickle=False)
    contacts = footskate.contacts_from_features(feats)
    ratio = footskate.foot_skating_ratio(joints, contacts)
    assert 0.0 <= ratio < 0.1
    # a copy whose whole body glides 10 cm per frame skates wherever a foot is down
    glide = joints.copy()
    glide[:, :, 0] += np.arange(len(joints))[:, None] * 0.10
    assert footskate.foot_skating_ratio(glide, contacts) > 0.5


def test_fid_with_fewer_samples_than_dimensions_stays_finite():
    rng = np.random.default_rng(8)
    a, b = rng.normal(size=(10, 32)), rng.normal(size=(12, 32)) + 1.0
    v = metrics.fid(a, b)
    assert np.isfinite(v) and v > 25.0  # the mean shift alone contributes |1|^2 * 32 = 32


# ----------------------------------------------------------------------------- controllability
def test_lambda_sweep_and_spearman():
    from core.eval import controllability as ctl

    assert ctl.lambda_sweep() == [0.0, 0.5, 1.0, 1.5, 2.0]  # absolute: the slider's 0..2
    assert ctl.lambda_sweep(3, max_value=1.0) == [0.0, 0.5, 1.0]
    lams = ctl.lambda_sweep()
    assert ctl.spearman(lams, [5.0, 4.0, 3.5, 1.0, 0.2]) == pytest.approx(-1.0)
    assert ctl.spearman(lams, [5.0, 4.0, 4.5, 1.0, 0.2]) == pytest.approx(-0.9)
    assert np.isnan(ctl.spearman(lams, [1.0] * 5))  # guidance with no effect: no ranking at all
    with pytest.raises(ValueError, match="same length"):
        ctl.spearman([0, 1], [1, 2, 3])
    with pytest.raises(ValueError, match="at least 2"):
        ctl.lambda_sweep(n_values=1)
    with pytest.raises(ValueError, match="positive"):
        ctl.lambda_sweep(max_value=0.0)


def test_controllability_summary():
    from core.eval.controllability import ControllabilitySummary, Curve

    lams = [0.0, 0.5, 1.0, 1.5, 2.0]
    falling = Curve("a person walks then waves", 0, "walk", lams, [4.0, 3.0, 2.0, 1.0, 0.5])
    rising = Curve("a person walks then waves", 1, "wave", lams, [1.0, 1.1, 1.2, 1.3, 1.4])
    flat = Curve("a person bows then runs", 0, "bow", lams, [2.0] * 5)
    s = ControllabilitySummary([falling, rising, flat])
    mean, _ = s.mean_ci()
    assert mean == pytest.approx(0.0)  # the flat sweep (NaN) is left out of the mean
    assert s.share_on_target == pytest.approx(1 / 3)  # ... and counts as a miss
    np.testing.assert_allclose(s.mean_distance_by_step()[0], 1.0)
    np.testing.assert_allclose(s.mean_distance_by_step()[-1], (0.5 / 4 + 1.4 + 1.0) / 3)
    assert s.stretch_distance_by_step() == [] and np.isnan(s.stretch_mean_ci()[0])
    # the stretch reading: its own Spearman and share, over the curves that have one
    on_stretch = ControllabilitySummary([Curve("a person walks then waves", 1, "wave", lams, [1.0, 1.1, 1.2, 1.3, 1.4],
                                               [4.0, 2.0, 1.0, 0.8, 0.5]), flat])
    assert on_stretch.curves[0].stretch_spearman == pytest.approx(-1.0) and on_stretch.curves[0].spearman == pytest.approx(1.0)
    assert on_stretch.stretch_mean_ci()[0] == pytest.approx(-1.0) and on_stretch.stretch_share_on_target == 1.0
    np.testing.assert_allclose(on_stretch.stretch_distance_by_step(), [1.0, 0.5, 0.25, 0.2, 0.125])


def test_slider_sweep_on_a_random_model(tmp_path):
    from core.eval import slider
    from core.models import save_random_model
    from core.pipeline import GuidedMotionPipeline

    pipe = GuidedMotionPipeline.from_pretrained(save_random_model(tmp_path / "m", preset="tiny", seed=0), device="cpu")
    s = slider.sweep(pipe, "a person walks forward, then raises both arms", 1, n_frames=40, steps=(2, 2, 2), n_values=3)
    assert s["lambdas"] == [0.0, 1.0, 2.0] and len(s["distances"]) == 3
    assert s["move_cm"] > 0                                  # λ = 2 is not the λ = 0 take
    assert s["dist_ratio"] == pytest.approx(s["distances"][-1] / s["distances"][0])
    assert all(np.isfinite([s["skating_0"], s["skating_max"], s["max_feature"]]))
    assert len(s["stretch_distances"]) == 3 and s["stretch_ratio"] == pytest.approx(
        s["stretch_distances"][-1] / s["stretch_distances"][0])
    r = slider.summarize([s, dict(s, spearman=float("nan"), skating_max=3 * s["skating_max"])])
    assert r["sweeps"] == 2 and r["spearman_on_target"] <= 0.5  # a NaN sweep counts as a miss
    assert r["stretch_ratio"] == pytest.approx(s["stretch_ratio"])
    with pytest.raises(ValueError, match="out of range"):
        slider.sweep(pipe, "a person walks forward", 3, n_frames=40, steps=(2, 2, 2))
    assert slider.main(["--model", str(tmp_path / "m"), "--guidance", "strength=2"]) == 2  # a clear error
    with pytest.raises(SystemExit):   # argparse names the form --cfg-interval wants
        slider.main(["--model", str(tmp_path / "m"), "--cfg-interval", "0:2"])


def test_stretch_distance(tmp_path):
    """One action: its stretch is the whole take, so the plain distance. Two: only the action's
    own share of the tokens, against its re-timed local action, counts: another number."""
    from core.eval import controllability as ctl
    from core.models import save_random_model
    from core.motion.features import joints_to_features
    from core.pipeline import GuidedMotionPipeline

    pipe = GuidedMotionPipeline.from_pretrained(save_random_model(tmp_path / "m", preset="tiny", seed=0), device="cpu")
    r = pipe.generate("a person walks forward, then raises both arms", seed=1, n_frames=60, steps=(2, 2, 2))
    z = ctl.action_latent(pipe, joints_to_features(r.joints))
    a = ctl.stretch_distance(z, *ctl.timed_local_latents(pipe, r.local_actions[:1]), 0)
    assert a == pytest.approx(float(np.linalg.norm(z - ctl.joints_latent(pipe, r.local_actions[0]))), rel=1e-6)
    two = ctl.stretch_distance(z, *ctl.timed_local_latents(pipe, r.local_actions), 0)
    assert np.isfinite(two) and two != pytest.approx(a)
    # a take's own λ place the stretches (stretch_growth): λ <= stretch_from (0.75) as the local actions' lengths,
    # λ_0 = 2 gives action 0 more tokens, so another number
    f = joints_to_features(r.joints)
    _, plain = ctl.take_distances(pipe, [f, f], r.local_actions, 0, [None, [0.75, 0.4]])
    assert plain[0] == pytest.approx(two) and plain[1] == pytest.approx(two)
    _, grown = ctl.take_distances(pipe, [f], r.local_actions, 0, [[2.0, 0.4]])
    assert np.isfinite(grown[0]) and grown[0] != pytest.approx(two)
    with pytest.raises(ValueError, match="2 takes but 1 λ lists"):
        ctl.take_distances(pipe, [f, f], r.local_actions, 0, [None])
