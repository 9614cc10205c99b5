"""DDIM scheduler and sampling loop, local-action guidance."""
import dataclasses
import threading

import pytest
import torch

from core.diffusion.guidance import (LocalActionGuide, build_guides, energy, rho_at, stretch_lengths, timed_references,
                                     window_end)
from core.diffusion.sampler import GenerationCancelled, derive_seed, initial_noise, sample_level
from core.diffusion.scheduler import add_noise, make_scheduler, predict_x0
from core.models.config import DenoiserConfig, GuidanceConfig, SchedulerConfig
from core.models.denoiser import Denoiser

D = 16


@pytest.fixture(scope="module")
def den():
    torch.manual_seed(0)
    cfg = DenoiserConfig(level="action", num_tokens=4, latent_dim=D, prev_tokens=2, prev_latent_dim=D,
                         node_dim=32, width=32, layers=1, heads=2, ff=64, dropout=0.0)
    return Denoiser(cfg).eval()


@pytest.fixture(scope="module")
def conds(den):
    g = torch.Generator().manual_seed(1)
    nodes, kinds = torch.randn(1, 3, 32, generator=g), torch.tensor([[0, 1, 1]])
    prev = torch.randn(1, 2, D, generator=g)
    with torch.no_grad():
        return den.condition(nodes, kinds, prev, torch.tensor([False])), den.condition(nodes, kinds, prev, torch.tensor([True]))


def test_scheduler_settings():
    s = make_scheduler()
    s.set_timesteps(50)
    assert s.timesteps[0] == 981 and s.timesteps[-1] == 1
    assert torch.isclose(s.final_alpha_cumprod, s.alphas_cumprod[0])  # set_alpha_to_one False
    betas = torch.linspace(0.00085 ** 0.5, 0.012 ** 0.5, 1000) ** 2
    assert torch.allclose(s.betas, betas)


def test_ddim_step_matches_closed_form():
    s = make_scheduler(SchedulerConfig())
    s.set_timesteps(50)
    g = torch.Generator().manual_seed(0)
    z, eps = torch.randn(2, 4, D, generator=g), torch.randn(2, 4, D, generator=g)
    for t in (s.timesteps[0], s.timesteps[25], s.timesteps[-1]):
        out = s.step(eps, t, z, eta=0.0).prev_sample
        ab = s.alphas_cumprod[int(t)]
        prev_t = int(t) - 1000 // 50
        ab_prev = s.alphas_cumprod[prev_t] if prev_t >= 0 else s.alphas_cumprod[0]
        x0 = (z - (1 - ab).sqrt() * eps) / ab.sqrt()
        ref = ab_prev.sqrt() * x0 + (1 - ab_prev).sqrt() * eps
        assert torch.allclose(out, ref, atol=1e-5), int(t)
        assert torch.allclose(predict_x0(z, eps, float(ab)), x0, atol=1e-5)


def test_add_noise_inverts_predict_x0():
    s = make_scheduler()
    g = torch.Generator().manual_seed(0)
    z0, n = torch.randn(3, 4, D, generator=g), torch.randn(3, 4, D, generator=g)
    t = torch.tensor([5, 500, 999])
    zt = add_noise(s, z0, n, t)
    for i in range(3):
        assert torch.allclose(predict_x0(zt[i], n[i], float(s.alphas_cumprod[t[i]])), z0[i], atol=1e-4)


def _guide_inputs(seed: int):
    """z_t, eps (1, 4, D), two references (1, 2, 4, D) and a_bar of step 30 of 50."""
    s = make_scheduler()
    s.set_timesteps(50)
    g = torch.Generator().manual_seed(seed)
    z_t, eps = torch.randn(1, 4, D, generator=g), torch.randn(1, 4, D, generator=g)
    refs = torch.randn(1, 2, 4, D, generator=g)
    return z_t, eps, refs, float(s.alphas_cumprod[int(s.timesteps[30])])


