"""Pretraining and GRPO loops of the diffusion head on synthetic tensors (no scenes needed)."""

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from laviplan.config import ConfigError, MetricsLogger
from laviplan.models.diffusion import DiffusionPlanner
from laviplan.models.diffusion_inputs import EXPERT_ADVICE, SceneTensors
from laviplan.train.diffusion import (
    component_advantages,
    diffusion_grpo,
    epsilon_mse_pretrain,
    group_advantages,
    read_bc_weight_replay,
    read_lr_replay,
)
from laviplan.train.diffusion_config import DiffusionPretrainConfig, DiffusionRFTConfig

sys.path.insert(0, str(Path(__file__).parent))
from prior_defaults import DRFT, PRETRAIN, merged  # noqa: E402

TINY_MODEL = dict(d_model=32, n_layers=1, n_heads=4, raster_size=32, encoder_channels=[8, 16], num_train_timesteps=100)


@pytest.fixture(autouse=True)
def _one_thread():
    """Two cores shared by several jobs: one torch thread is much faster than two here."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def synthetic_tensors(n: int, seed: int = 0) -> SceneTensors:
    """Trajectories whose lateral end offset follows the 'advice' index (0, 1, 2 -> right, straight, left)."""
    g = torch.Generator().manual_seed(seed)
    t = torch.arange(1, 9) * 0.5
    speed = 5 + 5 * torch.rand(n, generator=g)
    advice = torch.randint(0, 3, (n,), generator=g)
    lat = (advice.float() - 1)[:, None] * 0.25 * t**2
    x = speed[:, None] * t
    traj = torch.stack([x, lat, torch.atan2(0.5 * (advice.float() - 1)[:, None] * t, speed[:, None])], -1)
    return SceneTensors(
        raster=(torch.rand(n, 3, 32, 32, generator=g) * 255).to(torch.uint8),
        ego=torch.stack([speed, torch.zeros(n), torch.zeros(n), torch.zeros(n), torch.full((n,), 10.0)], 1),
        command=torch.full((n,), 1),
        advice=advice,
        trajectory=traj,
        tokens=[f"s{i}" for i in range(n)],
        actions=[None] * n,
    )


def pretrain_cfg(tmp_path, name="run", **train):
    return DiffusionPretrainConfig.model_validate(
        merged(PRETRAIN, {"name": name, "seed": 0, "output_dir": str(tmp_path / name), "data": {"scenes": "unused"},
         "model": TINY_MODEL,
         "train": {"steps": 60, "batch_size": 32, "lr": 3e-3, "warmup_steps": 5, "log_every": 10,
                   "eval_every": 60, "save_every": 60, **train}})
    )


def test_pretraining_lowers_the_loss(tmp_path):
    data, val = synthetic_tensors(128, seed=0), synthetic_tensors(64, seed=1)
    cfg = pretrain_cfg(tmp_path, steps=0 + 60)
    from laviplan.train.diffusion import eval_eps_mse

    torch.manual_seed(0)
    fresh = DiffusionPlanner(cfg.model)
    fresh.traj_norm.fit(data.trajectory)
    fresh.ego_norm.fit(data.ego)
    before = eval_eps_mse(fresh, val, seed=0)
    res = epsilon_mse_pretrain(cfg, data, val, tmp_path / "run")
    rows = MetricsLogger.read(tmp_path / "run" / "metrics.jsonl")
    losses = [r["train/loss"] for r in rows if "train/loss" in r]
    assert res["eval/loss"] < 0.8 * before, (before, res["eval/loss"])
    assert losses[-1] < losses[0]
    assert (tmp_path / "run" / "model" / "model.safetensors").is_file()
    # the saved normaliser is the data's
    head = DiffusionPlanner.from_pretrained(tmp_path / "run" / "model")
    assert torch.allclose(head.traj_norm.mean, data.trajectory.mean(0))


def _digest(folder):
    return hashlib.sha256((folder / "model.safetensors").read_bytes()).hexdigest()


def test_resume_equals_straight_run(tmp_path):
    data = synthetic_tensors(64)
    straight = pretrain_cfg(tmp_path, "straight", steps=4, save_every=2, log_every=1)
    epsilon_mse_pretrain(straight, data, None, tmp_path / "straight")
    first = pretrain_cfg(tmp_path, "resumed", steps=2, save_every=2, log_every=1)
    epsilon_mse_pretrain(first, data, None, tmp_path / "resumed")
    again = first.model_copy(update={"resume": True, "train": first.train.model_copy(update={"steps": 4})})
    epsilon_mse_pretrain(again, data, None, tmp_path / "resumed")
    a = DiffusionPlanner.from_pretrained(tmp_path / "straight" / "model").state_dict()
    b = DiffusionPlanner.from_pretrained(tmp_path / "resumed" / "model").state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    ckpts = sorted(p.name for p in (tmp_path / "resumed" / "checkpoints").iterdir())
    assert ckpts == ["checkpoint-2", "checkpoint-4"]


def test_group_advantages():
    adv = group_advantages(np.array([[1.0, 2.0, 3.0], [5.0, 5.0, 5.0]]), eps=0.0)
    assert np.allclose(adv[0], [-1.224744871, 0.0, 1.224744871]) and adv[1].tolist() == [0.0, 0.0, 0.0]


def test_component_advantages_normalise_each_term_within_its_group():
    # group 0: align [1, 0, 0, 1] (mean 0.5, std 0.5 -> +-1); pdms [0.2, 0.4, 0.6, 0.8]
    # (mean 0.5, std sqrt(0.05) = 0.2236 -> -1.342, -0.447, 0.447, 1.342); group 1: align constant (adds 0)
    comps = {"align": np.array([[1.0, 0.0, 0.0, 1.0], [1.0, 1.0, 1.0, 1.0]]),
             "pdms": np.array([[0.2, 0.4, 0.6, 0.8], [0.5, 0.5, 0.5, 0.9]]),
             "nonfinite": np.zeros((2, 4))}
    adv = component_advantages(comps, {"align": 1.0, "safe": 5.0, "pdms": 2.0}, eps=0.0)
    z = 1 / np.sqrt(0.05)
    assert np.allclose(adv[0], [1 - 2 * 0.3 * z, -1 - 2 * 0.1 * z, -1 + 2 * 0.1 * z, 1 + 2 * 0.3 * z])
    # group 1 pdms [0.5, 0.5, 0.5, 0.9]: mean 0.6, std 0.1732 -> x2
    assert np.allclose(adv[1], 2 * (np.array([-0.1, -0.1, -0.1, 0.3]) / np.sqrt(0.03)))
    # the weighted total's advantage differs: align's variance would dominate it
    total = comps["align"] + 2 * comps["pdms"]
    assert not np.allclose(group_advantages(total, eps=0.0)[0], adv[0])
    with pytest.raises(ValueError, match="weighted reward component"):
        component_advantages(comps, {"align": 0.0}, eps=0.0)
    from laviplan.train.diffusion import SceneRewarder
    from laviplan.train.diffusion_config import RewardWeights

    weights = SceneRewarder([], [], RewardWeights(align=1.0, safe=5.0, smooth=0.2, pdms=2.0)).component_weights()
    assert weights == {"align": 1.0, "safe": 5.0, "smooth": 0.2, "pdms": 2.0}


@pytest.mark.parametrize("loss, advantages", [("ppo", "total"), ("reinforce", "total"), ("ppo", "per_component")])
def test_rft_changes_policy_not_reference(tmp_path, loss, advantages):
    data = synthetic_tensors(64)
    epsilon_mse_pretrain(pretrain_cfg(tmp_path, "pre", steps=30), data, None, tmp_path / "pre")
    ref_dir = tmp_path / "pre" / "model"
    ref_hash = _digest(ref_dir)

    def reward_fn(idx, traj):  # prefer ending 1 m to the left; spreads within a group
        r = -np.abs(traj[..., -1, 1] - 1.0)
        return r, {"lateral": r}

    cfg = DiffusionRFTConfig.model_validate(
        merged(DRFT, {"name": "rft", "output_dir": str(tmp_path / "rft"), "data": {"scenes": "unused"}, "init_from": str(ref_dir),
         "sampler": {"num_steps": 4, "eta": 1.0},
         "train": {"steps": 3, "scenes_per_step": 4, "group_size": 4, "loss": loss,
                   "ppo_epochs": 2 if loss == "ppo" else 1, "lr": 1e-3, "warmup_steps": 0,
                   "log_every": 1, "save_every": 3, "bc_batch_size": 8, "advantages": advantages}})
    )
    res = diffusion_grpo(cfg, data, reward_fn, tmp_path / "rft", val=data, val_reward_fn=reward_fn)
    logged = MetricsLogger.read(tmp_path / "rft" / "metrics.jsonl")
    check = [r for r in logged if any(k.startswith("train/reward_check/") for k in r)]
    assert len(check) == 1 and check[0]["step"] == 1  # the first step's reward check, once
    assert check[0]["train/reward_check/lateral/none_share"] == 0.0
    assert check[0]["train/reward_check/lateral/group_std"] > 0
    rows = [r for r in logged if "train/loss" in r]
    assert len(rows) == 3 and all(abs(r["train/pg_loss"]) > 0 for r in rows)
    assert all(r["train/reward_std_in_group"] > 0 for r in rows)
    assert rows[-1]["train/kl"] > 0  # the policy moved away from the reference
    assert _digest(ref_dir) == ref_hash  # the reference on disk is untouched
    pol = DiffusionPlanner.from_pretrained(res["model_dir"]).state_dict()
    ref = DiffusionPlanner.from_pretrained(ref_dir).state_dict()
    changed = [k for k in pol if not torch.equal(pol[k], ref[k])]
    assert changed and not any("norm.mean" in k or "norm.std" in k for k in changed)
    saved = DiffusionPlanner.from_pretrained(res["model_dir"]).config.sampler
    assert saved.eta == 0.0 and saved.num_steps == 4
    assert "eval/reward" in res and "eval_initial/reward" in res


def test_control_arm_trains_by_bc_alone_with_the_same_updates(tmp_path):
    """policy_gradient=false: the equal-budget control moves by BC only (no chains, no rewards)."""
    data = synthetic_tensors(64)
    epsilon_mse_pretrain(pretrain_cfg(tmp_path, "pre", steps=10), data, None, tmp_path / "pre")
    ref_dir = tmp_path / "pre" / "model"
    calls = []

    def reward_fn(idx, traj):
        calls.extend(idx)
        return np.zeros(traj.shape[:2]), {}

    cfg = DiffusionRFTConfig.model_validate(
        merged(DRFT, {"name": "same", "output_dir": str(tmp_path / "same"), "data": {"scenes": "unused"}, "init_from": str(ref_dir),
         "sampler": {"num_steps": 4, "eta": 1.0},
         "train": {"steps": 3, "scenes_per_step": 4, "group_size": 4, "ppo_epochs": 2, "lr": 1e-3, "warmup_steps": 0,
                   "log_every": 1, "save_every": 3, "bc_batch_size": 8, "policy_gradient": False,
                   "track_scenes": 0}}))
    diffusion_grpo(cfg, data, reward_fn, tmp_path / "same")
    assert not calls  # no chains were sampled, so nothing was rewarded
    rows = [r for r in MetricsLogger.read(tmp_path / "same" / "metrics.jsonl") if "train/loss" in r]
    assert len(rows) == 3 and all(r["train/pg_loss"] == 0.0 and r["train/kl"] == 0.0 and r["train/bc"] > 0 for r in rows)
    assert all(r["train/loss"] == pytest.approx(cfg.train.bc_coef * r["train/bc"]) for r in rows)
    pol = DiffusionPlanner.from_pretrained(tmp_path / "same" / "model").state_dict()
    ref = DiffusionPlanner.from_pretrained(ref_dir).state_dict()
    assert any(not torch.equal(pol[k], ref[k]) for k in pol)
    with pytest.raises(ValueError, match="bc_coef must be > 0"):
        DiffusionRFTConfig.model_validate({**cfg.model_dump(), "train": {**cfg.train.model_dump(), "bc_coef": 0.0}})


def test_the_control_draws_the_grpo_arms_bc_noise_and_follows_its_lr(tmp_path, monkeypatch):
    """The BC-only control and the GRPO arm, one seed: every BC batch (scenes, timesteps, noise)
    of every step and epoch is identical, and the control, replaying the arm's lr.json, takes the
    arm's per-step lr, which the trust region lowered."""
    data = synthetic_tensors(64)
    epsilon_mse_pretrain(pretrain_cfg(tmp_path, "pre", steps=10), data, None, tmp_path / "pre")
    ref_dir = tmp_path / "pre" / "model"
    drawn: dict[str, list] = {"rft": [], "same": []}
    arm = {"name": "rft"}
    original = SceneTensors.batch

    def spy(self, idx, device):
        out = original(self, idx, device)
        if len(idx) == 8:  # the BC batch (the chains' scenes are 4)
            drawn[arm["name"]].append(list(map(int, idx)))
        return out

    noise_seen: dict[str, list] = {"rft": [], "same": []}
    original_noise = DiffusionPlanner.training_noise

    def noise_spy(self, n, generator):
        t_, eps = original_noise(self, n, generator)
        noise_seen[arm["name"]].append((t_.clone(), eps.clone()))
        return t_, eps

    monkeypatch.setattr(SceneTensors, "batch", spy)
    monkeypatch.setattr(DiffusionPlanner, "training_noise", noise_spy)
    diffusion_grpo(rft_cfg(tmp_path, ref_dir, "rft", lr=1e-3, kl_target=1e-9, track_scenes=0, ppo_epochs=2), data,
                   lateral_reward, tmp_path / "rft")
    arm["name"] = "same"
    same = rft_cfg(tmp_path, ref_dir, "same", lr=1e-3, kl_target=1e-9, track_scenes=0, ppo_epochs=2,
                   policy_gradient=False, lr_replay=str(tmp_path / "rft"))
    diffusion_grpo(same, data, lateral_reward, tmp_path / "same")
    assert len(drawn["rft"]) == 8 and drawn["rft"] == drawn["same"]  # 4 steps x 2 epochs
    assert len(noise_seen["rft"]) == 8
    assert all(torch.equal(a[0], b[0]) and torch.equal(a[1], b[1]) for a, b in zip(noise_seen["rft"], noise_seen["same"]))
    lr = {name: [r["train/lr"] for r in MetricsLogger.read(tmp_path / name / "metrics.jsonl") if "train/lr" in r]
          for name in ("rft", "same")}
    assert lr["rft"] == pytest.approx([1e-3 / 1.5**k for k in range(4)]) and lr["same"] == lr["rft"]
    assert json.loads((tmp_path / "rft" / "lr.json").read_text())["lr"] == pytest.approx(lr["rft"])
    with pytest.raises(ConfigError, match="train.lr_replay: .* holds 4 finite positive lrs, train.steps needs 9"):
        read_lr_replay(tmp_path / "rft", 9)
    (tmp_path / "bad.json").write_text('{"lr": [0.001, ')
    with pytest.raises(ConfigError, match="bad.json is not an lr file"):
        read_lr_replay(tmp_path / "bad.json", 1)


