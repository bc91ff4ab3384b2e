"""Reference Dreamer v1 built from TorchRL's own modules, for the update benchmark.

Built the way TorchRL's Dreamer example (``sota-implementations/dreamer/dreamer_utils.py``) and
its legacy helper (``torchrl.trainers.helpers.models.make_dreamer``) build it:

- world model: ``WorldModelWrapper(encoder -> RSSMRollout(RSSMPrior, RSSMPosterior) -> decoder,
  reward)``, with a Conv1d laser encoder/decoder of the same sizes as ours (5 layers, kernel 6,
  stride 2, channels 32-64-96-128-256 on 256 beams -> 1024);
- imagination: a ``DreamerEnv`` over ``RSSMPrior`` + the reward head, rolled out by
  ``DreamerActorLoss`` (horizon 15, TD(lambda) 0.95, gamma 0.97) with a ``DreamerActor``
  (tanh-normal) policy; ``DreamerValueLoss`` on the imagined trajectories;
- Adam 6e-4 / 8e-5 / 8e-5, grad-norm clip 100 each.

Two deliberate departures, both from docs/design.md §4: the world-model loss is our own (TorchRL's
``DreamerModelLoss`` sums a vector observation's reconstruction over batch and time), and the
reward and value heads are deterministic (the example's Normal heads add N(0, 1) noise to every
imagined reward and bootstrap under ``DreamerActorLoss``'s random exploration). Neither changes
the amount of compute. ``RSSMPrior`` requires ``hidden == deter``.

Run ``python tests/bench/_reference_dreamer.py`` for the median full-update times.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import (
    InteractionType,
    ProbabilisticTensorDictModule,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
    TensorDictSequential,
)
from torch import nn
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import DreamerEnv
from torchrl.modules import (
    MLP,
    DreamerActor,
    RSSMPosterior,
    RSSMPrior,
    RSSMRollout,
    TanhNormal,
    WorldModelWrapper,
)
from torchrl.objectives import DreamerActorLoss, DreamerValueLoss

ACTION_DIM = 2
LASER_CHANNELS = (32, 64, 96, 128, 256)
LASER_KERNEL = 6
LASER_STRIDE = 2
MIN_RANGE, MAX_RANGE = 0.3, 20.0
MLP_UNITS = 400
FREE_NATS = 3.0
GAMMA, LMBDA = 0.97, 0.95
MODEL_LR, ACTOR_LR, VALUE_LR = 6e-4, 8e-5, 8e-5
GRAD_CLIP = 100.0


def _conv_lengths(n_beams: int) -> list[int]:
    """Sequence length before and after each encoder layer (256 -> 126, 61, 28, 12, 4)."""
    lengths = [n_beams]
    for _ in LASER_CHANNELS:
        lengths.append((lengths[-1] - LASER_KERNEL) // LASER_STRIDE + 1)
    return lengths


class LaserEncoder(nn.Module):
    """Conv1d encoder: inverse-range laser ``[*B, n_beams]`` -> embedding ``[*B, embed_dim]``."""

    def __init__(self, n_beams: int = 256):
        super().__init__()
        layers: list[nn.Module] = []
        in_channels = 1
        for channels in LASER_CHANNELS:
            layers += [nn.Conv1d(in_channels, channels, LASER_KERNEL, LASER_STRIDE), nn.ReLU()]
            in_channels = channels
        self.net = nn.Sequential(*layers)
        self.embed_dim = LASER_CHANNELS[-1] * _conv_lengths(n_beams)[-1]

    def forward(self, laser: torch.Tensor) -> torch.Tensor:
        batch_shape = laser.shape[:-1]
        embedding = self.net(laser.reshape(-1, 1, laser.shape[-1]))
        return embedding.reshape(*batch_shape, self.embed_dim)


class LaserDecoder(nn.Module):
    """Mirror of :class:`LaserEncoder`: ``(state [*B, S], belief [*B, D])`` -> laser
    ``[*B, n_beams]`` (the Gaussian mean)."""

    def __init__(self, latent_dim: int, n_beams: int = 256):
        super().__init__()
        lengths = _conv_lengths(n_beams)
        self.top_shape = (LASER_CHANNELS[-1], lengths[-1])
        self.project = nn.Linear(latent_dim, LASER_CHANNELS[-1] * lengths[-1])
        out_channels = (*LASER_CHANNELS[-2::-1], 1)
        in_lengths = lengths[:0:-1]
        target_lengths = lengths[-2::-1]
        layers: list[nn.Module] = []
        in_channels = LASER_CHANNELS[-1]
        for channels, length_in, length_out in zip(
            out_channels, in_lengths, target_lengths, strict=True
        ):
            padding = length_out - ((length_in - 1) * LASER_STRIDE + LASER_KERNEL)
            layers += [
                nn.ConvTranspose1d(
                    in_channels, channels, LASER_KERNEL, LASER_STRIDE, output_padding=padding
                ),
                nn.ReLU(),
            ]
            in_channels = channels
        self.net = nn.Sequential(*layers[:-1])

    def forward(self, state: torch.Tensor, belief: torch.Tensor) -> torch.Tensor:
        batch_shape = state.shape[:-1]
        top = self.project(torch.cat([state, belief], dim=-1)).reshape(-1, *self.top_shape)
        return self.net(top).reshape(*batch_shape, -1)


def build_world_model(
    encoder: nn.Module,
    decoder: nn.Module,
    prior: RSSMPrior,
    posterior: RSSMPosterior,
    reward_head: nn.Module,
) -> WorldModelWrapper:
    """The example's world model over a ``[B, T]`` tensordict (``RSSMRollout``'s fixed keys)."""
    rollout = RSSMRollout(
        TensorDictModule(
            prior,
            in_keys=["state", "belief", "action"],
            out_keys=[("next", "prior_mean"), ("next", "prior_std"), "_", ("next", "belief")],
        ),
        TensorDictModule(
            posterior,
            in_keys=[("next", "belief"), ("next", "encoded_latents")],
            out_keys=[
                ("next", "posterior_mean"),
                ("next", "posterior_std"),
                ("next", "state"),
            ],
        ),
    )
    transition = TensorDictSequential(
        TensorDictModule(
            encoder, in_keys=[("next", "laser")], out_keys=[("next", "encoded_latents")]
        ),
        rollout,
        TensorDictModule(
            decoder, in_keys=[("next", "state"), ("next", "belief")], out_keys=[("next", "reco")]
        ),
    )
    reward = TensorDictModule(
        reward_head,
        in_keys=[("next", "state"), ("next", "belief")],
        out_keys=[("next", "reward_pred")],
    )
    return WorldModelWrapper(transition, reward)


def build_imagination_env(
    prior: RSSMPrior, reward_head: nn.Module, stoch: int, deter: int
) -> DreamerEnv:
    """``DreamerEnv`` whose step is one prior transition plus the (deterministic) reward."""
    transition = TensorDictModule(
        prior, in_keys=["state", "belief", "action"], out_keys=["_", "_", "state", "belief"]
    )
    reward = TensorDictModule(reward_head, in_keys=["state", "belief"], out_keys=["reward"])
    env = DreamerEnv(
        world_model=WorldModelWrapper(transition, reward),
        prior_shape=torch.Size([stoch]),
        belief_shape=torch.Size([deter]),
    )
    latent = Composite(state=Unbounded((stoch,)), belief=Unbounded((deter,)))
    env.observation_spec = latent.clone()
    env.state_spec = latent.clone()
    env.action_spec = Bounded(-1.0, 1.0, (ACTION_DIM,))
    env.reward_spec = Unbounded((1,))
    return env


def build_actor(deter: int, stoch: int) -> ProbabilisticTensorDictSequential:
    """The example's imagination policy: ``DreamerActor`` (4 x 400, ELU) -> TanhNormal."""
    actor = ProbabilisticTensorDictSequential(
        TensorDictModule(
            DreamerActor(ACTION_DIM, depth=4, num_cells=MLP_UNITS),
            in_keys=["state", "belief"],
            out_keys=["loc", "scale"],
        ),
        ProbabilisticTensorDictModule(
            in_keys=["loc", "scale"],
            out_keys=["action"],
            default_interaction_type=InteractionType.RANDOM,
            distribution_class=TanhNormal,
            distribution_kwargs={"tanh_loc": True},
        ),
    )
    with torch.no_grad():  # DreamerActor is lazy: materialise before building its optimizer
        actor(TensorDict(state=torch.zeros(1, stoch), belief=torch.zeros(1, deter)))
    return actor


