"""Fig. 2 in numbers: open-loop proprio prediction of each dynamics slot against constant velocity.

For each robot: collect ``--train-steps`` of ``--train-policy`` data, pretrain a learned dynamics
model per KL variant (``mode=pretrain_dynamics``'s code), then filter ``observed`` = 5 steps and
predict 45 open-loop on fresh slices of *other* policies on unseen random lakes
(``physdreamer.runs.prediction``, which ``mode=report`` uses too). Prints the mean absolute error of
u, v, r per model and test policy, next to constant velocity (the last observed x held) and the
ratio model / constant (the goal: <= 0.5 on each component; nan where constant velocity itself
errs by < 0.01, e.g. the Husky's lateral velocity, always 0).

    python tests/bench/dynamics_prediction.py --robots heron husky --updates 3000
"""

from __future__ import annotations

import argparse
import copy
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from hydra import compose, initialize_config_dir  # noqa: E402
from hydra.utils import instantiate  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

import physdreamer.config  # noqa: E402

physdreamer.config.register()
from physdreamer.agent.dynamics.analytic import analytic_dynamics  # noqa: E402
from physdreamer.agent.learner import pretrain_dynamics  # noqa: E402
from physdreamer.agent.losses import KLOptions  # noqa: E402
from physdreamer.runs.prediction import fresh_sequences, prediction_errors  # noqa: E402
from physdreamer.runs.pretrain import collect, dynamics_kl, weight_average  # noqa: E402
from physdreamer.runs.replay import sample_slices  # noqa: E402

TEST_POLICIES = ("scripted", "noisy", "random")


def config(robot: str, policy: str, seed: int, overrides: Sequence[str] = ()):
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        return compose("config", overrides=[
            f"robot={robot}", "dynamics=learned", f"pretrain.policy={policy}", f"seed={seed}",
            "progress=false", *overrides,
        ])


def pretrained(
    cfg: DictConfig, kl: KLOptions, train: Any, seed: int, label: str, args: argparse.Namespace
) -> dict:
    """``label``'s learned dynamics pretrained from init seed ``seed`` on ``train``; with
    ``--report-at`` / ``--ema`` also its snapshots and weight averages, each labelled."""
    torch.manual_seed(seed)
    dynamics = instantiate(cfg.dynamics.model)
    averages = {d: weight_average(dynamics, d) for d in args.ema}
    models = {}

    def on_update(n: int) -> None:
        for average in averages.values():
            average.update_parameters(dynamics)
        if n in args.report_at or n == args.updates:
            name = label + (f", {n} updates" if args.report_at else "")
            models[name] = copy.deepcopy(dynamics)
            for decay, average in averages.items():
                models[f"{name}, EMA {decay}"] = copy.deepcopy(average.module)

    start = time.perf_counter()
    pretrain_dynamics(dynamics, lambda: sample_slices(train), args.updates, lr=cfg.dynamics.lr,
                      progress=False, kl=kl, overshoot=cfg.dynamics.overshoot,
                      on_update=on_update)
    print(f"[bench] {cfg.robot.name} {label}: {args.updates} updates in "
          f"{time.perf_counter() - start:.0f} s", file=sys.stderr, flush=True)
    return models


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--robots", nargs="+", default=["heron", "husky"])
    parser.add_argument("--train-policy", default="mixed")
    parser.add_argument("--train-noise", type=float, default=0.0,
                        help="pretrain.action_noise of the training data (its scripted steps)")
    parser.add_argument("--train-steps", type=int, default=20_000)
    parser.add_argument("--updates", type=int, default=3000)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--settings", nargs="+", default=[""],
                        help="sets of overrides of dynamics.* (one quoted string each, e.g. "
                             "'dynamics.lr=1e-3 dynamics.model.proprio_std=0.3') to train each "
                             "KL variant with; '' is conf/dynamics/learned.yaml")
    parser.add_argument("--variants", nargs="+", default=["v1", "preset", "no_free_nats"],
                        help="KL variants: v1, preset, no_free_nats")
    parser.add_argument("--init-seeds", type=int, nargs="+", default=[0],
                        help="torch seeds of the models' initialisation and slice draws")
    parser.add_argument("--report-at", type=int, nargs="+", default=[],
                        help="also score each model after these update counts (< --updates)")
    parser.add_argument("--ema", type=float, nargs="+", default=[],
                        help="also score an exponential moving average of the weights with "
                             "these decays (pretrain.weight_average), at every scored count")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    scratch = Path(tempfile.mkdtemp())
    variants = {
        "v1": ("v1 (1.5 nats on the batch mean)", KLOptions(1.5, "batch_mean")),
        "preset": ("preset (agent config)", None),
        "no_free_nats": ("no free nats, balance 0.8", KLOptions(0.0, "batch_mean", 0.8)),
    }
    runs = [
        (v, settings.split(), seed)
        for v in args.variants for settings in args.settings for seed in args.init_seeds
    ]
    print("| robot | model | test data | u | v | r | constant u | v | r | ratio u | v | r |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for robot in args.robots:
        cfg = config(robot, args.train_policy, 0, [f"pretrain.action_noise={args.train_noise}"])
        train = collect(cfg, scratch / f"{robot}_train", args.train_steps, 16, 50)
        tests = {
            policy: fresh_sequences(cfg, policy, scratch / f"{robot}_{policy}", sequences=64,
                                    steps=3200)
            for policy in TEST_POLICIES
        }
        models = {"analytic": analytic_dynamics(robot)}
        for variant, overrides, seed in runs:
            noise = [f"trained on {args.train_policy} + N(0, {args.train_noise})"] * bool(
                args.train_noise
            )
            name = ", ".join([variants[variant][0], *noise, *overrides])
            name += f" (seed {seed})" if len(args.init_seeds) > 1 else ""
            kl, cfg = variants[variant][1], config(robot, args.train_policy, 0, overrides)
            models |= pretrained(cfg, kl or dynamics_kl(cfg.agent.model), train, seed,
                                 f"learned, {name}", args)
        for name, model in models.items():
            for policy, batch in tests.items():
                e = prediction_errors(model, batch)
                print(f"| {robot} | {name} | {policy} | "
                      + " | ".join(f"{e[f'model_{c}']:.3f}" for c in "uvr") + " | "
                      + " | ".join(f"{e[f'constant_{c}']:.3f}" for c in "uvr") + " | "
                      + " | ".join(f"{e[f'ratio_{c}']:.2f}" for c in "uvr") + " |", flush=True)


if __name__ == "__main__":
    main()
