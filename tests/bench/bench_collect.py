"""Pretraining collection: ms per env step of ``physdreamer.runs.pretrain.collect`` (TorchRL
``Collector`` over the ``GymWrapper`` env and its transforms, the policy call, the replay's
``extend`` and its save) for each ``--policies`` entry, against ``env.step`` of the same Gymnasium
env with random actions (``bench_env.steps_per_second``), measured in the same run. Prints a
markdown table; asserts nothing.

    python tests/bench/bench_collect.py [--steps 5000] [--policies random mixed] [--threads 1]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import torch
from bench_env import steps_per_second

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from hydra import compose, initialize_config_dir  # noqa: E402

import envs  # noqa: E402, F401  (registers the Gymnasium ids)
import physdreamer.config  # noqa: E402

physdreamer.config.register()
from physdreamer.runs.environment import env_kwargs  # noqa: E402
from physdreamer.runs.pretrain import collect  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="collected steps per policy")
    parser.add_argument("--policies", nargs="+", default=["random", "mixed"])
    parser.add_argument("--robot", default="heron")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"torch {torch.__version__}, {args.threads} thread(s), {args.steps} steps per row")
    print("| policy | collect (ms/step) | env.step alone (ms/step) | ratio | 100,000 steps (min) |")
    print("|---|---|---|---|---|")
    for policy in args.policies:
        with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
            cfg = compose("config", overrides=[
                f"robot={args.robot}", "mode=pretrain_dynamics", f"pretrain.policy={policy}",
                "progress=false",
            ])
        with tempfile.TemporaryDirectory() as folder:
            start = time.perf_counter()
            collect(cfg, Path(folder) / "replay", args.steps, 16, 50)
            collected = (time.perf_counter() - start) / args.steps * 1e3
        env = gym.make(cfg.robot.env_id, **env_kwargs(cfg.robot, cfg.perturbation, "random"))
        alone = 1e3 / steps_per_second(env, args.steps, cfg.seed)
        print(f"| {policy} | {collected:.2f} | {alone:.3f} | {collected / alone:.1f}x | "
              f"{collected * 1e5 / 6e4:.1f} |")


if __name__ == "__main__":
    main()