def _scalar_head(in_features: int, depth: int) -> MLP:
    """ELU MLP of ``depth`` x 400 units -> ``[*B, 1]`` (reward: 2, value: 3)."""
    return MLP(
        in_features=in_features,
        out_features=1,
        depth=depth,
        num_cells=MLP_UNITS,
        activation_class=nn.ELU,
    )


def world_model_loss(
    world_model: WorldModelWrapper, batch: TensorDictBase, free_nats: float = FREE_NATS
) -> tuple[torch.Tensor, TensorDictBase]:
    """KL(post || prior) summed over latent dims, mean over B x T, free nats on the mean; laser
    and reward Gaussian (sigma 1) negative log-likelihoods. Returns (loss, world-model output)."""
    out = world_model(batch.copy())
    nxt = out.get("next")
    prior_mean, prior_std = nxt.get("prior_mean"), nxt.get("prior_std")
    post_mean, post_std = nxt.get("posterior_mean"), nxt.get("posterior_std")
    kl = (
        torch.log(prior_std / post_std)
        + (post_std.square() + (post_mean - prior_mean).square()) / (2 * prior_std.square())
        - 0.5
    ).sum(-1)
    kl_loss = kl.mean().clamp_min(free_nats)
    reco_loss = 0.5 * (nxt.get("reco") - nxt.get("laser")).square().sum(-1).mean()
    reward_loss = 0.5 * (nxt.get("reward_pred") - nxt.get("reward")).square().mean()
    return kl_loss + reco_loss + reward_loss, out


