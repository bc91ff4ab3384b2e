"""Benchmark (prints, does not assert): median wall time of one full update (world model
[+ scheduled dynamics] + actor + value: forward, backward, clip, step) at batch 16 x 50, paper
sizes, H = 15, for PhysDreamer with each dynamics slot, our Dreamer baseline, the default as
``launch.py`` builds it (what ``make run`` trains: analytic slot, 128 units, 256 imagination
starts) and the reference
Dreamer v1 built from TorchRL's own modules (``_reference_dreamer.py``), in one run; with the
FLOPs of each update (``FlopCounterMode``) and the achieved GFLOP/s against this
machine's fp32 matmul peak, measured in the same run.

    python tests/bench/bench_update.py [--threads 2] [--runs 10] [--warmup 3]
    python tests/bench/bench_update.py --presets-only --threads 1 \
        --variant "decode all=agent.model.decode_stride=1"   # what one option costs

Agents take turns (one update each, round robin) so that a machine whose speed drifts
affects all of them alike. Per phase: ``world_model`` (+ the learned slot's scheduled updates,
``dynamics``), ``actor`` (imagination and its backward), ``value``. The learned slot trains on
its schedule (every 10th update runs 50 dynamics steps): the median is the typical update,
``mean`` amortises them. Where the CPU multiplies bf16 in hardware, the default also runs
with ``learner.precision=bf16`` (autocast) as a row of its own.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from torch.utils.flop_counter import FlopCounterMode

sys.path.insert(0, str(Path(__file__).parent))
from _reference_dreamer import reference_update_fn  # noqa: E402

from physdreamer.agent import DreamerAgent, PhysDreamerAgent  # noqa: E402
from physdreamer.agent.dynamics import LearnedDynamics, load_frozen_dynamics, save_dynamics  # noqa: E402
from physdreamer.agent.dynamics.analytic import AnalyticHeronDynamics  # noqa: E402
from physdreamer.agent.learner import Learner  # noqa: E402
from physdreamer.agent.precision import bf16_supported  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
#: the rows built as ``launch.py <overrides>`` builds them (``--variant`` adds more)
PRESETS = {
    "the default": [],
    "+ exploration (disagreement)": ["agent.model.explore_scale=1.0"],
}


def synthetic_batch(batch_size: int, seq_len: int, n_beams: int = 256, seed: int = 0) -> TensorDict:
    """A replay slice ``[B, T]`` in our convention: ranges in [0.3, 20] m, x ~ N(0, 0.5^2)."""
    gen = torch.Generator().manual_seed(seed)
    shape = (batch_size, seq_len)

    def laser():
        return 0.3 + 19.7 * torch.rand(*shape, n_beams, generator=gen)

    return TensorDict(
        {
            "laser": laser(),
            "proprio": 0.5 * torch.randn(*shape, 3, generator=gen),
            "action": 2 * torch.rand(*shape, 2, generator=gen) - 1,
            "is_init": torch.zeros(*shape, 1, dtype=torch.bool),
            ("next", "laser"): laser(),
            ("next", "proprio"): 0.5 * torch.randn(*shape, 3, generator=gen),
            ("next", "reward"): torch.randn(*shape, 1, generator=gen),
            ("next", "reward_distance"): torch.randn(*shape, 1, generator=gen),
            ("next", "reward_velocity"): torch.randn(*shape, 1, generator=gen),
            ("next", "distance"): 20 * torch.rand(*shape, 1, generator=gen),
        },
        batch_size=shape,
    )


def preset_learner(overrides: list[str]) -> Learner:
    """The agent and learner of ``launch.py <overrides>`` (its config, built by
    ``physdreamer.runs.build``), at the preset's own sizes and options."""
    import physdreamer.config

    physdreamer.config.register()
    from physdreamer.runs.build import build_agent, build_learner

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=overrides)
    return build_learner(cfg, build_agent(cfg))


def make_agent(name: str, horizon: int, folder: Path) -> torch.nn.Module:
    if name == "dreamer":
        return DreamerAgent(horizon=horizon)
    slot = name.split("(")[1].rstrip(")")
    if slot == "analytic":
        dynamics = AnalyticHeronDynamics()
    else:
        dynamics = LearnedDynamics()
        if slot == "frozen":
            save_dynamics(dynamics, folder / "dynamics.pt", "heron")
            dynamics = load_frozen_dynamics(folder / "dynamics.pt")
    return PhysDreamerAgent(dynamics, horizon=horizon)


