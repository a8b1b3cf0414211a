"""The DiT head, DDPM schedule and DDIM sampler on synthetic tensors (no scenes needed)."""

import math

import pytest
import torch

from laviplan.models.diffusion import (
    DDPMSchedule,
    DiffusionPlanner,
    ddim_step,
    dummy_condition,
    gaussian_log_prob,
)
from laviplan.models.diffusion_config import DiTConfig

TINY = dict(d_model=32, n_layers=1, n_heads=4, raster_size=32, encoder_channels=[8, 16], num_train_timesteps=100)


def tiny_model(seed=0, **kw) -> DiffusionPlanner:
    torch.manual_seed(seed)
    m = DiffusionPlanner(DiTConfig(**{**TINY, **kw}))
    # adaLN-Zero starts as the identity with a zero output; perturb so that eps depends on input.
    with torch.no_grad():
        for p in m.parameters():
            if p.abs().sum() == 0:
                p.normal_(0, 0.05)
    return m


def test_config_checks_heads_and_raster():
    with pytest.raises(ValueError, match="n_heads"):
        DiTConfig(d_model=30, n_heads=4)
    with pytest.raises(ValueError, match="raster_size"):
        DiTConfig(raster_size=36, encoder_channels=[8, 8, 8])


def test_schedule_timesteps_and_alphas():
    s = DDPMSchedule(DiTConfig(num_train_timesteps=1000))
    assert s.ddim_timesteps(10) == [999, 899, 799, 699, 599, 499, 399, 299, 199, 99]
    assert s.ddim_timesteps(1) == [999]
    ab = s.alphas_cumprod
    assert ab[0] > 0.99 and ab[-1] < 1e-3 and bool((ab[1:] < ab[:-1]).all())
    with pytest.raises(ValueError, match="num_steps"):
        s.ddim_timesteps(0)
    assert s.ddim_timesteps(10, spacing="leading") == [900, 800, 700, 600, 500, 400, 300, 200, 100, 0]
    assert s.ddim_timesteps(4, start=0.9) == [899, 674, 449, 224]
    with pytest.raises(ValueError, match="spacing"):
        s.ddim_timesteps(4, spacing="linspace")


def test_the_first_step_of_the_default_grid_is_not_clamped():
    """At t = 999 the cosine schedule's alpha_bar is 2e-9: x0 = (x - sqrt(1 - ab) eps) / sqrt(ab)
    exceeds the clip for any eps error above 2e-4, so that step's x0 is the clamp, not a
    prediction. The default grid starts at t = 899, where alpha_bar is 0.024."""
    from laviplan.models.diffusion_config import SamplerConfig

    s = DDPMSchedule(DiTConfig(num_train_timesteps=1000))
    assert s.alpha_bar(999) < 1e-8 and s.alpha_bar(899) > 0.02
    sampler = SamplerConfig()
    assert s.ddim_timesteps(sampler.num_steps, sampler.start, sampler.spacing)[0] == 899


@pytest.mark.parametrize("steps", [1, 5, 10])
def test_sampler_shapes(steps):
    m = tiny_model()
    cond = dummy_condition(3, m.config)
    det = m.sample(cond, num_steps=steps, eta=0.0, generator=torch.Generator().manual_seed(0))
    assert det.trajectory.shape == (3, 8, 3) and det.chain.shape == (3, steps + 1, 8, 3)
    assert det.log_probs is None and len(det.timesteps) == steps
    sto = m.sample(cond, num_steps=steps, eta=1.0, generator=torch.Generator().manual_seed(0))
    assert sto.log_probs.shape == (3, steps) and torch.isfinite(sto.log_probs).all()
    # the trajectory is the unnormalised last chain state
    assert torch.allclose(sto.trajectory, m.traj_norm.unnormalize(sto.chain[:, -1]))


