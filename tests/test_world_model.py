"""Networks, RSSM filtering, world-model timing and resets, input validation, frozen-slot
checkpoints, and the world model fitting real simulator data."""

from __future__ import annotations

import pytest
import torch
from conftest import SMALL_DYNAMICS, make_agent

from physdreamer.agent.dynamics import LearnedDynamics, load_frozen_dynamics, save_dynamics
from physdreamer.agent.learner import Learner
from physdreamer.agent.models import LaserDecoder, LaserEncoder, TanhNormalActor
from physdreamer.agent.rssm import RSSM, filter_sequence


def test_laser_encoder_and_decoder_have_the_paper_shapes():
    encoder = LaserEncoder(256, depth=32)
    assert [m.out_channels for m in encoder.net if hasattr(m, "out_channels")] == [
        32,
        64,
        96,
        128,
        256,
    ]
    laser = torch.rand(2, 3, 256) * 19.7 + 0.3
    embed = encoder(laser)
    assert embed.shape == (2, 3, 1024) and encoder.out_dim == 1024
    assert LaserDecoder(330, 256, depth=32)(torch.randn(2, 3, 330)).shape == (2, 3, 256)
    # the input is 1/r - 0.5: a zero range is clamped, not an infinity
    assert torch.isfinite(encoder(torch.zeros(1, 256))).all()


def test_actor_init_std_and_bounds():
    actor = TanhNormalActor(10, 2, layers=1, units=16, init_std=5.0)
    torch.nn.init.zeros_(actor.net[-1].weight)
    torch.nn.init.zeros_(actor.net[-1].bias)
    mean, std = actor(torch.randn(7, 10))
    assert torch.allclose(mean, torch.zeros(7, 2)) and torch.allclose(
        std, torch.full((7, 2), 5.0 + 1e-4)
    )
    sample = actor.sample(torch.randn(1000, 10))
    assert sample.abs().max() <= 1.0 and actor.mode(torch.randn(3, 10)).abs().max() < 1.0


def test_rssm_fast_observe_equals_the_generic_filter():
    torch.manual_seed(0)
    rssm = RSSM(embed_dim=7, input_dim=3, stoch=4, deter=9, hidden=5)
    embeds, inputs = torch.randn(2, 6, 7), torch.randn(2, 6, 3)
    keep = torch.ones(2, 6, dtype=torch.bool)
    keep[:, 0] = False
    keep[1, 3] = False
    noise = torch.randn(2, 6, 4)
    fast = rssm.observe(embeds, inputs, keep, noise=noise)

    class Replay(torch.nn.Module):
        """The same RSSM through its public steps, replaying ``noise`` in order."""

        def __init__(self):
            super().__init__()
            self.k = 0

        def initial(self, batch_shape, device=None):
            return rssm.initial(batch_shape, device)

        def prior_step(self, state, belief, inp):
            return rssm.prior_step(state, belief, inp)

        def posterior_step(self, belief, embed):
            self.k += 1
            return rssm.posterior_step(belief, embed, noise=noise[:, self.k - 1])

    slow = filter_sequence(Replay(), embeds, inputs, keep)
    for key, value in slow.items():
        torch.testing.assert_close(fast[key], value, msg=key)
    # the reset at [1, 3] dropped the carried latent *and* the input
    restart = rssm.observe(embeds[1:, 3:4], inputs[1:, 3:4], keep[1:, 3:4], noise=noise[1:, 3:4])
    torch.testing.assert_close(fast["post_mean"][1, 3], restart["post_mean"][0, 0])


@pytest.mark.parametrize("kind", ["physdreamer", "dreamer_proprio"])
def test_an_episode_start_inside_a_slice_restarts_the_filter(kind, sim_batch, tmp_path):
    torch.manual_seed(0)
    agent = make_agent(kind, "learned", tmp_path=tmp_path)
    batch = sim_batch(length=12).clone()
    batch["is_init"][:, 6] = True  # a (synthetic) episode start at t = 6
    latents = agent.world_model.observe(batch)
    fresh = agent.world_model.observe(batch[:, 6:])
    assert latents.shape == (4, 13) and not latents["keep"][:, 6].any()
    # the posterior mean at a reset depends only on the initial latent and o_k (and x_k)
    for group in ("env", "dyn") if kind == "physdreamer" else ("env",):
        torch.testing.assert_close(
            latents[group, "post_mean"][:, 6], fresh[group, "post_mean"][:, 0]
        )
        torch.testing.assert_close(latents[group, "belief"][:, 6], fresh[group, "belief"][:, 0])
    # without the reset, t = 6 carries the past
    batch["is_init"][:, 6] = False
    carried = agent.world_model.observe(batch)
    assert not torch.allclose(carried["env", "belief"][:, 6], fresh["env", "belief"][:, 0])


