"""Reference lines (prints, does not assert): the evaluation protocol of docs/design.md §7
(evaluation lake, no spawn offset, statistics after a 50-step warm-up) for the random policy and the
simulator's scripted controller, on both robots and every perturbation.

    python tests/bench/bench_reference_policies.py [--episodes 3] [--perturbations nominal,...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from torchrl.envs.utils import RandomPolicy

import physdreamer.config
from physdreamer.runs.environment import make_env, scripted_policy
from physdreamer.runs.evaluate import evaluate

physdreamer.config.register()

CONF = str(Path(__file__).resolve().parents[2] / "conf")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--perturbations", default="nominal,damping_x2,current,damping_x2_current")
    args = parser.parse_args()
    print(f"evaluation lake, {args.episodes} episodes x 500 steps, stats after 50 steps")
    print(
        f"{'robot':6s} {'perturbation':20s} {'policy':9s} {'r_dist':>7s} {'q10':>7s} "
        f"{'r_vel':>7s} {'q10':>7s} {'|e| m':>6s} {'u m/s':>6s} {'coll':>5s}"
    )
    for robot in ("heron", "husky"):
        for perturbation in args.perturbations.split(","):
            with initialize_config_dir(config_dir=CONF, version_base="1.3"):
                cfg = compose(
                    "config", overrides=[f"robot={robot}", f"perturbation={perturbation}"]
                )
            env = make_env(
                cfg.robot, cfg.perturbation, lake="evaluation", seed=10_000, spawn_lateral=0.0
            )
            policies = {
                "random": RandomPolicy(env.action_spec),
                "scripted": scripted_policy(cfg.robot),
            }
            for name, policy in policies.items():
                env.set_seed(10_000)
                torch.manual_seed(0)  # the random policy draws from torch's global generator
                s = evaluate(env, policy, episodes=args.episodes, max_steps=500, warmup=50)
                print(
                    f"{robot:6s} {perturbation:20s} {name:9s} {s['reward_distance_mean']:7.3f} "
                    f"{s['reward_distance_q10']:7.3f} {s['reward_velocity_mean']:7.3f} "
                    f"{s['reward_velocity_q10']:7.3f} {s['distance_error_mean']:6.2f} "
                    f"{s['forward_speed_mean']:6.2f} {s['collisions']:5.0f}"
                )


if __name__ == "__main__":
    main()
