"""Which distance head reads the distance where the replay has little data (prints, asserts
nothing): on a trained run's frozen world model, fresh heads of each kind learn the distance to
the shore from the environment posteriors of the run's replay; then they, and the run's own
head, read it on held-out replay slices and along the scripted controller's path on the
evaluation lake (cruising on the line, where a from-scratch replay holds 2-3 % of its steps),
from the filtered posterior and from imagination (the prior, ``horizon`` decisions open loop on
the controller's actions from decisions 8, 16 and 24). The controller only chooses where to
look; nothing is trained on its path.

    python tests/bench/distance_head_probe.py outputs/<run> [--updates 800]
        [--kinds twohot_linear mse]

Per head and set of states: the mean |d_hat - d| (m) and the mean r_distance it implies next
to the true one; imagination reads r_distance this way, so a head that is right on the replay
but wrong on the path makes the actor prefer what the replay holds.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from imagined_returns import evaluation_slices  # noqa: E402

from physdreamer.agent.heads import HEADS, make_head  # noqa: E402
from physdreamer.agent.imagination import imagination_start  # noqa: E402
from physdreamer.agent.world_model import TARGET_DISTANCE, distance_reward  # noqa: E402
from physdreamer.config import run_folder_config  # noqa: E402
from physdreamer.results.folders import effective_config  # noqa: E402
from physdreamer.runs.build import build_agent, checkpoint_meta  # noqa: E402
from physdreamer.runs.checkpoint import load_checkpoint  # noqa: E402
from physdreamer.runs.replay import reopen_replay, sample_slices  # noqa: E402
from physdreamer.runs.run import Run  # noqa: E402

SETTLED = 8  # decisions after which the filter has settled: the posterior reads start there
STARTS = (8, 16, 24)


def posterior_reads(model, batch, latents) -> tuple[torch.Tensor, torch.Tensor]:
    """Filtered features ``[N, F]`` (from decision :data:`SETTLED` on) and the true distances
    ``[N]`` of ``batch [B, T]``, whose filtered ``latents [B, T + 1]`` are given."""
    features = model.feature(latents)[:, 1:]
    return (features[:, SETTLED:].flatten(0, 1),
            batch.get(("next", "distance"))[:, SETTLED:].reshape(-1))


def imagined_reads(model, batch, latents, horizon: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Prior features ``[N, F]`` ``horizon`` decisions open loop on the slice's own actions from
    each of :data:`STARTS` (the environment prior sampled, as imagination does), and the true
    distances ``[N]`` there."""
    features, truths = [], []
    for t0 in STARTS:
        parts, x_hat = imagination_start(latents[:, t0], model)
        for h in range(horizon):
            noise = torch.randn(parts[0].shape[0], model.env_rssm.state_dim)
            parts, x_hat = model.imagine_step(parts, x_hat, batch.get("action")[:, t0 + h], noise)
            features.append(model.parts_feature(parts))
            truths.append(batch.get(("next", "distance"))[:, t0 + h].reshape(-1))
    return torch.cat(features), torch.cat(truths)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--updates", type=int, default=800, help="fresh heads' Adam steps")
    parser.add_argument("--kinds", nargs="+", default=["twohot_linear", "mse"], choices=HEADS)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.manual_seed(args.seed)
    run = Run(args.run_dir)
    cfg = effective_config(run_folder_config(run.root))
    agent = build_agent(cfg)
    load_checkpoint(run.checkpoint, modules={"agent": agent}, expected_meta=checkpoint_meta(cfg),
                    restore_rng=False)
    model = agent.world_model
    if model.distance_head is None:
        raise SystemExit(f"{args.run_dir}: this run has no distance head (distance_reward=head)")
    scratch = Path(tempfile.mkdtemp()) / "replay"
    shutil.copytree(run.root / "replay", scratch)  # reopening marks its last step: a copy
    replay = reopen_replay(scratch, cfg.train.replay_capacity, cfg.train.seq_len,
                           cfg.train.batch_size)
    width = model.env_feature_dim
    sizes = cfg.agent.model
    heads = {f"fresh {kind}": make_head(kind, width, sizes.reward_layers, sizes.reward_units)
             for kind in args.kinds}
    optimiser = torch.optim.Adam([p for h in heads.values() for p in h.parameters()], 1e-3)
    for _ in range(args.updates):
        with torch.no_grad():
            batch = sample_slices(replay)
            features, truth = posterior_reads(model, batch, model.observe(batch))
        inputs = features[:, :width]
        loss = sum(h.nll(h(inputs), truth[:, None]).mean() for h in heads.values())
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    readers = {"own head": model.predict_distance}
    readers |= {name: (lambda f, h=h: h.predict(h(f[:, :width]))) for name, h in heads.items()}
    with torch.no_grad():
        held_out = sample_slices(replay)
        path = evaluation_slices(cfg, agent, "scripted")
        path_latents = model.observe(path)
        sets = {
            "replay, posterior": posterior_reads(model, held_out, model.observe(held_out)),
            "on-line path, posterior": posterior_reads(model, path, path_latents),
            f"on-line path, imagined {agent.horizon}": imagined_reads(
                model, path, path_latents, agent.horizon
            ),
        }
        print(f"{args.run_dir} (fresh heads: {args.updates} updates on its replay)")
        print(f"{'states':28s} {'head':22s} {'|d_hat - d| (m)':>16s} {'r_distance':>11s} "
              f"{'true':>7s}")
        for label, (features, truth) in sets.items():
            true_r = distance_reward(truth, TARGET_DISTANCE).mean()
            for name, read in readers.items():
                d_hat = read(features).squeeze(-1)
                r_hat = distance_reward(d_hat, TARGET_DISTANCE).mean()
                print(f"{label:28s} {name:22s} {(d_hat - truth).abs().mean():16.2f} "
                      f"{r_hat:11.2f} {true_r:7.2f}")


if __name__ == "__main__":
    main()
