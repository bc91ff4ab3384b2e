"""The learner's robust options (heads, actor, KL, return scale, slow value, analytic velocity
reward, laser target), each against what it promises, and the learning test: on a small fixed
problem the actor's imagined return rises and the reward head's error falls."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from conftest import ROBUST, compose_cfg, make_agent
from tensordict import TensorDict

from envs.shore_following import distance_reward as simulator_distance_reward
from envs.shore_following import velocity_reward as simulator_velocity_reward
from physdreamer.agent.heads import SymlogHead, TwoHotHead, make_head, symexp, symlog
from physdreamer.agent.imagination import imagine
from physdreamer.agent.learner import Learner
from physdreamer.agent.losses import KLOptions, PercentileScale, kl_loss
from physdreamer.agent.models import BoundedNormalActor, LaserEncoder, TanhNormalActor
from physdreamer.agent.world_model import distance_reward, velocity_reward


def test_symlog_inverts_and_twohot_encodes_a_target_exactly():
    x = torch.tensor([-500.0, -20.0, -0.3, 0.0, 0.7, 3.5, 117.0])
    torch.testing.assert_close(symexp(symlog(x)), x)
    head = TwoHotHead(4, 1, 8)
    target = x.unsqueeze(-1)
    # the two-hot distribution of a target predicts the target and is the nll's minimiser
    logits = torch.full((len(x), len(head.bins)), -1e9)
    above = torch.bucketize(x, head.bins)
    below = above - 1
    weight = (x - head.bins[below]) / (head.bins[above] - head.bins[below])
    logits[torch.arange(len(x)), below] = torch.log(1 - weight).clamp_min(-1e9)
    logits[torch.arange(len(x)), above] = torch.log(weight).clamp_min(-1e9)
    torch.testing.assert_close(head.predict(logits), target, atol=1e-3, rtol=1e-4)
    assert (head.nll(logits, target) <= head.nll(logits.roll(1, -1), target)).all()
    # zero-initialised output: predicts exactly 0 for any input at first
    assert head.predict(head(torch.randn(5, 4))).abs().max() < 1e-5


def fitted_error(kind: str, x: torch.Tensor, target: torch.Tensor, steps: int, lr: float) -> float:
    """Mean |error| of a head ``kind`` fitted by Adam to ``target`` of ``x`` for ``steps``."""
    torch.manual_seed(0)
    head = make_head(kind, 1, 2, 64)
    optimizer = torch.optim.Adam(head.parameters(), lr=lr)
    for _ in range(steps):
        loss = head.nll(head(x), target).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return (head.predict(head(x)) - target).abs().mean().item()


@pytest.mark.parametrize("kind", ["mse", "symlog", "twohot"])
def test_each_head_fits_a_wide_range_of_targets(kind):
    x = torch.linspace(-1, 1, 64).unsqueeze(-1)
    target = torch.where(x > 0, 3.0 * x, -20.0 * x.square())  # the reward's range: -20 .. 3
    error = fitted_error(kind, x, target, steps=500, lr=1e-2)
    assert error < 0.5, error
    assert isinstance(make_head("symlog", 1, 1, 4), SymlogHead)
    with pytest.raises(ValueError, match="head must be one of"):
        make_head("gaussian", 1, 1, 4)


def test_linear_twohot_resolves_distances_near_the_line_finer_than_symexp_bins():
    """At the 10 m target the symexp bins are 1.7 m apart, the linear ones 0.12 m: with the same
    fit budget the linear head's error on distances of 8-12 m is several times smaller (0.02 m
    against 0.11 m)."""
    for kind, spacing in (("twohot", 1.73), ("twohot_linear", 0.118)):
        bins = make_head(kind, 1, 1, 4).bins
        above = int(torch.bucketize(torch.tensor(10.0), bins))
        assert abs(float(bins[above] - bins[above - 1]) - spacing) < 0.05 * spacing
    x = torch.linspace(-1, 1, 256).unsqueeze(-1)
    target = 10.0 + 2.0 * torch.sin(3.0 * x)  # distances within 2 m of the line
    errors = {k: fitted_error(k, x, target, 300, 3e-3) for k in ("twohot", "twohot_linear")}
    assert errors["twohot_linear"] < 0.1 and errors["twohot_linear"] < errors["twohot"] / 3, errors
    with pytest.raises(ValueError, match="distance_head option"):  # rewards go below 0
        make_agent("dreamer", reward_head="twohot_linear")


def test_bounded_normal_actor_starts_centred_and_keeps_gradients_at_the_bounds():
    torch.manual_seed(0)
    actor = BoundedNormalActor(8, 2, layers=2, units=32)
    feature = torch.randn(4096, 8)
    mean, std = actor(feature)
    assert mean.abs().max() < 0.05 and 0.85 < std.mean() < 0.92
    action, entropy = actor.sample_with_entropy(feature)
    assert action.abs().max() <= 1.0 + 1e-6 and entropy.shape == (4096,)
    saturated = (action.abs() > 0.999).float().mean()
    # the v1 actor at init_std 5 puts most samples at the bounds with no gradient left
    v1 = TanhNormalActor(8, 2, layers=2, units=32, init_std=5.0)
    v1_action = v1.sample(feature)
    assert saturated < 0.4 < (v1_action.abs() > 0.99).float().mean()
    # a sample far outside the bounds is scaled back to them and keeps its gradient
    beyond = actor.sample(torch.zeros(1, 8), torch.full((1, 2), 5.0))
    assert beyond.abs().max().item() == pytest.approx(1.0)
    grads = torch.autograd.grad(beyond.sum(), list(actor.parameters()), allow_unused=True)
    assert sum(float(g.abs().sum()) for g in grads if g is not None) > 0
    torch.testing.assert_close(actor.mode(feature[:3]), mean[:3])  # another batch size: rounding


def test_free_nats_per_step_and_balance_leave_the_prior_trained():
    torch.manual_seed(0)
    shape = (4, 10, 5)
    prior_mean = torch.zeros(shape, requires_grad=True)
    post_mean = torch.zeros(shape, requires_grad=True)
    with torch.no_grad():
        post_mean[:, :2] += 3.0  # two steps far above the floor, the rest at 0 KL
    ones = torch.ones(shape)
    sequence = TensorDict(
        post_mean=post_mean, post_std=ones, prior_mean=prior_mean, prior_std=ones,
        batch_size=shape[:2],
    )
    # the batch mean (4.5 nats) under a 5-nat floor: the v1 clamp gives the prior nothing
    loss, raw = kl_loss(sequence, KLOptions(5.0, "batch_mean"))
    assert raw.item() == pytest.approx(0.2 * 22.5) and loss.item() == 5.0
    loss.backward()
    assert prior_mean.grad.abs().sum() == 0
    prior_mean.grad = post_mean.grad = None
    kl_loss(sequence, KLOptions(5.0, "per_step"))[0].backward()
    assert prior_mean.grad[:, :2].abs().sum() > 0 and prior_mean.grad[:, 2:].abs().sum() == 0
    plain = prior_mean.grad.clone()
    prior_mean.grad = post_mean.grad = None
    kl_loss(sequence, KLOptions(5.0, "per_step", balance=0.8))[0].backward()
    torch.testing.assert_close(prior_mean.grad, 0.8 * plain)
    torch.testing.assert_close(post_mean.grad, -0.2 * plain)
    with pytest.raises(ValueError, match="kl_free_mode"):
        KLOptions(1.0, "mean")


def test_percentile_scale_tracks_the_return_spread_and_never_goes_below_one():
    scale = PercentileScale(rate=0.5)
    returns = torch.linspace(-100, 100, 1001)
    assert scale.update(returns).item() == pytest.approx(180.0)
    assert scale.update(torch.zeros(10)).item() == pytest.approx(90.0)
    assert PercentileScale().update(torch.full((10,), 0.3)).item() == 1.0


def test_analytic_velocity_reward_equals_the_simulator():
    speeds = np.linspace(-1.0, 3.0, 401, dtype=np.float32)
    expected = np.array([simulator_velocity_reward(u, 0.8) for u in speeds])
    got = velocity_reward(torch.from_numpy(speeds).unsqueeze(-1), 0.8).squeeze(-1).numpy()
    np.testing.assert_allclose(got, expected, atol=1e-6)


def test_distance_reward_equals_the_simulator():
    distances = np.linspace(0.0, 20.0, 201, dtype=np.float32)
    expected = np.array([simulator_distance_reward(d, 10.0) for d in distances])
    got = distance_reward(torch.from_numpy(distances), 10.0).numpy()
    np.testing.assert_allclose(got, expected, atol=1e-5)


def test_distance_head_learns_the_distance_and_replaces_the_reward_head(sim_batch):
    torch.manual_seed(0)
    agent = make_agent("physdreamer", "analytic", distance_reward="head",
                       velocity_reward="analytic")
    model = agent.world_model
    feature = torch.randn(5, model.feature_dim)
    x = torch.tensor([[1.0, 0.0, 0.0]]).expand(5, 3)  # u = v*: r_velocity = 1
    expected = distance_reward(model.predict_distance(feature), 10.0) + 1.0
    torch.testing.assert_close(model.predict_reward(feature, x), expected)
    # the distance head reads S_env alone and trains with the environment model
    env_only = feature.clone()
    env_only[:, model.env_feature_dim :] = 0
    torch.testing.assert_close(model.predict_distance(env_only), model.predict_distance(feature))
    distance_params = set(map(id, model.distance_head.parameters()))
    assert distance_params <= set(map(id, model.env_model_parameters()))
    batch = sim_batch(batch=4, length=10)
    learner = Learner(agent, model_lr=3e-3)
    first = learner.update(batch)["loss_model_distance"]
    for _ in range(40):
        last = learner.update(batch)["loss_model_distance"]
    assert last < 0.7 * first, (first, last)
    # nothing of r is left to learn: the reward head fits r_distance, a diagnostic
    torch.testing.assert_close(
        model.reward_target(batch), batch["next", "reward_distance"].reshape(4, 10, 1)
    )


def test_open_loop_env_is_the_prior_driven_by_the_observed_inputs(sim_batch):
    torch.manual_seed(0)
    agent = make_agent("physdreamer", "analytic", distance_reward="head", distance_overshoot=3)
    model = agent.world_model
    batch = sim_batch(batch=2, length=8)
    batch["is_init"][1, 5] = True  # an episode starts inside the slice of row 1
    latents = model.observe(batch)
    torch.manual_seed(1)
    features, valid = model.open_loop_env(latents, 3)
    assert features.shape == (2, 6, 3, model.env_feature_dim) and valid.shape == (2, 6, 3)
    # start k = 2 of row 0, by hand: three prior steps with x_2, x_3, x_4 (the observed
    # inputs) and the same standard-normal draws (one [12, stoch] draw per step, row 2)
    torch.manual_seed(1)
    draws = [torch.randn(12, model.env_rssm.state_dim) for _ in range(3)]
    state, belief = latents["env", "state"][0, 2], latents["env", "belief"][0, 2]
    for k in range(3):
        _, _, state, belief = model.env_rssm.prior_step(
            state, belief, latents["proprio"][0, 2 + k], draws[k][2]
        )
        torch.testing.assert_close(features[0, 2, k], torch.cat([state, belief]))
    # row 1: windows that cross the episode start at k = 5 are invalid from there on
    assert valid[0].all()
    assert valid[1, :2].all() and not valid[1, 2, 2] and valid[1, 2, :2].all()
    assert valid[1, 3].tolist() == [True, False, False]
    assert not valid[1, 4].any() and valid[1, 5].all()
    strided, strided_valid = model.open_loop_env(latents, 3, stride=2)  # starts k = 0, 2, 4
    assert strided.shape[1] == 3 and torch.equal(strided_valid, valid[:, ::2])
    # the overshoot loss trains the transition (not only the head) towards the distance
    losses, _ = agent.losses()[0](batch)
    transition = model.env_rssm.cell.weight_hh
    (grad,) = torch.autograd.grad(losses["loss_model_overshoot"], transition)
    assert grad.abs().sum() > 0


def test_distance_scale_weights_both_distance_losses_and_nothing_else(sim_batch):
    batch = sim_batch(batch=2, length=8)
    losses = {}
    for scale in (1.0, 4.0):
        torch.manual_seed(0)
        agent = make_agent("physdreamer", "analytic", distance_reward="head",
                           distance_overshoot=3, distance_scale=scale)
        torch.manual_seed(1)
        losses[scale], _ = agent.losses()[0](batch)
    for key in ("loss_model_distance", "loss_model_overshoot"):
        torch.testing.assert_close(losses[4.0][key], 4.0 * losses[1.0][key])
    for key in ("loss_model_reco", "loss_model_kl", "loss_model_reward"):
        torch.testing.assert_close(losses[4.0][key], losses[1.0][key])


def test_slow_value_follows_the_value_at_its_rate(sim_batch):
    torch.manual_seed(0)
    agent = make_agent("physdreamer", "analytic", **ROBUST)
    slow_before = [p.clone() for p in agent.slow_value.parameters()]
    Learner(agent).update(sim_batch(batch=2, length=8))
    for before, slow, fast in zip(
        slow_before, agent.slow_value.parameters(), agent.value.parameters(), strict=True
    ):
        torch.testing.assert_close(slow, before + 0.02 * (fast - before))
    assert not any(p.requires_grad for p in agent.slow_value.parameters())


def test_an_update_without_behaviour_trains_the_models_and_leaves_actor_and_value(sim_batch):
    torch.manual_seed(0)
    agent = make_agent("physdreamer", "analytic", **ROBUST)
    learner = Learner(agent)
    before = copy.deepcopy(agent.state_dict())
    metrics = learner.update(sim_batch(batch=2, length=8), behaviour=False)
    changed = {k for k, v in agent.state_dict().items() if not torch.equal(v, before[k])}
    assert any(k.startswith("world_model.") for k in changed)
    assert not any(k.split(".")[0] in ("actor", "value", "slow_value") for k in changed)
    assert "loss_model_reco" in metrics and "loss_actor" not in metrics
    assert learner.num_updates == 1


def test_range_target_sees_distance_where_the_inverse_does_not(sim_batch):
    agent = make_agent("physdreamer", "analytic", laser_target="range")
    v1 = make_agent("physdreamer", "analytic")
    laser = torch.tensor([[9.0, 10.0]])
    range_gap = agent.world_model.laser_target(laser).diff().abs().item()
    inverse_gap = v1.world_model.laser_target(laser).diff().abs().item()
    assert range_gap == pytest.approx(0.05) and inverse_gap < 0.25 * range_gap
    with pytest.raises(ValueError, match="velocity_reward"):
        make_agent("dreamer", velocity_reward="analytic")


def test_both_laser_inputs_add_a_range_channel_to_the_paper_encoder():
    torch.manual_seed(0)
    inverse, both = LaserEncoder(64, 4), LaserEncoder(64, 4, inputs="both", max_range=20.0)
    first = both.net[0]
    with torch.no_grad():  # the same weights on 1/r - 0.5, the range channel switched off
        for name, parameter in inverse.state_dict().items():
            if name != "net.0.weight":
                both.state_dict()[name].copy_(parameter)
        first.weight[:, :1].copy_(inverse.net[0].weight)
        first.weight[:, 1:].zero_()
    laser = torch.rand(3, 64) * 19.0 + 0.5
    torch.testing.assert_close(both(laser), inverse(laser))
    # the range channel alone: the first layer sees r / r_max (beam 2j at output j, stride 2)
    with torch.no_grad():
        first.weight.zero_()
        first.bias.zero_()
        first.weight[:, 1, 0] = 1.0
    seen = []
    first.register_forward_hook(lambda module, args, out: seen.append(out))
    both(laser)
    torch.testing.assert_close(seen[0][:, 0], laser[:, 0 : 2 * seen[0].shape[-1] : 2] / 20.0)
    with pytest.raises(ValueError, match="laser_input"):
        LaserEncoder(64, 4, inputs="range")


def test_the_nearest_return_ends_the_embedding_and_reaches_the_filter():
    angles = torch.linspace(-2.0, 2.0, 64)
    encoder, plain = LaserEncoder(64, 4, angles=angles), LaserEncoder(64, 4)
    assert encoder.out_dim == plain.out_dim + 3
    laser = torch.full((2, 64), 20.0)
    laser[0, 5], laser[1, 40] = 7.0, 3.0  # one narrow return each, as at a peninsula's tip
    expected = torch.tensor([[0.35, angles[5].cos(), angles[5].sin()],
                             [0.15, angles[40].cos(), angles[40].sin()]])
    torch.testing.assert_close(encoder(laser)[:, -3:], expected)
    with pytest.raises(ValueError, match="angles"):
        LaserEncoder(64, 4, angles=angles[:10])
    agent = make_agent("physdreamer", "analytic", laser_nearest=True)
    encoder = agent.world_model.encoder
    assert encoder.nearest
    assert agent.world_model.env_rssm.embed_to_hidden.in_features == encoder.out_dim


@pytest.mark.parametrize("velocity", ["learned", "analytic"])
def test_actor_learns_a_higher_imagined_return_and_reward_error_falls(velocity, sim_batch):
    """A sign error or a broken gradient path (reward -> imagination -> actor) fails this."""
    torch.manual_seed(0)
    agent = make_agent(
        "physdreamer", "analytic", velocity_reward=velocity, horizon=10, **ROBUST
    )
    batch = sim_batch(batch=8, length=20)
    learner = Learner(agent, actor_lr=1e-3, value_lr=1e-3, model_lr=3e-3)
    initial_actor = copy.deepcopy(agent.actor)
    history = [learner.update(batch) for _ in range(80)]
    reward_first = np.mean([m["loss_model_reward"] for m in history[:3]])
    reward_last = np.mean([m["loss_model_reward"] for m in history[-3:]])
    assert reward_last < 0.7 * reward_first, (reward_first, reward_last)

    def imagined_reward(actor: torch.nn.Module) -> float:
        """Mean predicted reward of trajectories imagined by ``actor`` in the trained world
        model, with fixed noise."""
        torch.manual_seed(1)
        with torch.no_grad():
            latents = agent.losses()[0](batch)[1]
            starts = latents[:, 1:].reshape(-1)
            trajectory = imagine(starts, actor, agent.world_model, agent.horizon)
            feature, proprio = trajectory["feature"], trajectory["proprio"]
            return agent.world_model.predict_reward(feature, proprio).mean().item()

    trained, initial = imagined_reward(agent.actor), imagined_reward(initial_actor)
    assert trained > initial + 0.1, (initial, trained)


def test_held_random_prefill_holds_each_action_and_moves_the_boat(tmp_path):
    from physdreamer.runs.replay import reopen_replay
    from physdreamer.runs.train import train

    overrides = ["experiment=smoke", "train.env_steps=1000", "train.prefill_episodes=2",
                 "eval.max_steps=20", "eval.warmup=5", "threads=1", "train.plots=false"]
    speeds = {}
    for hold in (1, 25):
        cfg = compose_cfg(*overrides, f"train.prefill_hold={hold}")
        train(cfg, tmp_path / f"hold_{hold}")
        replay = reopen_replay(tmp_path / f"hold_{hold}" / "replay", cfg.train.replay_capacity,
                               cfg.train.seq_len, cfg.train.batch_size)
        data = replay[: len(replay)]
        assert len(replay) == 1000
        repeated = (data["action"][1:] == data["action"][:-1]).all(-1).float().mean()
        assert repeated > 0.9 if hold == 25 else repeated < 0.01
        speeds[hold] = data["next", "proprio"][:, 0].abs().mean()
    assert speeds[25] > 2 * speeds[1], speeds  # held thrust builds up speed; jitter does not


def test_decode_stride_reconstructs_every_kth_step_from_a_random_phase(sim_batch):
    torch.manual_seed(0)
    agent = make_agent("physdreamer", "analytic", decode_stride=3)
    model, loss = agent.world_model, agent.losses()[0]
    batch = sim_batch(batch=2, length=8)  # 9 latents per row: 3 of them decoded
    phases = set()
    for seed in range(6):
        torch.manual_seed(seed)
        latents = model.observe(batch)
        phase = int(torch.randint(3, ()))  # the draw the loss makes after observe
        phases.add(phase)
        torch.manual_seed(seed)
        losses, _ = loss(batch)
        feature = model.feature(latents)
        # the mean over steps phase, phase + 3, phase + 6 of each sequence
        expected = model.laser_nll(feature[:, phase::3], latents["laser"][:, phase::3]).mean()
        torch.testing.assert_close(losses["loss_model_reco"], expected)
        full = model.laser_nll(feature, latents["laser"]).mean()
        assert not torch.allclose(losses["loss_model_reco"], full)
    assert len(phases) > 1  # the phase changes from update to update
    # the decoder still trains, and the encoder through the posterior
    (decoder, encoder) = torch.autograd.grad(
        losses["loss_model_reco"],
        [model.laser_decoder.net[-1].weight, model.encoder.net[0].weight],
    )
    assert decoder.abs().sum() > 0 and encoder.abs().sum() > 0
    with pytest.raises(ValueError, match="decode_stride"):
        make_agent("physdreamer", "analytic", decode_stride=0).losses()