def test_weighted_bc_by_hand_and_the_control_replays_the_per_scene_weights(tmp_path, monkeypatch):
    """bc_weight_beaten: the epsilon-MSE with per-sample weights [1, 0.1] is (m0 + 0.1 m1) / 2 of
    the two samples' own MSEs m0, m1. In a GRPO run with truncated advantages each BC batch is the
    step's own 4 scenes, twice each (bc_batch_size 8), weighted 1 where no chain beat the scene's log
    and 0.1 where one did; the control arm (no policy gradient, lr_replay) trains on the same scenes,
    timesteps, noise and weights, read from the arm's lr.json. A checkpointed resume keeps them."""
    data = synthetic_tensors(64)
    epsilon_mse_pretrain(pretrain_cfg(tmp_path, "pre", steps=10), data, None, tmp_path / "pre")
    ref_dir = tmp_path / "pre" / "model"
    head = DiffusionPlanner.from_pretrained(ref_dir)
    batch = data.batch([0, 1])
    batch["t"], batch["noise"] = head.training_noise(2, torch.Generator().manual_seed(0))
    with torch.no_grad():
        own = [float(head({k: v[i:i + 1] for k, v in batch.items()})[0]) for i in range(2)]
        weighted = float(head({**batch, "weight": torch.tensor([1.0, 0.1])})[0])
        assert weighted == pytest.approx((own[0] + 0.1 * own[1]) / 2, rel=1e-5)
        assert float(head(batch)[0]) == pytest.approx(sum(own) / 2, rel=1e-5)

    class Left:  # ends 1 m left: 1 else 0; the log scores 0.5, so a chain that ends left beats it
        def __call__(self, idx, traj):
            return lateral_reward(idx, traj)

        def log_rewards(self, idx):
            return np.full(len(idx), 0.5), {"left": np.full(len(idx), 0.5)}

    seen: dict[str, list] = {"rft": [], "same": []}
    arm = {"name": "rft"}
    original = DiffusionPlanner.forward

    def spy(self, batch, *a, **k):
        if k.get("chain") is None and "weight" in batch:
            seen[arm["name"]].append((batch["t"].clone(), batch["noise"].clone(), batch["weight"].clone(),
                                      batch["trajectory"].clone()))
        return original(self, batch, *a, **k)

    monkeypatch.setattr(DiffusionPlanner, "forward", spy)
    opts = dict(lr=1e-3, track_scenes=0, ppo_epochs=2, advantages="truncated", bc_weight_beaten=0.1, steps=6,
                save_every=3)
    res = diffusion_grpo(rft_cfg(tmp_path, ref_dir, "rft", **opts), data, Left(), tmp_path / "rft")
    logged = json.loads((tmp_path / "rft" / "lr.json").read_text())["bc_weights"]
    assert len(logged) == 6 and all(len(w) == 4 and set(w) <= {1.0, 0.1} for w in logged)
    assert {v for w in logged for v in w} == {1.0, 0.1}  # some scenes beaten, some not
    assert res["train/bc_weight"] == pytest.approx(float(np.mean(logged[-1])))
    seen["rft"] = seen["rft"][1:]  # the first step's gradient-balance check measures BC once more
    assert len(seen["rft"]) == 12 and all(w.shape == (8,) for _, _, w, _ in seen["rft"])
    for (_, _, w, _), want in zip(seen["rft"][::2], logged):
        assert w.tolist() == pytest.approx(np.repeat(want, 2).tolist())
    arm["name"] = "same"
    same = rft_cfg(tmp_path, ref_dir, "same", **{**opts, "policy_gradient": False, "lr_replay": str(tmp_path / "rft")})
    diffusion_grpo(same, data, Left(), tmp_path / "same")
    assert len(seen["same"]) == 12
    assert all(all(torch.equal(x, y) for x, y in zip(a, b)) for a, b in zip(seen["rft"], seen["same"]))
    # a resumed GRPO run (from its step-3 checkpoint) writes the same weights
    import shutil

    shutil.rmtree(tmp_path / "rft" / "model")
    (tmp_path / "rft" / "lr.json").unlink()
    assert (tmp_path / "rft" / "checkpoints" / "checkpoint-6").is_dir()
    for ck in sorted((tmp_path / "rft" / "checkpoints").glob("checkpoint-6*")):
        shutil.rmtree(ck)
    diffusion_grpo(rft_cfg(tmp_path, ref_dir, "rft", **opts).model_copy(update={"resume": True}), data, Left(),
                   tmp_path / "rft")
    assert json.loads((tmp_path / "rft" / "lr.json").read_text())["bc_weights"] == logged
    with pytest.raises(ConfigError, match="holds no per-scene BC weights"):
        read_bc_weight_replay(tmp_path / "pre" / "model" / "config.json", 1, 4)
    with pytest.raises(ConfigError, match="holds 6 steps of BC weights; train.steps needs 9 steps of 4"):
        read_bc_weight_replay(tmp_path / "rft", 9, 4)
    for bad, msg in (({"advantages": "total"}, "needs advantages: truncated"),
                     ({"policy_gradient": False}, "replays the GRPO arm's per-scene weights"),
                     ({"bc_coef": 0.0}, "bc_coef must be > 0")):
        with pytest.raises(ValueError, match=msg):
            rft_cfg(tmp_path, ref_dir, "x", **{**opts, **bad})


