"""Keys and shapes of every agent x dynamics slot x robot (losses, update, policy, proprio
prediction), and the acting policy inside TorchRL envs and a ``Collector``."""

from __future__ import annotations

import pytest
import torch
from conftest import AGENTS, ENV_IDS, ROBOTS, SLOTS, make_agent
from torchrl.collectors import Collector
from torchrl.envs import GymEnv, InitTracker, TransformedEnv

from physdreamer.agent import DreamerAgent, PhysDreamerAgent
from physdreamer.agent.learner import Learner

COMBINATIONS = [("physdreamer", s) for s in SLOTS] + [(a, None) for a in AGENTS[1:]]


def make_env(agent, robot: str, **kwargs) -> TransformedEnv:
    import envs  # noqa: F401

    env = TransformedEnv(GymEnv(ENV_IDS[robot], **kwargs), InitTracker())
    env.append_transform(agent.primer())
    env.set_seed(0)
    return env


def collect_episodes(agent, frames: int, episode_steps: int, explore: bool = True):
    """``frames`` steps of the agent's exploring (or, ``explore=False``, deterministic) policy
    in a Heron ``Collector``, episodes of ``episode_steps``."""
    collector = Collector(
        lambda: make_env(agent, "heron", max_episode_steps=episode_steps),
        agent.policy(explore=explore),
        frames_per_batch=frames,
        total_frames=frames,
    )
    data = next(iter(collector))
    collector.shutdown()
    return data


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("kind, slot", COMBINATIONS)
def test_losses_update_and_policy_keys_and_shapes(kind, slot, robot, sim_batch, tmp_path):
    torch.manual_seed(0)
    agent = make_agent(kind, slot, robot, tmp_path)
    batch = sim_batch(robot, batch=2, length=6)
    model_loss, actor_loss, value_loss = agent.losses()
    losses, latents = model_loss(batch)
    assert set(losses.keys()) == {"loss_model_kl", "loss_model_reco", "loss_model_reward", "kl_env"}
    assert latents.batch_size == (2, 7)
    groups = {"env"} | ({"dyn"} if kind == "physdreamer" else set())
    assert groups <= set(latents.keys())
    assert latents["env", "state"].shape == (2, 7, 6) and latents["env", "belief"].shape == (
        2,
        7,
        24,
    )
    if kind == "physdreamer":
        dyn = agent.dynamics
        assert latents["dyn", "state"].shape == (2, 7, dyn.state_dim)
        assert latents["dyn", "belief"].shape == (2, 7, dyn.belief_dim)
    actor_losses, trajectory = actor_loss(latents)
    assert trajectory.batch_size == (12, 4)  # B x T starts, H - 1 lambda-returns
    assert trajectory["lambda_target"].shape == trajectory["discount"].shape == (12, 4, 1)
    assert set(value_loss(trajectory).keys()) == {"loss_value"}

    metrics = Learner(agent, dynamics_train_every=1, dynamics_train_steps=1).update(batch)
    expected = {
        "loss_model_kl",
        "loss_model_reco",
        "loss_model_reward",
        "loss_actor",
        "loss_value",
        "grad_norm_model",
        "grad_norm_actor",
        "grad_norm_value",
        "kl_env",
        "actor_entropy",
        "return_scale",
        "imagined_reward",
        "value_spread",
    }
    if slot == "learned":
        expected |= {"loss_dyn_kl", "loss_dyn_reco", "kl_dyn"}
    assert set(metrics) == expected and all(isinstance(v, float) for v in metrics.values())
    assert all(torch.isfinite(torch.tensor(v)) for v in metrics.values())

    env = make_env(agent, robot)
    rollout = env.rollout(3, agent.policy(explore=True))
    assert rollout["action"].shape == (3, 2) and rollout["action"].abs().max() <= 1.0
    assert rollout["next", "recurrent", "env", "belief"].shape == (3, 24)
    assert rollout["next", "recurrent", "proprio"].shape == (3, 3)
    env.close()

    if kind == "physdreamer":
        predicted, truth = agent.predict_proprio(sim_batch(robot, 2, 12), observed=4, horizon=8)
        assert predicted.shape == truth.shape == (2, 8, 3)
    else:
        with pytest.raises(TypeError, match="no dynamics"):
            agent.predict_proprio(batch)


def test_policy_resets_its_recurrent_state_at_every_episode_start(tmp_path):
    torch.manual_seed(0)
    agent = make_agent("physdreamer", "learned", tmp_path=tmp_path)
    data = collect_episodes(agent, 16, episode_steps=7)
    starts = data["is_init"].squeeze(-1).nonzero().squeeze(-1).tolist()
    assert starts == [0, 7, 14]
    recurrent = data["recurrent"]
    for key in recurrent.keys(True, True):
        assert (recurrent[key][starts] == 0).all(), key
        # inside an episode, step t receives what step t - 1 wrote (a non-zero latent)
        torch.testing.assert_close(recurrent[key][8:14], data["next", "recurrent", key][7:13])
    assert (recurrent["env", "belief"][[1, 8, 15]] != 0).all()
    torch.testing.assert_close(recurrent["action"][8:14], data["action"][7:13])
    torch.testing.assert_close(recurrent["proprio"][8:14], data["proprio"][7:13])


def test_mode_policy_is_deterministic_and_explore_adds_noise(tmp_path):
    torch.manual_seed(0)
    agent = make_agent("physdreamer", "learned", tmp_path=tmp_path)
    env = make_env(agent, "heron")
    td = env.reset()
    mode = agent.policy(explore=False)
    torch.manual_seed(1)  # the posteriors are still sampled (Dreamer), the actor is not
    first = mode(td.clone())["action"]
    torch.manual_seed(1)
    assert first.shape == (2,) and torch.equal(mode(td.clone())["action"], first)
    explore = torch.stack([agent.policy(explore=True)(td.clone())["action"] for _ in range(50)])
    assert explore.std(0).min() > 0.05 and explore.abs().max() <= 1.0
    env.close()


def test_agent_constructors_validate_their_inputs():
    with pytest.raises(TypeError, match="DynamicsModel"):
        PhysDreamerAgent(dynamics=None)
    with pytest.raises(ValueError, match="reward_input"):
        make_agent("physdreamer", "analytic", reward_input="env_and_y")
    with pytest.raises(ValueError, match="embed_dim"):
        DreamerAgent(embed_dim=512, env_deter=8, env_hidden=8, cnn_depth=4)
    agent = make_agent("physdreamer", "analytic", reward_input="env_and_x")
    assert agent.world_model.reward_head.net[0].in_features == 24 + 6 + 3