def test_one_step_log_prob_matches_hand_computation():
    m = tiny_model()
    cond = dummy_condition(2, m.config)
    out = m.sample(cond, num_steps=4, eta=0.7, generator=torch.Generator().manual_seed(1))
    # Step 0 by hand: t = 99 -> t_prev = 74.
    t, t_prev = out.timesteps[0], out.timesteps[1]
    ab_t = float(m.schedule.alphas_cumprod[t])
    ab_p = float(m.schedule.alphas_cumprod[t_prev])
    x_t, x_prev = out.chain[:, 0], out.chain[:, 1]
    with torch.no_grad():
        ctx, cvec = m.encode(cond)
        eps = m.denoise(x_t, torch.full((2,), t), ctx, cvec)
    x0 = ((x_t - math.sqrt(1 - ab_t) * eps) / math.sqrt(ab_t)).clamp(-4, 4)
    eps = (x_t - math.sqrt(ab_t) * x0) / math.sqrt(1 - ab_t)
    sigma = 0.7 * math.sqrt((1 - ab_p) / (1 - ab_t) * (1 - ab_t / ab_p))
    mean = math.sqrt(ab_p) * x0 + math.sqrt(1 - ab_p - sigma**2) * eps
    sigma_lp = max(sigma, 0.1)
    by_hand = (-((x_prev - mean) ** 2) / (2 * sigma_lp**2) - math.log(sigma_lp) - 0.5 * math.log(2 * math.pi)).sum((1, 2))
    assert torch.allclose(out.log_probs[:, 0], by_hand, atol=1e-4)
    # and the batched recomputation used by RL agrees with the sampler for every step
    lp, _, _ = m.chain_log_probs(cond, out.chain, out.timesteps, 0.7)
    assert torch.allclose(lp, out.log_probs, atol=1e-3)


def test_gaussian_log_prob_literal():
    x = torch.tensor([[[1.0, 0.0, 0.0]]])
    # N(1; 0, 2^2) + 2 x N(0; 0, 2^2) = 3 * (-log 2 - 0.5 log 2pi) - 1/8
    want = 3 * (-math.log(2) - 0.5 * math.log(2 * math.pi)) - 0.125
    assert float(gaussian_log_prob(x, torch.zeros_like(x), 2.0)) == pytest.approx(want)


def test_ddim_eta0_is_deterministic_and_inverts_clean_noise():
    # With the true eps, one DDIM step to t_prev = -1 returns x0 exactly.
    x0 = torch.randn(4, 8, 3)
    eps = torch.randn(4, 8, 3)
    ab = 0.3
    x_t = math.sqrt(ab) * x0 + math.sqrt(1 - ab) * eps
    mean, sigma, x0_hat = ddim_step(x_t, eps, ab, 1.0, eta=0.0, clip_sample=None)
    assert sigma == 0.0 and torch.allclose(mean, x0, atol=1e-5) and torch.allclose(x0_hat, x0, atol=1e-5)


def test_advice_changes_the_sample():
    m = tiny_model()
    cond = dummy_condition(2, m.config)
    a = m.sample(cond, eta=0.0, generator=torch.Generator().manual_seed(0)).trajectory
    cond["advice"] = (cond["advice"] + 5) % m.config.num_actions
    b = m.sample(cond, eta=0.0, generator=torch.Generator().manual_seed(0)).trajectory
    assert not torch.allclose(a, b)


def test_save_reload_sample_identical(tmp_path):
    m = tiny_model()
    m.traj_norm.fit(torch.randn(50, 8, 3) * 3 + 5)
    m.ego_norm.fit(torch.randn(50, m.config.ego_dim))
    cond = dummy_condition(3, m.config)
    m.save_pretrained(tmp_path / "head")
    assert {p.name for p in (tmp_path / "head").iterdir()} == {"config.json", "model.safetensors", "README.md"}
    r = DiffusionPlanner.from_pretrained(tmp_path / "head")
    assert torch.equal(r.traj_norm.std, m.traj_norm.std)  # the normaliser travels with the weights
    for eta in (0.0, 1.0):
        a = m.sample(cond, eta=eta, generator=torch.Generator().manual_seed(7)).trajectory
        b = r.sample(cond, eta=eta, generator=torch.Generator().manual_seed(7)).trajectory
        assert torch.equal(a, b)
    c = r.sample(cond, eta=1.0, generator=torch.Generator().manual_seed(8)).trajectory
    assert not torch.equal(a, c)
    m.save_pretrained(tmp_path / "head")  # overwriting an existing folder works
    assert [p.name for p in tmp_path.iterdir()] == ["head"]