@dataclass
class ReferenceDreamer:
    """All parts of the reference agent and its three optimizers."""

    world_model: WorldModelWrapper
    actor_loss: DreamerActorLoss
    value_loss: DreamerValueLoss
    groups: dict[str, nn.Module]
    model_opt: torch.optim.Optimizer
    actor_opt: torch.optim.Optimizer
    value_opt: torch.optim.Optimizer
    free_nats: float = FREE_NATS


def build_reference(
    horizon: int = 15,
    deter: int = 300,
    stoch: int = 30,
    hidden: int = 300,
    n_beams: int = 256,
    free_nats: float = FREE_NATS,
) -> ReferenceDreamer:
    """The reference Dreamer v1 at the given env-RSSM sizes."""
    if hidden != deter:
        raise ValueError(f"RSSMPrior needs hidden == deter, got hidden={hidden}, deter={deter}")
    encoder = LaserEncoder(n_beams)
    decoder = LaserDecoder(stoch + deter, n_beams)
    prior = RSSMPrior(
        action_spec=Bounded(-1.0, 1.0, (ACTION_DIM,)),
        hidden_dim=hidden,
        rnn_hidden_dim=deter,
        state_dim=stoch,
        action_dim=ACTION_DIM,
    )
    posterior = RSSMPosterior(
        hidden_dim=hidden, state_dim=stoch, rnn_hidden_dim=deter, obs_embed_dim=encoder.embed_dim
    )
    reward_head = _scalar_head(stoch + deter, depth=2)
    value_head = _scalar_head(stoch + deter, depth=3)
    world_model = build_world_model(encoder, decoder, prior, posterior, reward_head)
    value_model = TensorDictModule(
        value_head, in_keys=["state", "belief"], out_keys=["state_value"]
    )
    actor = build_actor(deter, stoch)
    actor_loss = DreamerActorLoss(
        actor,
        value_model,
        build_imagination_env(prior, reward_head, stoch, deter),
        imagination_horizon=horizon,
        discount_loss=True,
    )
    actor_loss.make_value_estimator(gamma=GAMMA, lmbda=LMBDA)
    value_loss = DreamerValueLoss(value_model, discount_loss=True, gamma=GAMMA)
    groups = {
        "encoder": encoder,
        "decoder": decoder,
        "prior": prior,
        "posterior": posterior,
        "reward": reward_head,
        "actor": actor,
        "value": value_head,
    }
    return ReferenceDreamer(
        world_model=world_model,
        actor_loss=actor_loss,
        value_loss=value_loss,
        groups=groups,
        model_opt=torch.optim.Adam(world_model.parameters(), lr=MODEL_LR),
        actor_opt=torch.optim.Adam(actor.parameters(), lr=ACTOR_LR),
        value_opt=torch.optim.Adam(value_model.parameters(), lr=VALUE_LR),
        free_nats=free_nats,
    )


def synthetic_batch(
    batch_size: int, seq_len: int, n_beams: int, stoch: int, deter: int, seed: int = 0
) -> TensorDict:
    """A replay-shaped ``[B, T]`` batch: laser as 1/r - 0.5 for r in [0.3, 20], actions in
    [-1, 1], rewards, no dones; zero initial latents as ``RSSMRollout`` expects."""
    gen = torch.Generator().manual_seed(seed)
    shape = (batch_size, seq_len)
    ranges = MIN_RANGE + (MAX_RANGE - MIN_RANGE) * torch.rand(*shape, n_beams, generator=gen)
    return TensorDict(
        {
            "state": torch.zeros(*shape, stoch),
            "belief": torch.zeros(*shape, deter),
            "action": 2 * torch.rand(*shape, ACTION_DIM, generator=gen) - 1,
            ("next", "laser"): 1.0 / ranges - 0.5,
            ("next", "reward"): torch.randn(*shape, 1, generator=gen),
            ("next", "done"): torch.zeros(*shape, 1, dtype=torch.bool),
        },
        batch_size=shape,
    )