def test_truncated_advantages_and_the_kept_chains_by_hand():
    """Group [1, 0, 2] (mean 1, std sqrt(2/3)) against a log of 1.5: only the third sample is above
    its group's mean and the log (advantage 1 / sqrt(2/3) = 1.2247); the second collided (-1). A
    constant group carries nothing. REINFORCE on one step with logp [0.5, 0.2, 0.3, 0.4] and
    advantages [1, -1, 0, 0]: per-chain losses [-0.5, 0.2, 0, 0]; over the first two chains kept
    the loss is -0.15, over all four -0.075."""
    from types import SimpleNamespace

    from laviplan.train.diffusion.grpo import _policy_terms, truncated_advantages, varying_groups

    r = np.array([[1.0, 0.0, 2.0], [3.0, 3.0, 3.0]])
    a = truncated_advantages(r, np.array([1.5, 0.0]), np.array([[False, True, False], [False] * 3]), eps=0.0)
    assert a.ravel().tolist() == pytest.approx([0.0, -1.0, 1 / np.sqrt(2 / 3), 0.0, 0.0, 0.0])
    assert varying_groups(r).tolist() == [True, False]
    t = SimpleNamespace(loss="reinforce", clip_range=0.2)
    logp = torch.tensor([[0.5], [0.2], [0.3], [0.4]])
    adv = torch.tensor([1.0, -1.0, 0.0, 0.0])
    means, sig, w = torch.zeros(4, 1, 2, 3), torch.ones(1), torch.ones(1)
    kept, _, _ = _policy_terms(t, logp, logp.detach(), adv, means, means, sig, w, torch.tensor([1.0, 1.0, 0.0, 0.0]))
    every, _, _ = _policy_terms(t, logp, logp.detach(), adv, means, means, sig, w)
    assert float(kept) == pytest.approx(-0.15) and float(every) == pytest.approx(-0.075)
    with pytest.raises(ConfigError, match="'truncated' needs a reward that scores each scene's logged trajectory"):
        data = synthetic_tensors(16)
        diffusion_grpo(rft_cfg(Path("/nonexistent"), Path("/nonexistent"), advantages="truncated"), data,
                       lateral_reward, Path("/nonexistent/run"))


