"""What a trained run's world model believes (prints, asserts nothing): on a batch of its own
replay slices, the reward head's error on real transitions, the value head's range, and the
imagined λ-return of the actor against constant actions (spin, stand still, cruise), each
through the actor loss's own imagination (``ActorLoss``).
When the actor settles on a behaviour that scores badly in the simulator, this shows whether
the world model is what prefers it.

    python tests/bench/imagined_returns.py outputs/<run> [--seed 0]
        [--starts scripted|actor] [--train-actor 300 --train-on replay|recent|starts]
        [--scale 0.8]

A transfer run (``mode=transfer``) is read as :func:`physdreamer.runs.transfer.transfer` built it:
its source run's architecture and replay, its own robot and dynamics slot. ``--scale`` adds the
actor's mode times each factor: for the Husky (speed and yaw-rate commands) the same path at
that fraction of the speed, i.e. whether the model prefers a slower policy than the actor's.

``--train-actor N`` first trains the actor alone for ``N`` updates on the run's replay (world
model and value fixed, the learner's own actor step): whether the actor reaches the best
constant action's λ-return where it fell short is a question of its optimisation, not of the
model or the critic.
"""

from __future__ import annotations

import argparse

import torch
from torch import nn
from torchrl.envs import ExplorationType, set_exploration_type

from physdreamer.agent.learner import Learner
from physdreamer.agent.losses import ActorLoss
from physdreamer.agent.world_model import TARGET_DISTANCE, distance_reward, velocity_reward
from physdreamer.config import run_folder_config
from physdreamer.results.folders import effective_config
from physdreamer.runs.build import build_agent, checkpoint_meta
from physdreamer.runs.checkpoint import load_checkpoint
from physdreamer.runs.collection import RECURRENT_KEYS, agent_steps
from physdreamer.runs.environment import scripted_policy
from physdreamer.runs.evaluate import evaluation_env
from physdreamer.runs.replay import recent_replay, reopen_replay, sample_slices
from physdreamer.runs.run import Run
from physdreamer.runs.train import EVAL_SEED

CONSTANT_ACTIONS = {
    "spin left (-1, 1)": (-1.0, 1.0),
    "spin right (1, -1)": (1.0, -1.0),
    "stand still (0, 0)": (0.0, 0.0),
    "cruise (0.4, 0.4)": (0.4, 0.4),
    "cruise (0.6, 0.6)": (0.6, 0.6),
    "reverse (-0.5, -0.5)": (-0.5, -0.5),
}