def _step(loss: torch.Tensor, params: Iterable[nn.Parameter], opt: torch.optim.Optimizer):
    """Backward, clip, step."""
    opt.zero_grad(set_to_none=True)
    loss.backward()
    nn.utils.clip_grad_norm_(params, GRAD_CLIP)
    opt.step()


def update(agent: ReferenceDreamer, batch: TensorDictBase) -> dict[str, float]:
    """One full update (world model, actor, value) as the example's loop does it.

    Returns the wall time of each phase in seconds."""
    times = {}
    start = time.perf_counter()
    model_loss, posteriors = world_model_loss(agent.world_model, batch, agent.free_nats)
    _step(model_loss, agent.world_model.parameters(), agent.model_opt)
    times["world_model"] = time.perf_counter() - start

    start = time.perf_counter()
    actor_td, imagined = agent.actor_loss(posteriors.data.reshape(-1))
    _step(actor_td["loss_actor"], agent.actor_loss.actor_model.parameters(), agent.actor_opt)
    times["actor"] = time.perf_counter() - start

    start = time.perf_counter()
    value_td, _ = agent.value_loss(imagined)
    _step(value_td["loss_value"], agent.value_loss.value_model.parameters(), agent.value_opt)
    times["value"] = time.perf_counter() - start
    return times


def reference_update_fn(
    batch_size: int = 16,
    seq_len: int = 50,
    horizon: int = 15,
    deter: int = 300,
    stoch: int = 30,
    hidden: int = 300,
    n_beams: int = 256,
) -> Callable[[], dict[str, float]]:
    """A closure performing one full reference update per call on a fixed synthetic batch;
    it returns ``{"world_model": s, "actor": s, "value": s}``."""
    agent = build_reference(horizon, deter, stoch, hidden, n_beams)
    batch = synthetic_batch(batch_size, seq_len, n_beams, stoch, deter)
    return lambda: update(agent, batch)


def zero_grad_parameters(agent: ReferenceDreamer, batch: TensorDictBase) -> list[str]:
    """Runs one update and names every parameter whose gradient is missing or all zero.

    Gradients are kept by snapshotting them before each optimizer's next ``zero_grad``."""
    grads: dict[str, torch.Tensor | None] = {}
    for opt in (agent.model_opt, agent.actor_opt, agent.value_opt):
        opt.register_step_pre_hook(lambda o, *_: _record(o, grads))
    update(agent, batch)
    names = {id(p): f"{g}.{n}" for g, m in agent.groups.items() for n, p in m.named_parameters()}
    missing = [names[k] for k in names if k not in grads]
    return missing + [names[k] for k, g in grads.items() if g is None or not g.any()]


def _record(opt: torch.optim.Optimizer, grads: dict) -> None:
    for group in opt.param_groups:
        for p in group["params"]:
            grads[id(p)] = None if p.grad is None else p.grad.clone()


def median_update_time(n_runs: int = 10, n_warmup: int = 3, **sizes: int) -> dict[str, float]:
    """Median per-phase and total time of one full update after warm-up."""
    update_fn = reference_update_fn(**sizes)
    for _ in range(n_warmup):
        update_fn()
    runs = [update_fn() for _ in range(n_runs)]
    medians = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    medians["total"] = statistics.median(sum(r.values()) for r in runs)
    return medians


def main() -> None:
    torch.set_num_threads(2)
    torch.manual_seed(0)
    stoch, deter, n_beams = 30, 300, 256
    # free_nats=0 so the prior's output head gets the KL gradient even while KL < free nats
    agent = build_reference(deter=deter, stoch=stoch, hidden=deter, n_beams=n_beams, free_nats=0.0)
    batch = synthetic_batch(4, 8, n_beams, stoch, deter)
    free = zero_grad_parameters(agent, batch)
    if free:
        raise AssertionError(f"parameters without gradient: {free}")
    print("gradient check: every parameter of every group received a non-zero gradient")
    for deter in (300, 200):
        t = median_update_time(deter=deter, hidden=deter)
        parts = ", ".join(f"{k} {v:.3f} s" for k, v in t.items() if k != "total")
        print(
            f"reference Dreamer v1, batch 16x50, stoch 30, deter=hidden={deter}, H 15: "
            f"median full update {t['total']:.3f} s ({parts})"
        )


if __name__ == "__main__":
    main()
