"""The learner: frozen slot untouched and gradient isolation, the learned slot's schedule,
transfer mode, exact checkpoint round trip, dynamics pretraining vs constant velocity, and bf16
autocast against fp32."""

from __future__ import annotations

import pytest
import torch
from conftest import ROBUST, collect, compose_cfg, make_agent, slices

from physdreamer.agent.dynamics import LearnedDynamics, load_frozen_dynamics, save_dynamics
from physdreamer.agent.dynamics.prediction import predict_open_loop
from physdreamer.agent.learner import Learner, pretrain_dynamics
from physdreamer.agent.losses import DynamicsLoss, KLOptions
from physdreamer.agent.precision import bf16_supported, resolve_precision
from physdreamer.agent.world_model import observed_sequence, previous_sequence, reset_mask
from physdreamer.runs.checkpoint import load_checkpoint, save_checkpoint
from physdreamer.runs.pretrain import weight_average
from physdreamer.runs.transfer import ENVIRONMENT_MODEL, copy_environment_model


def snapshot(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def changed(module: torch.nn.Module, before: dict[str, torch.Tensor]) -> bool:
    return any(not torch.equal(v, before[k]) for k, v in module.state_dict().items())


def test_frozen_slot_is_bit_identical_and_passes_gradients_to_the_actor(sim_batch, tmp_path):
    torch.manual_seed(0)
    agent = make_agent("physdreamer", "frozen", tmp_path=tmp_path, init_std=1.0)
    learner = Learner(agent, dynamics_train_every=1, dynamics_train_steps=1)
    dynamics, actor = snapshot(agent.dynamics), snapshot(agent.actor)
    batch = sim_batch(batch=3, length=10)
    for _ in range(20):
        metrics = learner.update(batch)
    assert learner.num_updates == 20 and learner.num_dynamics_updates == 0
    assert learner.optimizers["dynamics"] is None
    assert not changed(agent.dynamics, dynamics) and changed(agent.actor, actor)
    assert all(p.grad is None for p in agent.dynamics.parameters())
    assert metrics["grad_norm_actor"] > 0
    # the actor step: gradients reach the actor and nothing of the world model or the value
    agent.zero_grad(set_to_none=True)
    _, latents = learner.world_model_loss(batch)
    learner.update_actor(latents)
    assert all(p.grad is not None for p in agent.actor.parameters())
    assert sum(float(p.grad.abs().sum()) for p in agent.actor.parameters()) > 0
    others = list(agent.world_model.parameters()) + list(agent.value.parameters())
    assert all(p.grad is None for p in others)
    # ActorLoss alone holds the world model out of its graph (and restores the flags)
    losses, _ = learner.actor_loss(latents)
    losses["loss_actor"].backward()
    assert all(p.grad is None for p in agent.world_model.parameters())
    assert all(p.requires_grad for p in agent.world_model.env_model_parameters())


def test_learned_dynamics_steps_exactly_on_its_schedule(sim_batch, tmp_path):
    torch.manual_seed(0)
    agent = make_agent("physdreamer", "learned", tmp_path=tmp_path)
    learner = Learner(agent, dynamics_train_every=3, dynamics_train_steps=2)
    steps_at: list[int] = []
    learner.optimizers["dynamics"].register_step_post_hook(
        lambda *_: steps_at.append(learner.num_updates)
    )
    batch, drawn = sim_batch(length=10), []

    def dynamics_batches():
        drawn.append(1)
        return batch

    for update in range(1, 8):
        before = snapshot(agent.dynamics)
        metrics = learner.update(batch, dynamics_batches)
        assert changed(agent.dynamics, before) == (update % 3 == 0), update
        assert ("loss_dyn_kl" in metrics) == (update % 3 == 0)
    assert steps_at == [3, 3, 6, 6] and len(drawn) == 4 and learner.num_dynamics_updates == 4


@pytest.mark.parametrize("train_reward", [True, False])
def test_transfer_mode_keeps_the_environment_model(train_reward, sim_batch, tmp_path):
    torch.manual_seed(0)
    agent = make_agent("physdreamer", "frozen", tmp_path=tmp_path)
    learner = Learner(agent, train_env_model=False, train_reward=train_reward)
    model = agent.world_model
    env_parts = [model.encoder, model.env_rssm, model.laser_decoder]
    before = [snapshot(m) for m in env_parts]
    reward, actor, value = snapshot(model.reward_head), snapshot(agent.actor), snapshot(agent.value)
    for _ in range(3):
        learner.update(sim_batch(length=10))
    assert not any(changed(m, b) for m, b in zip(env_parts, before, strict=True))
    assert changed(model.reward_head, reward) == train_reward
    assert changed(agent.actor, actor) and changed(agent.value, value)


@pytest.mark.parametrize("reward_input", ["env_and_dyn", "env_and_x"])
def test_transfer_copies_the_environment_model_and_the_reward_head_only_on_env_and_x(
    reward_input,
):
    """The reward head of ``[S_env, x]`` reads nothing robot-specific, so robot A keeps B's;
    one of ``[S_env, S_dyn]`` is retrained. The target's dynamics, actor and value stay its own."""
    torch.manual_seed(0)
    source = make_agent("physdreamer", "analytic", reward_input=reward_input)
    target = make_agent("physdreamer", "analytic", robot="husky", reward_input=reward_input)
    keep = {name: snapshot(getattr(target, name)) for name in ("dynamics", "actor", "value")}
    reward = snapshot(target.world_model.reward_head)
    kept = copy_environment_model(source, target)
    for name in ENVIRONMENT_MODEL:
        part = getattr(target.world_model, name)
        assert not changed(part, snapshot(getattr(source.world_model, name))), name
    copied = not changed(target.world_model.reward_head, snapshot(source.world_model.reward_head))
    assert copied == kept == (reward_input == "env_and_x")
    assert changed(target.world_model.reward_head, reward) == (reward_input == "env_and_x")
    assert not any(changed(getattr(target, name), keep[name]) for name in keep)


@pytest.mark.parametrize("options", ["v1", "robust"])
def test_checkpoint_round_trip_reproduces_the_next_update(options, sim_batch, tmp_path):
    """Also with the slow value and the return scale's running percentiles (robust options)."""
    kwargs = ROBUST if options == "robust" else {}

    def build(seed: int):
        torch.manual_seed(seed)
        agent = make_agent("physdreamer", "learned", tmp_path=tmp_path, **kwargs)
        return agent, Learner(agent, dynamics_train_every=3, dynamics_train_steps=2)

    batch = sim_batch(length=10)
    agent, learner = build(0)
    for _ in range(2):
        learner.update(batch)
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(
        path, modules={"agent": agent}, optimizers={"learner": learner}, counters={}, meta={}
    )
    expected = learner.update(batch)  # the 3rd update also runs the dynamics schedule

    fresh_agent, fresh_learner = build(1)
    load_checkpoint(
        path,
        modules={"agent": fresh_agent},
        optimizers={"learner": fresh_learner},
        expected_meta={},
    )
    assert (fresh_learner.num_updates, fresh_learner.num_dynamics_updates) == (2, 0)
    assert fresh_learner.update(batch) == expected
    assert fresh_learner.num_dynamics_updates == 2


def test_proprio_std_weighs_the_reconstruction_and_is_kept_by_the_frozen_slot(sim_batch, tmp_path):
    torch.manual_seed(0)
    unit, tight = LearnedDynamics(), LearnedDynamics(proprio_std=0.3)
    tight.load_state_dict(unit.state_dict())
    batch = sim_batch(batch=3, length=10)
    torch.manual_seed(1)
    a = DynamicsLoss(unit)(batch)
    torch.manual_seed(1)
    b = DynamicsLoss(tight)(batch)
    assert a["loss_dyn_reco"].item() > 0
    assert torch.allclose(b["loss_dyn_reco"], a["loss_dyn_reco"] / 0.09, rtol=1e-5)
    assert torch.equal(b["loss_dyn_kl"], a["loss_dyn_kl"])
    save_dynamics(tight, tmp_path / "dynamics.pt", "heron")
    assert load_frozen_dynamics(tmp_path / "dynamics.pt", robot="heron").proprio_std == 0.3
    with pytest.raises(ValueError, match="proprio_std > 0"):
        LearnedDynamics(proprio_std=0.0)


def test_dynamics_overshoot_decodes_x_along_the_open_loop_prior(sim_batch):
    torch.manual_seed(0)
    dynamics = LearnedDynamics()
    batch = sim_batch(batch=2, length=9)
    batch["is_init"][1, 6] = True  # an episode starts inside the slice of row 1
    torch.manual_seed(1)
    plain = DynamicsLoss(dynamics)(batch)
    torch.manual_seed(1)
    losses = DynamicsLoss(dynamics, overshoot=4)(batch)
    for key in plain.keys():
        torch.testing.assert_close(losses[key], plain[key])
    # by hand: windows start at the posterior means k = 0 and 4 (stride 4) of the 10 observed
    # x, roll the prior mean with the replayed actions and decode x_{k+1..k+4}
    torch.manual_seed(1)
    proprio, actions = observed_sequence(batch, "proprio"), previous_sequence(batch, "action")
    keep = reset_mask(batch)
    post = dynamics.observe(proprio, actions, keep)
    total, count = 0.0, 0
    for row in range(2):
        for start in (0, 4):
            state, belief = post["post_mean"][row, start], post["belief"][row, start]
            for k in range(start + 1, start + 5):
                if not keep[row, start + 1 : k + 1].all():
                    break  # row 1: the window from k = 4 ends at the episode start k = 6
                state, _, _, belief = dynamics.prior_step(state, belief, actions[row, k])
                error = dynamics.decode(state, belief) - proprio[row, k]
                total, count = total + 0.5 * float(error.detach().square().sum()), count + 1
    assert count == 4 + 4 + 4 + 1
    assert float(losses["loss_dyn_overshoot"].detach()) == pytest.approx(total / count, rel=1e-5)
    # it trains the transition, not only the decoder
    (grad,) = torch.autograd.grad(losses["loss_dyn_overshoot"], dynamics.rssm.cell.weight_hh)
    assert grad.abs().sum() > 0
    with pytest.raises(ValueError, match="overshoot must be >= 0"):
        DynamicsLoss(dynamics, overshoot=-1)


def open_loop_errors(dynamics: LearnedDynamics, batch) -> tuple[float, float]:
    """MAE of the 45-step open-loop prediction after 5 observed steps, and of constant velocity."""
    predicted, truth = predict_open_loop(dynamics, batch, observed=5, horizon=45)
    constant = batch["proprio"][:, 4:5].expand_as(truth)
    return (predicted - truth).abs().mean().item(), (constant - truth).abs().mean().item()


def pretrained_errors(
    robot: str, env_steps: int, updates: int, free_nats: float
) -> tuple[float, float]:
    """Pretrain a paper-sized learned dynamics on random-action data (slices 64 x 50, lr 5e-4),
    then test it on other episodes."""
    torch.manual_seed(0)
    train, test = collect(robot, env_steps, seed=0), slices(collect(robot, 1500, seed=99), 64, 50)
    draws = iter(range(updates))
    dynamics = LearnedDynamics()
    history = pretrain_dynamics(
        dynamics,
        lambda: slices(train, 64, 50, seed=next(draws)),
        updates,
        lr=5e-4,
        progress=False,
        kl=KLOptions(free_nats),
    )
    assert len(history) == updates
    assert set(history[0]) == {"loss_dyn_kl", "loss_dyn_reco", "kl_dyn"}
    with torch.no_grad():
        return open_loop_errors(dynamics, test)


def test_pretrained_dynamics_beats_constant_velocity_fast():
    model, constant = pretrained_errors("husky", env_steps=3000, updates=320, free_nats=1.5)
    assert model <= 0.5 * constant, (model, constant)


@pytest.mark.slow
@pytest.mark.parametrize(
    "robot, free_nats",
    # the Heron with the paper's 1.5 free nats lands at 0.43-0.68 x constant velocity depending
    # on the seed (its prior gets no KL gradient below the free nats); tighter KL: ~0.38
    [("husky", 1.5), ("heron", 0.0)],
)
def test_pretrained_dynamics_beats_constant_velocity(robot, free_nats):
    model, constant = pretrained_errors(robot, env_steps=20_000, updates=1000, free_nats=free_nats)
    assert model <= 0.5 * constant, (model, constant)


def test_pretraining_saves_the_weight_average_not_the_last_iterate(tmp_path):
    """``pretrain.weight_average``: ``mode=pretrain_dynamics`` (``pretrain``) saves the EMA of
    the iterates, which ``on_update`` feeds after every update: a decay of ~0 saves the last
    iterate (the same run as 0, seeded), 0.5 saves other weights."""
    from physdreamer.runs.pretrain import pretrain

    def saved(decay: float) -> dict[str, torch.Tensor]:
        cfg = compose_cfg("experiment=smoke", "dynamics=learned", "progress=false",
                          f"pretrain.weight_average={decay}")
        return torch.load(pretrain(cfg, tmp_path / str(decay)), weights_only=True)["state_dict"]

    last, near_zero, half = saved(0.0), saved(1e-12), saved(0.5)
    for name, value in last.items():
        torch.testing.assert_close(near_zero[name], value)
    assert any(not torch.allclose(half[name], value) for name, value in last.items())
    calls = []
    dynamics = LearnedDynamics(stoch=2, deter=8, hidden=8)
    pretrain_dynamics(dynamics, lambda: slices(collect("heron", 500), 4, 10), 3, progress=False,
                      on_update=calls.append)
    assert calls == [1, 2, 3] and weight_average(dynamics, 0.0) is None


def test_pretraining_action_noise_jitters_the_controller_but_not_the_test_sequences(tmp_path):
    """``pretrain.action_noise``: the collected scripted actions jitter from step to step (as a
    stochastic actor's do); the Fig. 2 test sequences of a named policy stay what they are
    whatever noise the training data had."""
    from physdreamer.runs.prediction import fresh_sequences
    from physdreamer.runs.pretrain import collect as collect_pretraining

    def cfg(noise: float):
        return compose_cfg("experiment=smoke", "dynamics=learned", "progress=false",
                           "pretrain.policy=scripted", f"pretrain.action_noise={noise}")

    def jitter(noise: float) -> float:
        actions = collect_pretraining(cfg(noise), tmp_path / f"train{noise}", 500, 2, 50)[:500]
        return actions["action"].diff(dim=0).abs().mean().item()

    assert jitter(0.2) > 1.5 * jitter(0.0)  # measured: 0.28 against 0.15
    clean, noisy = (
        fresh_sequences(cfg(n), "scripted", tmp_path / f"test{n}", sequences=2, steps=500)
        for n in (0.0, 0.2)
    )
    assert torch.equal(clean["action"], noisy["action"])


def test_held_pretraining_data_is_piecewise_constant_random_actions(tmp_path):
    """``pretrain.policy=held``: task-agnostic excitation, every 25-step segment one uniform
    random action held (no step of the controller)."""
    from physdreamer.runs.pretrain import collect as collect_pretraining

    cfg = compose_cfg("experiment=smoke", "dynamics=learned", "progress=false",
                      "pretrain.policy=held")
    actions = collect_pretraining(cfg, tmp_path / "held", 500, 2, 50)[:500]["action"]
    changes = (actions.diff(dim=0).abs().sum(-1) > 0).nonzero().squeeze(-1) + 1
    assert set(changes.tolist()) <= set(range(25, 500, 25))  # changes only at segment starts
    assert len(changes) >= 15  # and nearly every segment draws a new action
    scripted = compose_cfg("experiment=smoke", "dynamics=learned", "progress=false",
                           "pretrain.policy=scripted")
    controller = collect_pretraining(scripted, tmp_path / "scripted", 500, 2, 50)[:500]["action"]
    assert not torch.allclose(actions, controller)


def test_precision_names_resolve_by_the_hardware():
    supported = bf16_supported("cpu")
    assert resolve_precision("fp32", "cpu") == "fp32"
    assert resolve_precision("auto", "cpu") == ("bf16" if supported else "fp32")
    if supported:
        assert resolve_precision("bf16", "cpu") == "bf16"
    else:
        with pytest.raises(ValueError, match="AVX-512-BF16 or AMX"):
            resolve_precision("bf16", "cpu")
    with pytest.raises(ValueError, match="precision must be one of"):
        resolve_precision("fp16", "cpu")


@pytest.mark.skipif(not bf16_supported("cpu"), reason="this CPU has no bf16 arithmetic")
def test_bf16_update_follows_the_fp32_gradients_with_fp32_heads_and_kl(sim_batch):
    batch = sim_batch(batch=4, length=12)
    grads, losses = {}, {}
    for precision in ("fp32", "bf16"):
        torch.manual_seed(0)
        agent = make_agent("physdreamer", "analytic")
        learner = Learner(agent, precision=precision)
        torch.manual_seed(1)
        with learner._autocast():
            terms, latents = learner.world_model_loss(batch)
            trajectory = learner.actor_loss(latents)[1]
        assert all(v.dtype == torch.float32 for v in terms.values())  # the KL and heads in fp32
        assert trajectory["state_value"].dtype == torch.float32
        total = sum(v for k, v in terms.items() if k.startswith("loss_"))
        flat = torch.autograd.grad(total, learner.params["model"], allow_unused=True)
        grads[precision] = torch.cat([g.flatten() for g in flat if g is not None])
        losses[precision] = total.detach()
    assert not torch.equal(grads["fp32"], grads["bf16"])  # the matmuls did run in bf16
    assert torch.nn.functional.cosine_similarity(grads["fp32"], grads["bf16"], 0) > 0.999
    assert torch.allclose(losses["fp32"], losses["bf16"], rtol=1e-2)