def test_a_diverged_trajectory_scores_the_floor_and_never_raises():
    from laviplan.data.scenes import Scene
    from laviplan.data.synth.bev import generate_scenes
    from laviplan.models.diffusion_inputs import scene_advice
    from laviplan.train.diffusion import SceneRewarder
    from laviplan.train.diffusion_config import RewardWeights

    dicts, _ = generate_scenes(2, seed=5)
    scenes = [Scene.model_validate(d) for d in dicts]
    rew = SceneRewarder(scenes, [scene_advice(s) for s in scenes], RewardWeights(pdms=1.0))
    good = scenes[0].expert_array
    nan, inf = good.copy(), good.copy()
    nan[3, 0], inf[5, 1] = np.nan, np.inf
    total, comps = rew([0], np.stack([good, nan, inf])[None])
    total, comps = total[0], {k: v[0] for k, v in comps.items()}
    assert np.isfinite(total).all() and comps["nonfinite"].tolist() == [0.0, 1.0, 1.0]
    floor = 1.0 * 0.0 + 5.0 * -1.0 + 0.2 * -10.0 + 1.0 * 0.0
    assert total[1] == total[2] == pytest.approx(floor) and total[0] > floor
    # The log (a human-like driver, not the metric's optimum) scores its own PDMS, below the reference's 1.
    from laviplan.metrics.pdms import score_scene

    assert comps["pdms"][0] == pytest.approx(score_scene(scenes[0], [good])["pdms"][0]) and comps["align"][0] == 1.0
    # A soft alignment logs the 0/1 match beside it, outside the total.
    soft = SceneRewarder(scenes, [scene_advice(s) for s in scenes], RewardWeights(align_softness=0.25, pdms=0.0))
    total_soft, comps_soft = soft([0], np.stack([good, nan, inf])[None])
    assert comps_soft["align_match"][0].tolist() == [1.0, 0.0, 0.0]
    # truncated advantages compare every sample with the scene's log: the same reward of its expert
    log_total, log_comps = rew.log_rewards([1, 0])
    assert log_total.shape == (2,) and log_total[1] == pytest.approx(total[0])
    assert log_comps["pdms"][1] == pytest.approx(comps["pdms"][0])
    assert 0.5 < comps_soft["align"][0, 0] < 1.0 and comps_soft["align"][0, 1] == 0.0
    assert "align_match" not in comps and "align_match" not in soft.component_weights()