@pytest.mark.parametrize("mode", ["x0", "zt"])
def test_guided_step_lowers_energy(mode):
    z_t, eps, refs, ab = _guide_inputs(2)
    w = torch.tensor([[1.0, 0.5]])
    guide = LocalActionGuide(refs, w, GuidanceConfig(rho=0.05, energy=mode, schedule="alpha_bar"))
    # the analytic gradient equals autograd of the weighted energy (noise prediction held fixed)
    zz = z_t.clone().requires_grad_(True)
    target = predict_x0(zz, eps, ab) if mode == "x0" else zz
    (energy(target, refs) * w).sum().backward()
    assert torch.allclose(guide.gradient(z_t, eps, ab), zz.grad, atol=1e-4)
    # a guided step starting from z_t moves the (predicted clean) latent toward the references
    guided = guide.apply(z_t.clone(), z_t, eps, ab, 30, 50)
    e_before = (energy(predict_x0(z_t, eps, ab) if mode == "x0" else z_t, refs) * w).sum()
    e_after = (energy(predict_x0(guided, eps, ab) if mode == "x0" else guided, refs) * w).sum()
    assert e_after < e_before


def test_stretch_lengths():
    """λ <= start keeps each local action's length; past it the length grows as (λ / start) ** growth;
    growth 0 never."""
    assert stretch_lengths([100, 50], [0.3, 1.0], 1.5) == [100.0, 50.0]
    assert stretch_lengths([100, 50], [1.0, 2.0], 1.5) == pytest.approx([100.0, 50 * 2 ** 1.5])
    assert stretch_lengths([100, 50], [4.0, 2.0], 0.0) == [100.0, 50.0]
    assert stretch_lengths([100, 50], [0.75, 1.0], 1.25, 0.75) == pytest.approx([100.0, 50 * (1 / 0.75) ** 1.25])
    with pytest.raises(ValueError, match="start must be > 0"):
        stretch_lengths([100, 50], [1.0, 2.0], 1.5, 0.0)
    with pytest.raises(ValueError, match="2 lengths but 1 weights"):
        stretch_lengths([100, 50], [1.0], 1.5)


def test_take_stretches_give_each_action_a_second():
    """Under timed guidance each of 2-6 actions of a 196-frame take pulls on at least 20 frames
    (1 s), however short its local action and however long a raised λ makes another's; no action
    under 1 s: stretch_lengths bit for bit; more actions than seconds: equal shares."""
    from core.diffusion.guidance import take_stretches

    cfg = GuidanceConfig(stretch_from=0.75, stretch_growth=1.25)
    # the shipped folder's lengths inside a sequence: walk 40, wave 103, kick 114, punch 144, swing 128, bow 86
    own = [40, 103, 114, 144, 128, 86]
    for k in range(2, 7):
        for lambdas in ([0.5] * k, [0.5] * (k - 1) + [4.0], [0.0] + [2.0] * (k - 1)):
            plain = stretch_lengths(own[:k], lambdas, 1.25, 0.75)
            out = take_stretches(own[:k], lambdas, cfg, 196)
            frames = [196 * x / sum(out) for x in out]
            assert min(frames) >= 20 - 1e-9 and sum(out) == pytest.approx(sum(plain)), (k, lambdas, frames)
            if min(196 * x / sum(plain) for x in plain) >= 20:
                assert out == plain
    assert take_stretches([40, 103, 86], [0.5, 0.5, 0.67], cfg, 196) == [40.0, 103.0, 86.0]
    assert take_stretches([40, 103, 86], [0.5, 0.5, 0.67], cfg) == [40.0, 103.0, 86.0]
    squeezed = take_stretches(own, [0.5] * 6, cfg, 100)        # 6 actions in 5 s: 100 // 6 frames each at least
    assert min(100 * x / sum(squeezed) for x in squeezed) >= 16 - 1e-9
    assert take_stretches([10], [0.5], cfg, 196) == [10.0]       # one action: the whole take anyway
    # build_guides lays the timed guide out by them
    refs = torch.randn(6, 1, 4, D, generator=torch.Generator().manual_seed(1))
    g = build_guides(refs, own, [0.5] * 5 + [4.0], [None] * 6, dataclasses.replace(cfg, specific_rho=0.0),
                     placement="timed", n_frames=196)
    assert g.stretch == take_stretches(own, [0.5] * 5 + [4.0], cfg, 196) and g.stretch != stretch_lengths(
        own, [0.5] * 5 + [4.0], 1.25, 0.75)
    assert torch.equal(g.action.token_weights[0], timed_references(refs, g.stretch)[1])


