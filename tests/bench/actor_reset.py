"""Whether a run's actor is held by its history or by its world model (prints, asserts nothing):
from a run's checkpoint, the world model fixed, train its actor and value on the run's replay
for ``--updates`` more updates as they are, and, beside them, a freshly initialised actor and
value on the same model and replay; evaluate both in the simulator (the training evaluation's
protocol) every ``--every`` updates.

    python tests/bench/actor_reset.py <run folder> [--updates 600] [--every 200] [--seed 0]

Where the fresh pair drives and the run's own pair does not, the model knows better than the
actor: what the actor learned on the early, immature model keeps it where it is (the primacy
bias, Nikishin et al. 2022). Reopens the run's replay: copy a live run's folder first.
"""

from __future__ import annotations

import argparse
import copy

import torch

from physdreamer.config import run_folder_config
from physdreamer.results.folders import effective_config
from physdreamer.runs.build import build_agent, build_learner, trained_agent
from physdreamer.runs.evaluate import evaluate_agent
from physdreamer.runs.replay import reopen_replay, sample_slices
from physdreamer.runs.run import Run
from physdreamer.runs.train import EVAL_SEED

#: the modules a reset draws afresh
BEHAVIOUR = ("actor", "value", "slow_value")


def fresh_behaviour(agent: torch.nn.Module, cfg, seed: int) -> torch.nn.Module:
    """A copy of ``agent`` whose actor, value and slow value are newly initialised (drawn
    with ``seed``); the world model's weights are shared with ``agent``."""
    torch.manual_seed(seed)
    fresh = build_agent(cfg)
    clone = copy.deepcopy(agent)  # its own return scale and exploration state
    clone.world_model = agent.world_model
    for name in BEHAVIOUR:
        setattr(clone, name, getattr(fresh, name))
    return clone


def score(cfg, agent) -> tuple[float, float]:
    """The training evaluation's mean r_distance and r_velocity of ``agent``'s mode."""
    summary = evaluate_agent(cfg, agent, cfg.seed + EVAL_SEED)
    return summary["reward_distance_mean"], summary["reward_velocity_mean"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--updates", type=int, default=600)
    parser.add_argument("--every", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    run = Run(args.run_dir)
    cfg = effective_config(run_folder_config(run.root))
    agent = trained_agent(cfg, run.checkpoint)
    t = cfg.train
    replay = reopen_replay(run.replay, t.replay_capacity, t.seq_len, t.batch_size)
    pairs = {"the run's actor and value": agent,
             "fresh actor and value": fresh_behaviour(agent, cfg, args.seed)}
    learners = {name: build_learner(cfg, a) for name, a in pairs.items()}
    print(f"{run.root}: {len(replay)} replay steps; the world model fixed")
    print("| updates | " + " | ".join(f"{name}: r_distance / r_velocity" for name in pairs) + " |")
    print("|---|" + "---|" * len(pairs))
    for step in range(args.updates + 1):
        if step % args.every == 0:
            cells = [score(cfg, a) for a in pairs.values()]
            print(f"| {step} | " + " | ".join(f"{d:.2f} / {v:.2f}" for d, v in cells) + " |",
                  flush=True)
        if step == args.updates:
            break
        torch.manual_seed(args.seed + step)
        with torch.no_grad():  # one world model: the same starts for both pairs
            _, latents = learners["fresh actor and value"].world_model_loss(sample_slices(replay))
        for learner in learners.values():
            _, trajectory = learner.update_actor(latents)
            learner.update_value(trajectory)


if __name__ == "__main__":
    main()