def test_early_stopping_keeps_the_best_val_step_and_a_resumed_stopped_run_stays_stopped(tmp_path):
    from laviplan.train.diffusion import checkpoint_state, eval_eps_mse, latest_checkpoint

    data, val = synthetic_tensors(64, seed=0), synthetic_tensors(16, seed=1)
    # a 50 % gain per evaluation cannot last: the run stops at its plateau, long before 400 steps
    cfg = pretrain_cfg(tmp_path, "es", steps=400, eval_every=5, patience=2, min_improvement=0.5, save_every=1000)
    res = epsilon_mse_pretrain(cfg, data, val, tmp_path / "es")
    rows = [r for r in MetricsLogger.read(tmp_path / "es" / "metrics.jsonl") if "eval/loss" in r]
    assert res["plateau"] and res["stopped_step"] < 400 and res["stopped_step"] == rows[-1]["step"]
    assert [r["step"] for r in rows[-2:]] == [res["stopped_step"] - 5, res["stopped_step"]]
    best = min(rows, key=lambda r: r["eval/loss"])
    assert res["best_step"] <= best["step"] and res["best_val_loss"] == pytest.approx(
        next(r["eval/loss"] for r in rows if r["step"] == res["best_step"]))
    head = DiffusionPlanner.from_pretrained(tmp_path / "es" / "model")
    assert eval_eps_mse(head, val, seed=0, repeats=4) == pytest.approx(res["best_val_loss"], rel=1e-5)
    state = checkpoint_state(latest_checkpoint(tmp_path / "es"))
    assert state["step"] == res["stopped_step"] and state["bad_evals"] == 2
    again = epsilon_mse_pretrain(cfg.model_copy(update={"resume": True}), data, val, tmp_path / "es")
    assert again["stopped_step"] == res["stopped_step"] and again["plateau"]
    with pytest.raises(ValueError, match="needs data.val_split"):
        DiffusionPretrainConfig.model_validate({**cfg.model_dump(), "data": {"scenes": "x", "val_split": None}})


