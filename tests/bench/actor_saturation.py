"""Is a run's actor saturated? (prints, asserts nothing): the actor's pre-tanh means ``m`` on
slices of the run's own replay at its checkpoint, per action: quantiles and the share beyond
``|m| = 2``, where ``tanh`` is flat and the mode at a bound gets almost no gradient
(``agent.model.actor_mean_penalty``; docs/experiments/actor-saturation.md).

    python tests/bench/actor_saturation.py <stopped run folder> [<run folder> ...] [--seed 0]

It reopens each run's replay as a resume does: copy a run that is still training first.
"""

from __future__ import annotations

import argparse

import torch

from physdreamer.agent.losses.behaviour import MEAN_BOUND
from physdreamer.config import run_folder_config
from physdreamer.results.folders import effective_config
from physdreamer.runs.build import trained_agent
from physdreamer.runs.replay import reopen_replay, sample_slices
from physdreamer.runs.run import Run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(f"| run | action | m: q05 / median / q95 | share beyond |m| = {MEAN_BOUND:g} |")
    print("|---|---|---|---|")
    for run_dir in args.run_dirs:
        run = Run(run_dir)
        cfg = effective_config(run_folder_config(run.root))
        agent = trained_agent(cfg, run.checkpoint).eval()
        t = cfg.train
        torch.manual_seed(args.seed)
        batch = sample_slices(reopen_replay(run.replay, t.replay_capacity, t.seq_len, t.batch_size))
        with torch.no_grad():
            feature = agent.world_model.feature(agent.world_model.observe(batch))
            mean = agent.actor.squash_input(feature).reshape(-1, agent.actor.action_dim)
        quantiles = torch.quantile(mean, torch.tensor([0.05, 0.5, 0.95]), dim=0)
        beyond = (mean.abs() > MEAN_BOUND).float().mean(0)
        for a in range(mean.shape[1]):
            q = " / ".join(f"{v:.1f}" for v in quantiles[:, a].tolist())
            print(f"| {run.root.name} | {a} | {q} | {beyond[a]:.2f} |")


if __name__ == "__main__":
    main()
