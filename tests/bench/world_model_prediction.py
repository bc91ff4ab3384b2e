"""Does the environment model predict what imagination needs? A cheap proxy for the learner.

Trains world models only (encoder, environment RSSM, decoder, reward head; the analytic slot)
on a fixed replay folder, one per variant of agent options, then measures on held-out slices:
the raw environment KL, and the open-loop error of the reward head's ``r_distance`` along the
environment prior driven by the true velocities (what imagination with an exact physics
engine sees; prior samples, as the agent imagines), 1..H steps after
``observed`` filtered steps, against the trivial prediction "the last observed r_distance"
and against the filter's own (posterior) error; with a distance
head, the same three for the distance itself (m), and the prior's and posterior's distance error
near the line (true distance within 2 m of the target: where a competent policy must hold it).

``--hairpin``: each variant also on the scripted controller's path from the evaluation lake's
hairpin (the first evaluation spawn of run seed 1), a shore no training lake is as sharp as.

    python tests/bench/world_model_prediction.py --replay outputs/<run>/replay --updates 600 \\
        --variant preset= --variant laser_std_1=laser_std=1.0 [--hairpin]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from hydra import compose, initialize_config_dir  # noqa: E402

import physdreamer.config  # noqa: E402

physdreamer.config.register()
from physdreamer.agent.learner import Learner  # noqa: E402
from physdreamer.agent.losses import gaussian_kl  # noqa: E402
from physdreamer.agent.world_model import TARGET_DISTANCE, distance_reward  # noqa: E402
from physdreamer.config import run_folder_config  # noqa: E402
from physdreamer.runs.build import build_agent  # noqa: E402
from physdreamer.runs.checkpoint import load_checkpoint  # noqa: E402
from physdreamer.runs.replay import reopen_replay, sample_slices  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from imagined_returns import evaluation_slices  # noqa: E402

HAIRPIN_SEED = 1  # the run seed whose first evaluation episode starts at the hairpin


def r_distance(model, feature: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """The model's ``r_distance`` ``[B]``: from its distance head, or its reward head (which
    learns r_distance when r_velocity is analytic)."""
    if model.distance_head is not None:
        return distance_reward(model.predict_distance(feature), TARGET_DISTANCE).squeeze(-1)
    return model.reward_head.predict(model.reward_raw(feature, x)).squeeze(-1)


def open_loop_reward_errors(agent, batch, observed: int, horizon: int) -> dict[str, float]:
    """Mean |r_distance error| of the prior rollout, the constant baseline and the posterior,
    over steps ``observed + 1 .. observed + horizon`` of ``batch [B, T]``; raw env KL."""
    model = agent.world_model
    with torch.no_grad():
        latents = model.observe(batch)
        env, dyn = latents["env"], latents["dyn"]
        target = batch.get(("next", "reward_distance")).reshape(*batch.batch_size)  # r at k = t+1
        x = latents["proprio"]
        state, belief = env["state"][:, observed], env["belief"][:, observed]
        distance = batch.get(("next", "distance")).reshape(*batch.batch_size)
        prior_errors, constant_errors, post_errors = [], [], []
        d_prior, d_post, d_constant, near, d_prior_near, d_post_near = [], [], [], [], [], []
        last, last_d = target[:, observed - 1], distance[:, observed - 1]
        for k in range(observed + 1, observed + horizon + 1):
            _, _, state, belief = model.env_rssm.prior_step(state, belief, x[:, k - 1])  # sampled
            feature = torch.cat([state, belief, dyn["state"][:, k], dyn["belief"][:, k]], -1)
            posterior = model.feature(latents[:, k])
            prior = r_distance(model, feature, x[:, k])
            post = r_distance(model, posterior, x[:, k])
            truth = target[:, k - 1]
            prior_errors.append((prior - truth).abs().mean())
            post_errors.append((post - truth).abs().mean())
            constant_errors.append((last - truth).abs().mean())
            if model.distance_head is not None:
                d_true = distance[:, k - 1]
                prior_d = (model.predict_distance(feature).squeeze(-1) - d_true).abs()
                post_d = (model.predict_distance(posterior).squeeze(-1) - d_true).abs()
                d_prior.append(prior_d.mean())
                d_post.append(post_d.mean())
                d_constant.append((last_d - d_true).abs().mean())
                near.append((d_true - TARGET_DISTANCE).abs() < 2.0)
                d_prior_near.append(prior_d)
                d_post_near.append(post_d)
        kl = gaussian_kl(env["post_mean"], env["post_std"], env["prior_mean"], env["prior_std"])
    mask = torch.stack(near) if near else None

    def near_line(errors: list[torch.Tensor]) -> float:
        if mask is None or not mask.any():
            return float("nan")
        return torch.stack(errors)[mask].mean().item()

    return dict(
        kl_env=kl.mean().item(),
        prior=torch.stack(prior_errors).mean().item(),
        prior_last=prior_errors[-1].item(),
        constant=torch.stack(constant_errors).mean().item(),
        posterior=torch.stack(post_errors).mean().item(),
        d_prior=torch.stack(d_prior).mean().item() if d_prior else float("nan"),
        d_constant=torch.stack(d_constant).mean().item() if d_constant else float("nan"),
        d_posterior=torch.stack(d_post).mean().item() if d_post else float("nan"),
        d_prior_near=near_line(d_prior_near),
        d_posterior_near=near_line(d_post_near),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--replay", type=Path, required=True)
    parser.add_argument("--variant", action="append", default=[], help="name=agent.model overrides")
    parser.add_argument("--updates", type=int, default=600)
    parser.add_argument("--report-every", type=int, default=10**9, help="also measure every N")
    parser.add_argument("--observed", type=int, default=5)
    parser.add_argument("--horizon", type=int, default=15)
    parser.add_argument("--capacity", type=int, default=1_000_000)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--model-lr", type=float, default=6e-4)
    parser.add_argument("--run", type=Path, help="also measure a run folder's checkpoint")
    parser.add_argument("--hairpin", action="store_true",
                        help="also measure along the scripted controller's path at the hairpin")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    scratch = Path(tempfile.mkdtemp()) / "replay"
    shutil.copytree(args.replay, scratch)  # reopening marks its last step: work on a copy
    replay = reopen_replay(scratch, args.capacity, 50, 16)
    torch.manual_seed(123)
    held_out = [sample_slices(replay) for _ in range(4)]
    print("| variant | updates | s/update | kl_env | r_dist error: prior (mean over H) | at H "
          "| constant | posterior | d error (m): prior | constant | posterior "
          "| near the line: prior | posterior |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    if args.run:
        cfg = run_folder_config(args.run)
        agent = build_agent(cfg)
        counters = load_checkpoint(args.run / "checkpoint.pt", modules={"agent": agent},
                                   restore_rng=False)["counters"]
        errors = [open_loop_reward_errors(agent, b, args.observed, args.horizon) for b in held_out]
        report(f"{args.run.name} (checkpoint)", counters.get("env_steps", 0), float("nan"), errors)
    for variant in args.variant or ([] if args.run else ["preset="]):
        name, overrides = variant.split("=", 1)
        with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
            cfg = compose("config", overrides=[f"agent.model.{o}" for o in overrides.split()])
        torch.manual_seed(0)
        agent = build_agent(cfg)
        learner = Learner(agent, model_lr=args.model_lr)
        start = time.perf_counter()
        for update in range(1, args.updates + 1):
            learner.update_world_model(sample_slices(replay))
            if update % args.report_every == 0 or update == args.updates:
                seconds = (time.perf_counter() - start) / update
                errors = [open_loop_reward_errors(agent, b, args.observed, args.horizon)
                          for b in held_out]
                report(name, update, seconds, errors)
                if args.hairpin:
                    # the first 500-step episode from seed 1's spawns, at the hairpin
                    path = evaluation_slices(cfg, agent, "scripted", 2, 50, seed=HAIRPIN_SEED)
                    errors = [open_loop_reward_errors(agent, path, args.observed, args.horizon)]
                    report(f"{name} (hairpin path)", update, seconds, errors)


def report(name: str, updates: int, seconds: float, errors: list[dict[str, float]]) -> None:
    mean = {k: sum(e[k] for e in errors) / len(errors) for k in errors[0]}
    print(f"| {name} | {updates} | {seconds:.3f} | {mean['kl_env']:.2f} | "
          f"{mean['prior']:.3f} | {mean['prior_last']:.3f} | {mean['constant']:.3f} | "
          f"{mean['posterior']:.3f} | {mean['d_prior']:.3f} | {mean['d_constant']:.3f} | "
          f"{mean['d_posterior']:.3f} | {mean['d_prior_near']:.3f} | "
          f"{mean['d_posterior_near']:.3f} |", flush=True)


if __name__ == "__main__":
    main()