def test_plateau_schedule_halves_the_lr_at_each_plateau_and_stops_after_the_last_decay(tmp_path):
    from laviplan.train.diffusion import checkpoint_state, latest_checkpoint

    data, val = synthetic_tensors(64, seed=0), synthetic_tensors(16, seed=1)
    # a 50 % gain per evaluation cannot last: each plateau comes within a few evaluations
    common = dict(steps=400, lr=3e-3, eval_every=5, patience=2, min_improvement=0.5, save_every=1000, log_every=1)
    cfg = pretrain_cfg(tmp_path, "pl", lr_schedule="plateau", lr_decay=0.5, max_decays=2, **common)
    res = epsilon_mse_pretrain(cfg, data, val, tmp_path / "pl")
    rows = MetricsLogger.read(tmp_path / "pl" / "metrics.jsonl")
    lrs = [r["train/lr"] for r in rows if r["step"] > 5]  # after the 5 warm-up steps
    # constant between plateaus, 3e-3 -> 1.5e-3 -> 7.5e-4, and never anything else
    assert sorted(set(np.round(lrs, 9)), reverse=True) == pytest.approx([3e-3, 1.5e-3, 7.5e-4])
    assert lrs == sorted(lrs, reverse=True)
    assert res["plateau"] and res["lr_decays"] == 2 and res["lr_schedule"] == "plateau"
    assert res["stopped_step"] < 400
    # each decay came at an evaluation step, after `patience` evaluations without a gain
    drops = [r["step"] for prev, r in zip(rows, rows[1:]) if r["step"] > 6 and r["train/lr"] < prev["train/lr"]]
    assert len(drops) == 2 and all((d - 1) % 5 == 0 for d in drops), drops
    # the cosine run of the same budget stops at its first plateau, with fewer steps
    cos = epsilon_mse_pretrain(pretrain_cfg(tmp_path, "cos", **common), data, val, tmp_path / "cos")
    assert cos["lr_decays"] == 0 and cos["stopped_step"] < res["stopped_step"]
    # the decay count is in the checkpoint: a resumed stopped run stays stopped with it
    assert checkpoint_state(latest_checkpoint(tmp_path / "pl"))["lr_decays"] == 2
    again = epsilon_mse_pretrain(cfg.model_copy(update={"resume": True}), data, val, tmp_path / "pl")
    assert again["stopped_step"] == res["stopped_step"] and again["lr_decays"] == 2
    with pytest.raises(ValueError, match="needs train.patience"):
        pretrain_cfg(tmp_path, "bad", lr_schedule="plateau")


def lateral_reward(idx, traj):
    """Ends 1 m to the left: 1, else 0 (a thresholded reward, as alignment is)."""
    r = (traj[..., -1, 1] > 1.0).astype(float)
    return r, {"left": r}