def test_world_model_timing_uses_previous_proprio_and_action(sim_batch, tmp_path):
    """Prior for k consumes x_{k-1} (env) and a_{k-1} (dyn): changing x_t or a_t leaves every
    latent up to k = t unchanged and changes k = t + 1."""
    agent = make_agent("physdreamer", "learned", tmp_path=tmp_path)
    batch = sim_batch(length=8)
    for key, group in (("proprio", "env"), ("action", "dyn")):
        changed = batch.clone()
        changed[key][:, 3] += 1.0
        torch.manual_seed(1)
        ref = agent.world_model.observe(batch)[group, "belief"]
        torch.manual_seed(1)
        new = agent.world_model.observe(changed)[group, "belief"]
        torch.testing.assert_close(new[:, :4], ref[:, :4])
        assert (new[:, 4] - ref[:, 4]).abs().max() > 1e-4, key
        assert new.shape[1] == 9


@pytest.mark.parametrize("key", ["laser", ("next", "proprio"), "action", ("next", "reward")])
def test_a_non_finite_input_raises_before_any_weight_changes(key, sim_batch, tmp_path):
    agent = make_agent("physdreamer", "learned", tmp_path=tmp_path)
    learner = Learner(agent, dynamics_train_every=1, dynamics_train_steps=1)
    before = {k: v.clone() for k, v in agent.state_dict().items()}
    batch = sim_batch().clone()
    batch[key][1, 2, 0] = float("nan") if key != "action" else float("inf")
    with pytest.raises(ValueError, match=str(key[-1] if isinstance(key, tuple) else key)):
        learner.update(batch)
    assert learner.num_updates == 0
    for k, v in agent.state_dict().items():
        assert torch.equal(v, before[k]), k


def test_world_model_overfits_a_fixed_batch_of_simulator_data(sim_batch, tmp_path):
    torch.manual_seed(0)
    agent = make_agent("physdreamer", "learned", tmp_path=tmp_path)
    batch = sim_batch(batch=4, length=20)
    loss, _, _ = agent.losses()
    optimizer = torch.optim.Adam(agent.world_model.parameters(), lr=6e-4)  # the paper's
    history = []
    for _ in range(200):
        losses, _ = loss(batch)
        total = sum(losses.values())
        optimizer.zero_grad()
        total.backward()
        optimizer.step()
        history.append(total.item())
    first, last = history[0], min(history[-10:])
    assert last <= 0.5 * first, (first, last)


def test_frozen_checkpoint_errors_name_the_problem(tmp_path):
    dynamics = LearnedDynamics(**SMALL_DYNAMICS)
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        load_frozen_dynamics(tmp_path / "missing.pt")
    path = tmp_path / "dyn.pt"
    save_dynamics(dynamics, path, "heron")
    with pytest.raises(ValueError, match="robot 'heron', not 'husky'"):
        load_frozen_dynamics(path, robot="husky")
    with pytest.raises(ValueError, match="steps 1 env steps at a time, the agent 5"):
        load_frozen_dynamics(path, action_repeat=5)
    save_dynamics(dynamics, tmp_path / "repeat5.pt", "heron", action_repeat=5)
    load_frozen_dynamics(tmp_path / "repeat5.pt", action_repeat=5)
    payload = torch.load(path)
    payload["config"]["deter"] = 17
    torch.save(payload, tmp_path / "bad_shape.pt")
    with pytest.raises(ValueError, match="does not match"):
        load_frozen_dynamics(tmp_path / "bad_shape.pt")
    torch.save({"kind": "agent"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="kind='agent'"):
        load_frozen_dynamics(tmp_path / "other.pt")
    frozen = load_frozen_dynamics(path, robot="heron")
    assert not frozen.trainable and not frozen.training
    assert not any(p.requires_grad for p in frozen.parameters())
    for key, value in dynamics.state_dict().items():
        assert torch.equal(frozen.state_dict()[key], value)