def test_timed_references_place_each_action_on_its_own_tokens():
    refs = torch.arange(2 * 4, dtype=torch.float32).view(2, 1, 4, 1)      # token q of action k holds 4k + q
    timed, w = timed_references(refs, [100, 100])
    assert torch.equal(w, torch.tensor([[1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.0]]))
    # take token 0 is action 0 at relative time 1/4: between its tokens 0 and 1
    assert timed[0, 0, :2, 0].tolist() == [0.5, 2.5] and timed[1, 0, 2:, 0].tolist() == [4.5, 6.5]
    one, w1 = timed_references(refs[:1], [37])
    assert torch.equal(one, refs[:1]) and torch.equal(w1, torch.ones(1, 4))
    _, w3 = timed_references(torch.randn(3, 2, 4, D), [50, 100, 30])
    assert torch.allclose(w3.sum(0), torch.ones(4)) and (w3 >= 0).all()     # every token shared out whole
    with pytest.raises(ValueError, match="2 references but 3 lengths"):
        timed_references(refs, [1, 2, 3])


@pytest.mark.parametrize("mode", ["x0", "zt"])
def test_token_weights_confine_the_pull(mode):
    z_t, eps, refs, ab = _guide_inputs(3)
    w, tw = torch.tensor([[1.0, 0.5]]), torch.tensor([[[1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]])
    guide = LocalActionGuide(refs, w, GuidanceConfig(rho=0.05, energy=mode), tw)
    zz = z_t.clone().requires_grad_(True)
    target = predict_x0(zz, eps, ab) if mode == "x0" else zz
    ((target[:, None] - refs).pow(2).sum(-1) * tw * w[..., None]).sum().backward()
    grad = guide.gradient(z_t, eps, ab)
    assert torch.allclose(grad, zz.grad, atol=1e-4)
    assert torch.equal(grad[:, 2], torch.zeros_like(grad[:, 2]))           # token 2: no action's
    with pytest.raises(ValueError, match="token_weights must be"):
        LocalActionGuide(refs, w, GuidanceConfig(), torch.ones(1, 2, 3))


def test_rho_schedule_and_window():
    cfg = GuidanceConfig(rho=0.1, schedule="alpha_bar", start=0.2, end=0.6)
    assert rho_at(cfg, 0, 50, 0.5) == 0.0 and rho_at(cfg, 30, 50, 0.5) == 0.0
    assert rho_at(cfg, 10, 50, 0.5) == pytest.approx(0.05)
    assert rho_at(cfg, 5, 25, 0.5) == pytest.approx(0.1)  # fewer steps, larger steps: same total pull
    assert rho_at(GuidanceConfig(rho=0.1, schedule="sqrt_alpha_bar"), 0, 50, 0.25) == pytest.approx(0.05)
    assert rho_at(GuidanceConfig(rho=0.1, schedule="constant"), 49, 50, 0.25) == pytest.approx(0.1)


def test_lambda_sets_how_long_each_reference_pulls():
    """lambda_window L: reference k pulls during the first min(1, |λ_k| / L) of the guided window."""
    z_t, eps, refs, ab = _guide_inputs(4)
    z_prev = z_t * 0.9
    cfg, whole = GuidanceConfig(rho=0.05, lambda_window=2.0), GuidanceConfig(rho=0.05, lambda_window=0)
    lam = torch.tensor([[1.0, 2.0]])
    guide = LocalActionGuide(refs, lam, cfg)
    assert window_end(cfg, lam).tolist() == [[0.5, 1.0]] and window_end(whole, lam).tolist() == [[1.0, 1.0]]
    step = lambda g, i: g.apply(z_prev, z_t, eps, ab, i, 50)  # noqa: E731
    # inside both windows: the fixed window's step bit for bit; past λ 1's half: only λ 2 pulls
    assert torch.equal(step(guide, 10), step(LocalActionGuide(refs, lam, whole), 10))
    assert torch.equal(step(guide, 30), step(LocalActionGuide(refs, torch.tensor([[0.0, 2.0]]), whole), 30))
    assert not torch.equal(step(guide, 49), z_prev)                    # λ = L: every step
    assert torch.equal(step(LocalActionGuide(refs, torch.tensor([[1.0, 0.4]]), cfg), 25), z_prev)  # both ended
    assert torch.equal(step(LocalActionGuide(refs, torch.tensor([[4.0, 4.0]]), cfg), 49),
                       step(LocalActionGuide(refs, torch.tensor([[4.0, 4.0]]), whole), 49))  # past L: all
    # an action's weight shared among its variants: the window follows the action's λ
    shared = torch.tensor([[0.5, 0.5]])
    assert torch.equal(step(LocalActionGuide(refs, shared, cfg), 20), z_prev)           # λ read as 0.5
    assert not torch.equal(step(LocalActionGuide(refs, shared, cfg, lambdas=lam[:, :1].expand(1, 2)), 20), z_prev)
    # inside a narrower guided window [0.2, 0.6): λ 1 pulls over [0.2, 0.4)
    narrow = GuidanceConfig(rho=0.05, start=0.2, end=0.6, lambda_window=2.0)
    one = LocalActionGuide(refs[:, :1], torch.ones(1, 1), narrow)
    assert not torch.equal(step(one, 15), z_prev) and torch.equal(step(one, 20), z_prev)
    with pytest.raises(ValueError, match="lambdas must be"):
        LocalActionGuide(refs, lam, cfg, lambdas=torch.ones(1, 3))
    for bad in (-1.0, float("inf"), float("nan")):
        for key in ("lambda_window", "one_action_window"):
            with pytest.raises(ValueError, match="lambda_window and one_action_window must be finite"):
                GuidanceConfig(**{key: bad})


def _sample(den, conds, guide=None, steps=10, seed=7, **kw):
    z_T = initial_noise([seed], (4, D), "cpu")
    return sample_level(den, conds[0], conds[1], z_T, scheduler=make_scheduler(), steps=steps, guide=guide, **kw)


def test_zero_weight_is_exactly_unguided(den, conds):
    refs = torch.randn(1, 3, 4, D, generator=torch.Generator().manual_seed(5))
    base = _sample(den, conds)
    zero = _sample(den, conds, LocalActionGuide(refs, torch.zeros(1, 3), GuidanceConfig(rho=0.5)))
    assert torch.equal(base, zero)
    guided = _sample(den, conds, LocalActionGuide(refs, torch.ones(1, 3), GuidanceConfig(rho=0.5)))
    assert not torch.equal(base, guided)


def test_guidance_pulls_result_to_reference(den, conds):
    ref = torch.randn(1, 1, 4, D, generator=torch.Generator().manual_seed(9))
    base = _sample(den, conds, steps=20)
    d0 = energy(base, ref).item()
    dists = [energy(_sample(den, conds, LocalActionGuide(ref, torch.ones(1, 1), GuidanceConfig(rho=r)), steps=20), ref).item()
             for r in (0.02, 0.1)]
    assert dists[0] < d0 and dists[1] < dists[0]


def test_same_seed_same_sample_and_batch_independent_noise(den, conds):
    assert torch.equal(_sample(den, conds, seed=3), _sample(den, conds, seed=3))
    assert not torch.equal(_sample(den, conds, seed=3), _sample(den, conds, seed=4))
    a = initial_noise([1, 2], (4, D), "cpu")
    assert torch.equal(a[1], initial_noise([2], (4, D), "cpu")[0])
    assert derive_seed(0, 1) == derive_seed(0, 1) != derive_seed(0, 2)


def test_callback_counts_and_cancel(den, conds):
    calls = []
    _sample(den, conds, steps=7, level="action", callback=lambda *a: calls.append(a))
    assert calls == [("action", i, 7) for i in range(1, 8)]
    n = []

    def cancel_after_three():
        return len(n) >= 3

    with pytest.raises(GenerationCancelled, match="action level, step 3/7"):
        _sample(den, conds, steps=7, level="action", callback=lambda *a: n.append(a), cancel=cancel_after_three)
    ev = threading.Event()
    ev.set()
    with pytest.raises(GenerationCancelled):
        _sample(den, conds, steps=7, cancel=ev)
    with pytest.raises(ValueError, match="steps must be"):
        _sample(den, conds, steps=0)


def test_guide_shape_errors():
    with pytest.raises(ValueError, match="refs must be"):
        LocalActionGuide(torch.zeros(1, 4, D), torch.zeros(1, 2), GuidanceConfig())


def test_placement_is_checked_and_the_eval_can_override_it():
    from core.eval.cli_args import guidance_override as _guidance

    with pytest.raises(ValueError, match="placement must be 'timed' or 'whole'"):
        GuidanceConfig(placement="everywhere")
    g = _guidance(GuidanceConfig(), "placement=timed, rho=0.005")
    assert g.placement == "timed" and g.rho == 0.005 and g.energy == GuidanceConfig().energy
    with pytest.raises(ValueError, match="KEY one of"):
        _guidance(GuidanceConfig(), "strength=2")
    assert _guidance(GuidanceConfig(), "specific_turns=true").specific_turns is True
    assert _guidance(GuidanceConfig(specific_turns=True), "specific_turns=False").specific_turns is False
    with pytest.raises(ValueError, match="specific_turns=true or specific_turns=false"):
        _guidance(GuidanceConfig(), "specific_turns=1")


@pytest.mark.parametrize("ptype", ["epsilon", "v_prediction", "sample"])
def test_predict_sample_inverts_the_training_target(ptype):
    from core.diffusion.scheduler import predict_sample, training_target

    s = make_scheduler()
    g = torch.Generator().manual_seed(1)
    z0, n = torch.randn(3, 4, D, generator=g), torch.randn(3, 4, D, generator=g)
    t = torch.tensor([5, 500, 990])
    a = s.alphas_cumprod[t].view(3, 1, 1)
    zt = add_noise(s, z0, n, t)
    assert torch.allclose(predict_sample(training_target(z0, n, a, ptype), zt, a, ptype), z0, atol=1e-3)


def test_prev_pred_feeds_the_level_above_s_estimate():
    """prev_pred: the lower levels read the level above's one-step estimate (no gradient through
    it) in that share of the rows; at 0 no random number is drawn, so old runs replay bit for bit."""
    import dataclasses

    from core.graph import parse_many
    from core.models.config import preset
    from core.models.gat import GraphBatch
    from core.models.guidedmotion import GuidedMotion
    from core.train.losses import diffusion_loss, estimated_latent

    cfg = dataclasses.replace(preset("tiny"), prediction_type="v_prediction", prev_noise=0.2)
    torch.manual_seed(0)
    model = GuidedMotion(cfg)
    graphs = parse_many(["a person walks forward then bows", "someone waves the right hand"])
    g = torch.Generator().manual_seed(0)
    gb = GraphBatch.from_graphs(graphs, [torch.randn(gr.num_nodes, cfg.text_dim, generator=g) for gr in graphs])
    lat = {l: torch.randn(2, cfg.vae(l).num_tokens, cfg.vae(l).latent_dim, generator=g) for l in ("motion", "action", "specific")}
    sched = make_scheduler(cfg.scheduler)
    model.eval()

    def loss(m):
        return diffusion_loss(m, lat, gb, sched, generator=torch.Generator().manual_seed(3))

    base = loss(model)
    other_t = GuidedMotion(dataclasses.replace(cfg, prev_pred_t=0.1))
    other_t.load_state_dict(model.state_dict())
    assert all(torch.equal(base[k], loss(other_t.eval())[k]) for k in base)
    on = GuidedMotion(dataclasses.replace(cfg, prev_pred=1.0))
    on.load_state_dict(model.state_dict())
    got = loss(on.eval())
    assert torch.equal(got["motion"], base["motion"]) and not torch.equal(got["action"], base["action"])
    V, kinds = on.embed_nodes(gb)
    est = estimated_latent(on, "motion", lat, V, kinds, sched, generator=torch.Generator().manual_seed(0))
    assert est.shape == lat["motion"].shape and not est.requires_grad
    # at timestep ~0 the estimate is nearly the truth (a_bar(0) ~ 1): the sign and scale are right
    near = GuidedMotion(dataclasses.replace(cfg, prev_pred_t=1e-4))
    near.load_state_dict(model.state_dict())
    est0 = estimated_latent(near.eval(), "motion", lat, V, kinds, sched, generator=torch.Generator().manual_seed(0))
    assert (est0 - lat["motion"]).abs().mean() < 0.1 * lat["motion"].abs().mean()
    with pytest.raises(ValueError, match="prev_pred must be in"):
        dataclasses.replace(cfg, prev_pred=1.5)


def test_cfg_interval_limits_guidance_to_its_steps(den, conds):
    # [0, 1] is CFG at every step (the default, bit for bit); an empty interval is the condition
    # alone, i.e. scale 1; a partial one lies between and differs from both
    full = _sample(den, conds, cfg_scale=3.0)
    assert torch.equal(full, _sample(den, conds, cfg_scale=3.0, cfg_interval=(0.0, 1.0)))
    none = _sample(den, conds, cfg_scale=3.0, cfg_interval=(0.0, 0.0))
    assert torch.equal(none, _sample(den, conds, cfg_scale=1.0))
    part = _sample(den, conds, cfg_scale=3.0, cfg_interval=(0.0, 0.5))
    assert not torch.equal(part, full) and not torch.equal(part, none)


def test_build_guides_policy():
    """core.diffusion.guidance.build_guides: generate's guidance policy on plain tensors."""
    from core.diffusion.guidance import Guides, build_guides, reference_lambdas, wants_specific_guide

    g = torch.Generator().manual_seed(5)
    refs, refs_s = torch.randn(2, 3, 4, D, generator=g), torch.randn(2, 3, 8, D, generator=g)
    cfg = GuidanceConfig(rho=0.05, specific_rho=0.01, stretch_from=0.75, stretch_growth=1.25)
    # every λ 0: no guide at all (the take is the unguided one)
    assert build_guides(refs, [40, 60], [0.0, 0.0], [None, None], cfg, placement="timed") == Guides()
    # the mean of the variants shares the λ; a picked variant takes all of it
    assert torch.equal(reference_lambdas(torch.tensor([0.6, 2.0]), [None, 1], 3),
                       torch.tensor([[0.2, 0.2, 0.2], [0.0, 2.0, 0.0]]))
    whole = build_guides(refs, [40, 60], [0.6, 2.0], [None, 1], cfg, placement="whole")
    assert whole.specific is None and whole.stretch is None and whole.action.token_weights is None
    assert whole.action.refs.shape == (1, 6, 4, D)
    assert torch.equal(whole.action.weights, torch.tensor([[0.2, 0.2, 0.2, 0.0, 2.0, 0.0]]))
    assert torch.equal(whole.action.lambdas, torch.tensor([[0.6] * 3 + [2.0] * 3]))
    # timed: each action on its own stretch, lengthened past stretch_from; the specific level pulled too
    assert wants_specific_guide(cfg, "timed", [0.6, 2.0]) and not wants_specific_guide(cfg, "whole", [0.6, 2.0])
    assert not wants_specific_guide(cfg, "timed", [2.0]) and not wants_specific_guide(cfg, "timed", [0.0, 0.0])
    with pytest.raises(ValueError, match="refs_specific"):
        build_guides(refs, [40, 60], [0.6, 2.0], [None, 1], cfg, placement="timed")
    timed = build_guides(refs, [40, 60], [0.6, 2.0], [None, 1], cfg, placement="timed", refs_specific=refs_s)
    assert timed.stretch == stretch_lengths([40, 60], [0.6, 2.0], 1.25, 0.75) and timed.stretch[0] == 40.0
    assert timed.action.token_weights.shape == (1, 6, 4) and timed.specific.cfg.rho == 0.01
    assert torch.equal(timed.specific.weights, timed.action.weights) and timed.specific.refs.shape == (1, 6, 8, D)
    # a turn's specific pull is off unless specific_turns; a clip's when there is no VAE_s encoder
    turned = build_guides(refs, [40, 60], [0.6, 2.0], [None, 1], cfg, placement="timed", refs_specific=refs_s,
                          turns=[1], clips=[0], clip_specific=False)
    assert float(turned.specific.weights.abs().sum()) == 0.0 and torch.equal(turned.action.weights, timed.action.weights)
    kept = build_guides(refs, [40, 60], [0.6, 2.0], [None, 1], GuidanceConfig(specific_rho=0.01, specific_turns=True),
                        placement="timed", refs_specific=refs_s, turns=[1])
    assert float(kept.specific.weights[0, 4]) == 2.0
    # one action: its one_action_window sets how long it pulls; timed is the whole take
    one = build_guides(refs[:1], [40], [0.5], [None], GuidanceConfig(one_action_window=1.0), placement="timed")
    assert one.action.cfg.lambda_window == 1.0 and one.specific is None
    assert torch.equal(one.action.token_weights, torch.ones(1, 3, 4))