def rft_cfg(tmp_path, ref_dir, name="rft", **train):
    return DiffusionRFTConfig.model_validate(
        merged(DRFT, {"name": name, "output_dir": str(tmp_path / name), "data": {"scenes": "unused"}, "init_from": str(ref_dir),
         "sampler": {"num_steps": 4, "eta": 1.0},
         "train": {"steps": 4, "scenes_per_step": 4, "group_size": 4, "warmup_steps": 0, "log_every": 1,
                   "save_every": 100, "bc_batch_size": 8, "track_every": 2, "track_scenes": 6, "track_chains": 3,
                   **train}}))


def test_tracking_scores_fixed_scenes_with_fixed_noise_and_the_ratio_starts_at_one(tmp_path):
    data = synthetic_tensors(64)
    epsilon_mse_pretrain(pretrain_cfg(tmp_path, "pre", steps=30), data, None, tmp_path / "pre")
    ref_dir = tmp_path / "pre" / "model"
    res = diffusion_grpo(rft_cfg(tmp_path, ref_dir, steps=5), data, lateral_reward, tmp_path / "rft")
    tracked = MetricsLogger.read(tmp_path / "rft" / "track.jsonl")
    assert [r["step"] for r in tracked] == [0, 2, 4, 5]  # step 0, every 2 steps and the last
    assert all(len(r["track/left"]) == 6 and len(r["track_eta0/left"]) == 6 for r in tracked)
    logged = {r["step"]: r for r in MetricsLogger.read(tmp_path / "rft" / "metrics.jsonl")}
    lo, hi = logged[0]["track/reward/ci95"]
    assert lo <= logged[0]["track/reward"] <= hi and "track/eps_mse/t89" in logged[0]
    # the first step's update ran on the chains just sampled: the ratio was 1 (float error only)
    assert logged[1]["train/ratio_dev_first_epoch"] < 1e-4
    assert logged[1]["train/grad_norm/pg"] > 0 and "train/grad_share/bc" in logged[1]
    # the run's diagnosis keeps each term's norm (not its share, which overwrote it once); the share follows
    from laviplan.pipeline.planner import _arm_trend

    norms = _arm_trend(tmp_path / "rft")["grad_norms_first_step"]
    assert norms["bc"] == logged[1]["train/grad_norm/bc"] and norms["pg"] == logged[1]["train/grad_norm/pg"]
    assert norms["bc"] / norms["pg"] == pytest.approx(logged[1]["train/grad_share/bc"])
    # the same scenes and noise every time: a second run of the reference scores exactly the same
    again = diffusion_grpo(rft_cfg(tmp_path, ref_dir, "again", steps=1), data, lateral_reward, tmp_path / "again")
    assert again["track_initial/reward"] == res["track_initial/reward"]
    assert MetricsLogger.read(tmp_path / "again" / "track.jsonl")[0] == tracked[0] | {"step": 0}
    trend = res["track/slope"], res["track/slope_ci95"]
    assert trend[1][0] <= trend[0] <= trend[1][1]


def test_the_trust_region_lowers_the_lr_when_an_update_moves_the_policy_too_far(tmp_path):
    data = synthetic_tensors(64)
    epsilon_mse_pretrain(pretrain_cfg(tmp_path, "pre", steps=30), data, None, tmp_path / "pre")
    ref_dir = tmp_path / "pre" / "model"
    runs = {}
    for name, target in (("tight", 1e-9), ("off", None)):
        diffusion_grpo(rft_cfg(tmp_path, ref_dir, name, lr=1e-3, kl_target=target, track_scenes=0), data,
                       lateral_reward, tmp_path / name)
        runs[name] = [r for r in MetricsLogger.read(tmp_path / name / "metrics.jsonl") if "train/lr" in r]
    assert [r["train/lr"] for r in runs["off"]] == pytest.approx([1e-3] * 4)
    assert [r["train/lr"] for r in runs["tight"]] == pytest.approx([1e-3 / 1.5**k for k in range(4)])
    assert all(r["train/kl_update"] > 0 for r in runs["tight"])


@pytest.mark.parametrize("advantages, drop_constant", [("total", False), ("per_component", False),
                                                      ("truncated", False), ("total", True)])