class ConstantActor(nn.Module):
    """The actor's ``sample`` interface, always returning ``action``."""

    action_dim = 2

    def __init__(self, action: tuple[float, float]) -> None:
        super().__init__()
        self.register_buffer("action", torch.tensor(action))

    def sample(self, feature: torch.Tensor, noise: torch.Tensor | None = None) -> torch.Tensor:
        return self.action.expand(*feature.shape[:-1], self.action_dim)

    def sample_with_entropy(
        self, feature: torch.Tensor, noise: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        return self.sample(feature), torch.zeros(feature.shape[:-1])


class ModeActor(ConstantActor):
    """The actor's deterministic action (its ``mode``, what the evaluation runs), times
    ``scale``."""

    def __init__(self, actor: nn.Module, scale: float = 1.0) -> None:
        nn.Module.__init__(self)
        self.actor, self.scale = actor, scale

    def sample(self, feature: torch.Tensor, noise: torch.Tensor | None = None) -> torch.Tensor:
        return self.scale * self.actor.mode(feature)


def evaluation_slices(
    cfg, agent, policy: str, slices: int = 8, length: int = 50, seed: int | None = None
):
    """``[slices, length]`` agent steps on the evaluation lake (spawned on the line, heading
    counter-clockwise) of the scripted controller (states where cruising along the shore is
    the right behaviour; it keeps the spawn's direction, so a run that learned to turn and
    follow the shore clockwise is read on mirrored scans here) or of the actor's deterministic
    policy (what the evaluation runs: the real rewards that its imagination promises). Both
    decide every ``action_repeat`` env steps, as the replay stores them. The spawns are those
    of run seed ``seed`` (default: ``cfg.seed``, the run's own evaluation)."""
    repeat = agent.action_repeat
    env = evaluation_env(cfg, agent, (cfg.seed if seed is None else seed) + EVAL_SEED)
    acting = (scripted_policy(cfg.robot, hold=repeat) if policy == "scripted"
              else agent.policy(explore=False))
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        rollout = env.rollout(slices * length * repeat, acting, break_when_any_done=False)
    env.close()
    steps = agent_steps(rollout.exclude(*RECURRENT_KEYS).unsqueeze(0), repeat)
    return steps.reshape(slices, length)


def reward_components(model, feature: torch.Tensor, proprio: torch.Tensor | None):
    """Imagined ``(r_distance, r_velocity)`` where the world model computes them (the
    distance head, the analytic velocity reward), None where a head learns the sum."""
    r_distance = (distance_reward(model.predict_distance(feature), TARGET_DISTANCE)
                  if model.distance_head is not None else None)
    r_velocity = (velocity_reward(proprio[..., :1], model.target_speed)
                  if model.velocity_reward == "analytic" else None)
    return r_distance, r_velocity


def train_actor(agent: nn.Module, batches, updates: int, lr: float) -> None:
    """``updates`` actor steps (``Learner.update_actor``) from the slices ``batches()``."""
    learner = Learner(agent, actor_lr=lr)
    for step in range(updates):
        with torch.no_grad():
            _, latents = learner.world_model_loss(batches())  # the starts' real rewards too
        metrics, _ = learner.update_actor(latents)
        if step % 100 == 0 or step == updates - 1:
            print(f"actor update {step}: loss_actor {metrics['loss_actor'].item():.4f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--starts", choices=("replay", "scripted", "actor"), default="replay",
                        help="imagination starts: the run's replay, or the filtered latents of "
                        "the scripted controller following the evaluation lake's shore, or of "
                        "the actor's own evaluation rollout (real rewards beside imagined)")
    parser.add_argument("--train-actor", type=int, default=0, metavar="N",
                        help="first train the actor alone for N updates on the run's replay")
    parser.add_argument("--train-on", choices=("replay", "recent", "starts"), default="replay",
                        help="the actor's starts in --train-actor: the replay, its --recent "
                        "newest steps, or the --starts slices themselves (a diagnostic)")
    parser.add_argument("--recent", type=int, default=1000, metavar="STEPS",
                        help="the newest replay steps that --train-on recent samples")
    parser.add_argument("--actor-lr", type=float, default=None,
                        help="its learning rate (default: the run's learner.actor_lr)")
    parser.add_argument("--scale", type=float, nargs="+", default=[],
                        help="also the actor's mode times each of these factors")
    args = parser.parse_args()
    torch.manual_seed(args.seed)
    run = Run(args.run_dir)
    cfg = effective_config(run_folder_config(run.root))
    replay_run = Run(cfg.transfer.source_run) if cfg.mode == "transfer" else run
    agent = build_agent(cfg)
    load_checkpoint(
        run.checkpoint, modules={"agent": agent}, expected_meta=checkpoint_meta(cfg),
        restore_rng=False,
    )
    t, model = cfg.train, agent.world_model
    replay = reopen_replay(replay_run.replay, t.replay_capacity, t.seq_len, t.batch_size)
    batch = (sample_slices(replay) if args.starts == "replay"
             else evaluation_slices(cfg, agent, args.starts))
    if args.train_actor:
        source = (recent_replay(replay, args.recent, t.batch_size)
                  if args.train_on == "recent" else replay)
        batches = (lambda: batch) if args.train_on == "starts" else (lambda: sample_slices(source))
        train_actor(agent, batches, args.train_actor, args.actor_lr or cfg.learner.actor_lr)
    with torch.no_grad():
        latents = model.observe(batch)
        feature = model.feature(latents)[:, 1:]
        proprio = latents.get("proprio")[:, 1:] if model.dynamics is not None else None
        predicted = model.predict_reward(feature, proprio).squeeze(-1)
        true = batch["next", "reward"].squeeze(-1)
        value = agent.value.predict(agent.value(feature))
        print(f"{run.root}: {len(replay)} replay steps, batch {tuple(true.shape)}")
        print(f"reward head on real transitions: RMSE {(predicted - true).pow(2).mean().sqrt():.3f}"
              f" (true mean {true.mean():.3f}, predicted mean {predicted.mean():.3f})")
        print(f"value head on posteriors: mean {value.mean():.2f}, min {value.min():.2f}, "
              f"max {value.max():.2f}")
        real = {k: batch["next", f"reward_{k}"].mean() for k in ("distance", "velocity")}
        print(f"real r_distance {real['distance']:.3f}, r_velocity {real['velocity']:.3f}")
        print("| policy | imagined reward | r_distance | r_velocity | value | λ-return "
              "| last imagined x_hat |")
        print("|---|---|---|---|---|---|---|")
        actors = {"actor (sampled)": agent.actor, "actor (mode)": ModeActor(agent.actor)}
        actors |= {f"actor (mode) × {k}": ModeActor(agent.actor, k) for k in args.scale}
        actors |= {name: ConstantActor(action) for name, action in CONSTANT_ACTIONS.items()}
        for name, actor in actors.items():
            actor_loss = ActorLoss(
                actor, agent.value, model, horizon=agent.horizon, gamma=agent.gamma,
                lmbda=agent.lmbda, slow_value=agent.slow_value,
            )
            _, trajectory = actor_loss(latents)
            x_hat = trajectory.get("proprio", None)
            end = "-" if x_hat is None else ", ".join(f"{v:.2f}" for v in x_hat[:, -1].mean(0))
            parts = reward_components(model, trajectory["feature"][:, :-1],
                                      None if x_hat is None else x_hat[:, :-1])
            print(f"| {name} | {trajectory['reward'].mean():.3f} | "
                  + " | ".join("-" if v is None else f"{v.mean():.3f}" for v in parts) + " | "
                  f"{agent.value.predict(trajectory['state_value']).mean():.2f} | "
                  f"{trajectory['lambda_target'][:, 0].mean():.2f} | {end} |")


if __name__ == "__main__":
    main()