def our_update_fn(
    learner: Learner, batch_size: int, seq_len: int
) -> Callable[[], dict[str, float]]:
    """One full update of ``learner`` per call, the phases of ``Learner.update`` timed one by
    one."""
    batch = synthetic_batch(batch_size, seq_len)

    def update() -> dict[str, float]:
        times = {}
        start = time.perf_counter()
        _, latents = learner.update_world_model(batch)
        times["world_model"] = time.perf_counter() - start
        start = time.perf_counter()
        if learner.dynamics_due():
            learner.update_dynamics(lambda: batch)
        times["dynamics"] = time.perf_counter() - start
        start = time.perf_counter()
        _, trajectory = learner.update_actor(latents)
        times["actor"] = time.perf_counter() - start
        start = time.perf_counter()
        learner.update_value(trajectory)
        times["value"] = time.perf_counter() - start
        return times

    return update


def matmul_peak_gflops(threads: int, n: int = 1024, reps: int = 20) -> float:
    """fp32 matmul throughput of this machine at ``threads`` (best of 3), GFLOP/s."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    torch.mm(a, b)
    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(reps):
            torch.mm(a, b)
        best = min(best, time.perf_counter() - start)
    return 2 * n**3 * reps / best / 1e9


def update_flops(update: Callable[[], dict[str, float]]) -> float:
    """FLOPs of one call of ``update`` (``torch.utils.flop_counter``: matmuls and convs)."""
    with FlopCounterMode(display=False) as counter:
        update()
    return counter.get_total_flops()


def summarize(results: list[dict[str, float]]) -> dict[str, float]:
    """Median of each phase and of the totals, and the mean total, over timed updates."""
    totals = [sum(r.values()) for r in results]
    out = {k: statistics.median(r[k] for r in results) for k in results[0]}
    return out | {"total": statistics.median(totals), "mean": statistics.fmean(totals)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--seq", type=int, default=50)
    parser.add_argument("--horizon", type=int, default=15)
    parser.add_argument(
        "--variant", action="append", default=[], metavar="LABEL=OVERRIDES",
        help="one more row: launch.py's config with these (space-separated) overrides",
    )
    parser.add_argument(
        "--presets-only", action="store_true",
        help="only the preset and --variant rows (ratios to the first of them)",
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    sizes = dict(batch_size=args.batch, seq_len=args.seq)
    presets = dict(PRESETS)
    if bf16_supported("cpu"):
        presets["the default, bf16 autocast"] = ["learner.precision=bf16"]
    else:
        print("no bf16 row: this CPU has neither AVX-512-BF16 nor AMX")
    for variant in args.variant:
        label, _, overrides = variant.partition("=")
        presets[label] = overrides.split()
    paper = ["physdreamer(learned)", "physdreamer(frozen)", "physdreamer(analytic)", "dreamer"]
    with tempfile.TemporaryDirectory() as folder:
        updates = {}
        if not args.presets_only:
            updates["reference (TorchRL)"] = reference_update_fn(**sizes, horizon=args.horizon)
            for name in paper:
                learner = Learner(make_agent(name, args.horizon, Path(folder)))
                updates[name] = our_update_fn(learner, **sizes)
        for label, overrides in presets.items():
            updates[label] = our_update_fn(preset_learner(overrides), **sizes)
        for update in updates.values():
            for _ in range(args.warmup):
                update()
        flops = {name: update_flops(update) for name, update in updates.items()}
        peak = matmul_peak_gflops(args.threads)
        timed: dict[str, list[dict[str, float]]] = {name: [] for name in updates}
        for _ in range(args.runs):  # round robin: a machine that slows down slows every agent
            for name, update in updates.items():
                timed[name].append(update())
    results = {name: summarize(runs) for name, runs in timed.items()}
    reference = next(iter(results.values()))["total"]  # the TorchRL reference, else the default
    print(
        f"full update, batch {args.batch}x{args.seq}, paper sizes (env RSSM stoch 30 / deter 300 / "
        f"hidden 300) except the presets (their own sizes), H {args.horizon}, {args.threads} "
        f"threads, median of {args.runs} after {args.warmup} warm-up (s); fp32 matmul peak "
        f"measured in this run: {peak:.0f} GFLOP/s"
    )
    phases = ["world_model", "dynamics", "actor", "value"]
    print(
        f"{'agent':30s}{'total':>8s}{'ratio':>8s}{'mean':>8s}"
        + "".join(f"{p:>13s}" for p in phases)
        + f"{'GFLOP':>8s}{'GFLOP/s':>9s}{'of peak':>9s}"
    )
    for name, t in results.items():
        row = "".join(f"{t.get(p, float('nan')):13.3f}" for p in phases)
        rate = flops[name] / 1e9 / t["total"]
        print(
            f"{name:30s}{t['total']:8.3f}{t['total'] / reference:8.2f}{t['mean']:8.3f}{row}"
            f"{flops[name] / 1e9:8.1f}{rate:9.1f}{rate / peak:9.0%}"
        )


if __name__ == "__main__":
    main()