def test_policy_gradient_alone_raises_a_reward_it_can_learn(tmp_path, advantages, drop_constant):
    """With the default step (lr and trust region) and no BC or KL term, GRPO raises the tracked
    reward for ending 1 m left of the expert: fixed training scenes, fixed noise, the slope's
    interval above 0. per_component: the same goal as two terms, the distance and a binary "within
    0.5 m", each normalised within its group; truncated: only the samples that beat the log (the
    expert, 1 m off the goal) and sit above their group's mean move; drop_constant: the loss averaged
    over the groups whose rewards vary. (The alignment version on synth-bev scenes is in the slow
    suite.)"""
    data = synthetic_tensors(64)
    epsilon_mse_pretrain(pretrain_cfg(tmp_path, "pre", steps=60), data, None, tmp_path / "pre")
    target = data.trajectory[:, -1, 1].numpy() + 1.0

    class Shifted:
        def __call__(self, idx, traj):
            r = -np.abs(traj[..., -1, 1] - target[np.asarray(idx)][:, None])
            if advantages != "per_component":
                return r, {"shift": r}
            near = (r > -0.5).astype(float)
            return r + near, {"shift": r, "near": near}

        def log_rewards(self, idx):  # the logged (expert) trajectory ends 1 m from the goal
            return np.full(len(idx), -1.0), {"shift": np.full(len(idx), -1.0)}

    cfg = rft_cfg(tmp_path, tmp_path / "pre" / "model", steps=30, scenes_per_step=8, group_size=8, kl_coef=0.0,
                  bc_coef=0.0, track_every=5, track_scenes=16, track_chains=4, warmup_steps=5,
                  advantages=advantages, drop_constant_groups=drop_constant)
    res = diffusion_grpo(cfg, data, Shifted(), tmp_path / "rft")
    if advantages == "truncated":
        assert 0 < res["train/beats_log"] <= 1
    if drop_constant:
        assert res["train/varying_groups"] == 1.0  # a continuous reward: every group varies
    assert res["track/slope_ci95"][0] > 0, res["track/slope_ci95"]
    assert res["track/reward"] > res["track_initial/reward"] + 0.1, (res["track_initial/reward"], res["track/reward"])


@pytest.fixture(scope="module")
def converged_bev_reference(tmp_path_factory):
    """The demo's head pretrained to the plateau of its val loss on 400 synth-bev scenes."""
    from laviplan.data.scenes import Scene
    from laviplan.data.synth.bev import generate_scenes

    root = tmp_path_factory.mktemp("bev_ref")
    scenes = [Scene.model_validate(d) for d in generate_scenes(400, seed=0)[0]]
    train_s, val_s = [s for s in scenes if s.split == "train"], [s for s in scenes if s.split == "val"]
    model = dict(d_model=64, n_layers=2, n_heads=4, raster_size=64, encoder_channels=[16, 32, 64])
    cfg = DiffusionPretrainConfig.model_validate(
        merged(PRETRAIN, {"name": "ref", "seed": 0, "output_dir": str(root / "ref"), "data": {"scenes": "unused"}, "model": model,
         "train": {"steps": 3000, "batch_size": 64, "lr": 2e-3, "warmup_steps": 30, "eval_every": 100,
                   "eval_repeats": 8, "patience": 4, "save_every": 3000}}))
    # Training and validation rows carry their label, the expert's primitive, as advice (as the
    # pretraining CLI's loader does); the default (no advice) would make the reward unobservable.
    train = SceneTensors.from_scenes(train_s, 64, advice=EXPERT_ADVICE)
    res = epsilon_mse_pretrain(cfg, train, SceneTensors.from_scenes(val_s, 64, advice=EXPERT_ADVICE), root / "ref")
    assert res["plateau"]
    return root / "ref" / "model", train_s, train


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_policy_gradient_alone_raises_alignment(converged_bev_reference, tmp_path, seed):
    """The default step (lr 1e-4, KL trust region, eta 1, the last denoising step a policy step)
    with the policy gradient alone (no BC, no KL) on the alignment reward: after 40 steps the
    alignment it optimises, its training sampler's on 128 fixed training scenes x 8 fixed chains, is
    up by at least 0.03, and the alignment sampled as it is evaluated (eta 0, same x_T) has not
    fallen. Measured on the demo's scenes (2026-12-21): training sampler +0.036, +0.062, +0.038
    (0.410 -> 0.446, 0.472, 0.448); eta 0 +0.028, +0.069, +0.084 (0.562 -> 0.590, 0.631, 0.646).
    With the last step deterministic (32 tracked scenes) the eta-0 alignment rose +0.160, +0.148,
    +0.063 while the training sampler's went 0.535 -> 0.484, 0.570, 0.531: the policy gradient does
    not reach the deterministic map from the last noisy state to the output."""
    from laviplan.models.diffusion_inputs import scene_advice
    from laviplan.train.diffusion import SceneRewarder
    from laviplan.train.diffusion_config import RewardWeights

    ref_dir, scenes, train = converged_bev_reference
    cfg = DiffusionRFTConfig.model_validate(
        merged(DRFT, {"name": "pg", "seed": seed, "output_dir": str(tmp_path / "pg"), "data": {"scenes": "unused"},
         "init_from": str(ref_dir), "reward": {"align": 1.0, "safe": 0.0, "smooth": 0.0},
         "train": {"steps": 40, "kl_coef": 0.0, "bc_coef": 0.0, "save_every": 1000, "track_every": 40}}))
    rewarder = SceneRewarder(scenes, [scene_advice(s) for s in scenes], RewardWeights(align=1.0, safe=0.0, smooth=0.0, pdms=0.0))
    res = diffusion_grpo(cfg, train, rewarder, tmp_path / "pg")
    assert res["track/align"] >= res["track_initial/align"] + 0.03, res
    assert res["track_eta0/align"] >= res["track_eta0_initial/align"], res
