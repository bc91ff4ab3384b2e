"""Trained agents on other run seeds' evaluations (prints, asserts nothing): each run folder's
agent, and the scripted controller for scale, on the evaluation protocol with the spawns of
each given run seed (a run evaluates on ``seed + EVAL_SEED``), one row per agent and seed with
each episode's r_distance and the means. Whether a run that misses the bar fails its own
seed's spawns (e.g. a first episode at the hairpin) or drives worse everywhere. The agent's
filter samples its posterior, so an evaluation repeated with another torch seed differs a little
from the one its run logged.

    python tests/bench/evaluation_spawns.py outputs/<run> [outputs/<run> ...] [--seeds 0 1 2]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import torch

from physdreamer.config import run_folder_config
from physdreamer.results.folders import effective_config
from physdreamer.runs.build import build_agent, checkpoint_meta
from physdreamer.runs.checkpoint import load_checkpoint
from physdreamer.runs.environment import make_env, scripted_policy
from physdreamer.runs.evaluate import evaluate, evaluate_agent
from physdreamer.runs.run import Run
from physdreamer.runs.train import EVAL_SEED


def row(name: str, seed: int, stats: dict[str, float], arrays: Path, warmup: int) -> str:
    """A table row: each episode's mean r_distance after ``warmup`` (from the saved arrays)."""
    episodes = np.load(arrays)["reward_distance"][:, warmup:].mean(1)
    per_episode = " / ".join(f"{v:.2f}" for v in episodes)
    return (f"| {name} | {seed} | {per_episode} | {stats['reward_distance_mean']:.2f} | "
            f"{stats['reward_velocity_mean']:.2f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args()
    torch.set_num_threads(1)
    print("| agent | spawns of seed | r_distance per episode | r_distance | r_velocity |")
    print("|---|---|---|---|---|")
    arrays = Path(tempfile.mkdtemp()) / "episodes.npz"
    cfg = None
    for folder in args.runs:
        run = Run(folder)
        cfg = effective_config(run_folder_config(run.root))
        agent = build_agent(cfg)
        load_checkpoint(run.checkpoint, modules={"agent": agent},
                        expected_meta=checkpoint_meta(cfg), restore_rng=False)
        for seed in args.seeds:
            torch.manual_seed(seed)  # the filter's posterior samples
            stats = evaluate_agent(cfg, agent, seed + EVAL_SEED, save_to=arrays)
            print(row(run.root.name, seed, stats, arrays, cfg.eval.warmup))
    for seed in args.seeds:  # the controller on the last run's robot and perturbation
        env = make_env(cfg.robot, cfg.perturbation, lake=cfg.eval.lake, seed=seed + EVAL_SEED,
                       spawn_lateral=0.0)
        stats = evaluate(env, scripted_policy(cfg.robot), episodes=cfg.eval.episodes,
                         max_steps=cfg.eval.max_steps, warmup=cfg.eval.warmup, save_to=arrays)
        env.close()
        print(row("scripted controller", seed, stats, arrays, cfg.eval.warmup))


if __name__ == "__main__":
    main()