def test_from_pretrained_names_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="config.json"):
        DiffusionPlanner.from_pretrained(tmp_path)


def test_condition_errors_name_the_key():
    m = tiny_model()
    cond = dummy_condition(2, m.config)
    del cond["advice"]
    with pytest.raises(KeyError, match="advice"):
        m.encode(cond)
    cond = dummy_condition(2, m.config)
    cond["raster"] = cond["raster"][:, :, :16]
    with pytest.raises(ValueError, match="raster"):
        m.encode(cond)


@pytest.fixture(autouse=True)
def _one_thread():
    """Two cores shared by several jobs: one torch thread is much faster than two here."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def test_stored_log_probs_are_the_density_of_the_sampled_steps():
    """At every step, the last two included: the stored log-prob is the Gaussian log-density of the
    step actually sampled, and the sampled noise (x_{t-1} - mean) / sigma has unit std (the sigma
    that samples is the sigma that scores). The last step is deterministic: log-prob 0, no noise."""
    from laviplan.models.diffusion_config import SamplerConfig

    m = tiny_model(num_train_timesteps=1000)
    n, T, eta = 400, 10, 0.5
    sampler = SamplerConfig(num_steps=T, eta=eta, sigma_min=0.04)
    cond = {k: v.repeat_interleave(n // 4, 0) for k, v in dummy_condition(4, m.config).items()}
    with torch.no_grad():
        out = m.sample(cond, generator=torch.Generator().manual_seed(1), sampler=sampler)
    ts = out.timesteps
    sigmas = m.step_sigmas(ts, eta, sampler)
    ctx, cvec = m.encode(cond)
    for i, t in enumerate(ts):
        ab, ab_prev = m.schedule.alpha_bar(t), m.schedule.alpha_bar(ts[i + 1] if i + 1 < T else -1)
        with torch.no_grad():
            eps = m.denoise(out.chain[:, i], torch.full((n,), t), ctx, cvec)
        mean, ddim_sigma, _ = ddim_step(out.chain[:, i], eps, ab, ab_prev, eta, m.config.clip_sample)
        x = out.chain[:, i + 1]
        if i == T - 1:
            assert ddim_sigma == 0.0 and sigmas[i] == 0.0
            assert torch.allclose(x, mean) and (out.log_probs[:, i] == 0).all()
            continue
        assert sigmas[i] == pytest.approx(max(ddim_sigma, 0.04))
        direct = torch.distributions.Normal(mean, sigmas[i]).log_prob(x).sum(dim=(-1, -2))
        assert torch.allclose(out.log_probs[:, i], direct, atol=1e-4), i
        z = (x - mean) / sigmas[i]
        assert float(z.std()) == pytest.approx(1.0, abs=0.03), (i, float(z.std()))
    # the second-to-last step is the floored one at eta = 0.5 and T = 10 (its DDIM sigma < 0.04)
    assert sigmas[T - 2] == pytest.approx(0.04) or sigmas[T - 2] > 0.04
    # recomputing the log-probs from the chain (what training differentiates) gives the same numbers
    lp, means, sig = m.chain_log_probs(cond, out.chain, ts, eta, sampler)
    assert torch.allclose(lp, out.log_probs, atol=1e-3) and sig.tolist() == pytest.approx(sigmas)
    # the KL of a model with itself is exactly 0, at deterministic steps too
    assert float(DiffusionPlanner.step_kl(means, means, sig).detach().abs().max()) == 0.0


def test_a_stochastic_last_step_samples_and_scores_with_sigma_min():
    """``stochastic_last_step``: the last step (to the clean sample) draws noise with sigma_min, its
    stored log-prob is that Gaussian's density, training recomputes it from the chain, and the KL
    counts it; without the option the same step is the deterministic mean. At eta 0 nothing samples."""
    from laviplan.models.diffusion_config import SamplerConfig

    m = tiny_model(num_train_timesteps=1000)
    n, T = 400, 6
    cond = {k: v.repeat_interleave(n // 4, 0) for k, v in dummy_condition(4, m.config).items()}
    on = SamplerConfig(num_steps=T, eta=1.0, sigma_min=0.05, stochastic_last_step=True)
    off = SamplerConfig(num_steps=T, eta=1.0, sigma_min=0.05)
    ts = m.schedule.ddim_timesteps(T, on.start, on.spacing)
    assert m.step_sigmas(ts, 1.0, on)[-1] == 0.05 and m.step_sigmas(ts, 1.0, off)[-1] == 0.0
    assert m.step_sigmas(ts, 1.0, on)[:-1] == m.step_sigmas(ts, 1.0, off)[:-1]
    assert m.step_sigmas(ts, 0.0, on) == [0.0] * T
    with torch.no_grad():
        out = m.sample(cond, generator=torch.Generator().manual_seed(3), sampler=on)
        ctx, cvec = m.encode(cond)
        eps = m.denoise(out.chain[:, -2], torch.full((n,), ts[-1]), ctx, cvec)
    mean, ddim_sigma, _ = ddim_step(out.chain[:, -2], eps, m.schedule.alpha_bar(ts[-1]), 1.0, 1.0, m.config.clip_sample)
    assert ddim_sigma == 0.0
    z = (out.chain[:, -1] - mean) / 0.05
    assert float(z.std()) == pytest.approx(1.0, abs=0.03)
    direct = torch.distributions.Normal(mean, 0.05).log_prob(out.chain[:, -1]).sum(dim=(-1, -2))
    assert torch.allclose(out.log_probs[:, -1], direct, atol=1e-3)
    with torch.no_grad():
        lp, means, sig = m.chain_log_probs(cond, out.chain, ts, 1.0, on)
    assert torch.allclose(lp, out.log_probs, atol=1e-3) and float(sig[-1]) == pytest.approx(0.05)
    shifted = means.clone()
    shifted[:, -1] += 0.05  # a last-step mean one sigma away in every element: KL 0.5 per element
    kl = DiffusionPlanner.step_kl(shifted, means, sig)
    assert float(kl[:, -1].mean()) == pytest.approx(0.5 * m.config.horizon * m.config.pose_dim, rel=1e-4)
    with pytest.raises(ValueError, match="sigma_min > 0"):
        SamplerConfig(eta=1.0, sigma_min=0.0, stochastic_last_step=True)


def test_truncated_noise_has_the_truncated_density():
    from laviplan.models.diffusion_config import SamplerConfig

    m = tiny_model()
    sampler = SamplerConfig(num_steps=4, eta=1.0, noise_clip=0.5)
    cond = dummy_condition(64, m.config)
    out = m.sample(cond, generator=torch.Generator().manual_seed(0), sampler=sampler)
    lp, _, sig = m.chain_log_probs(cond, out.chain, out.timesteps, 1.0, sampler)
    assert torch.isfinite(out.log_probs).all() and torch.allclose(lp, out.log_probs, atol=1e-3)
    # density of a truncated normal integrates to 1: it exceeds the plain normal's by -log(mass)
    plain = m.chain_log_probs(cond, out.chain, out.timesteps, 1.0, SamplerConfig(num_steps=4, eta=1.0))[0]
    gap = (lp - plain)[:, 0]
    assert torch.allclose(gap, torch.full_like(gap, -24 * math.log(math.erf(0.5 / math.sqrt(2)))), atol=1e-3)


def test_old_sampler_keys_still_load():
    from laviplan.models.diffusion_config import SamplerConfig

    old = SamplerConfig.model_validate({"num_steps": 10, "eta": 0.5, "sigma_min_sample": 0.04, "sigma_min_logp": 0.1,
                                        "noise_clip": 3.0})
    assert old.sigma_min == 0.04 and old.noise_clip is None
