"""Evaluation protocol (docs/design.md §7): N episodes on the evaluation lake, actor mode, spawned
on the follow line without lateral offset; statistics over every step after a warm-up."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type

from envs.lidar import beam_angles
from envs.shore_following import LASER_FOV, LASER_MAX_RANGE
from physdreamer.results.folders import COMPONENTS
from physdreamer.runs.environment import make_env
from physdreamer.runs.run import Run
from physdreamer.runs.runtime import torch_threads


def rollout_episodes(
    env: EnvBase, policy: TensorDictModuleBase, episodes: int, max_steps: int
) -> TensorDict:
    """``episodes`` deterministic-mode rollouts, stacked ``[episodes, max_steps]``."""
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        runs = [
            env.rollout(max_steps, policy, break_when_any_done=False, auto_cast_to_device=True)
            for _ in range(episodes)
        ]
    return torch.stack([r.reshape(-1) for r in runs]).cpu()


def episode_arrays(rollout: TensorDict, target_distance: float = 10.0) -> dict[str, np.ndarray]:
    """Per-step arrays ``[episodes, T]`` (pose ``[episodes, T, 3]``) of a stacked rollout;
    ``shore_bearing``: the nearest laser return's body-frame angle (rad, < 0 on the right; NaN
    with no return in range)."""
    nxt = rollout["next"]
    arrays = {k: nxt[k].squeeze(-1).numpy() for k in COMPONENTS}
    arrays["distance"] = nxt["distance"].numpy()
    arrays["distance_error"] = np.abs(arrays["distance"] - target_distance)
    arrays["collision"] = nxt["collision"].numpy()
    arrays["pose"] = nxt["pose"].numpy()
    arrays["proprio"] = nxt["proprio"].numpy()
    arrays["action"] = rollout["action"].numpy()
    laser = nxt["laser"].numpy()
    bearing = beam_angles(laser.shape[-1], LASER_FOV)[laser.argmin(-1)]
    arrays["shore_bearing"] = np.where(laser.min(-1) < LASER_MAX_RANGE, bearing, np.nan)
    return arrays


def summarize(arrays: dict[str, np.ndarray], warmup: int) -> dict[str, float]:
    """Mean, std, q10, q90 of each reward component over steps after ``warmup`` (``arrays``:
    ``[episodes, steps]``) and its worst episode's mean (one spawn that fails, e.g. at the
    hairpin, shows there where the mean blurs it); mean |distance error|, mean forward speed,
    mean |yaw rate| (high with a low speed: spinning in place), collision steps, and the share
    of steps with the nearest shore on the right, the spawn's way round (an agent that turns
    round at the spawn follows the shore on its left: near 0)."""
    out = {}
    for k in COMPONENTS:
        episodes = arrays[k][:, warmup:]
        v = episodes.ravel()
        out |= {
            f"{k}_mean": v.mean(),
            f"{k}_std": v.std(),
            f"{k}_q10": np.quantile(v, 0.1),
            f"{k}_q90": np.quantile(v, 0.9),
            f"{k}_worst": episodes.mean(1).min(),
        }
    out["distance_error_mean"] = arrays["distance_error"][:, warmup:].mean()
    out["forward_speed_mean"] = arrays["proprio"][:, warmup:, 0].mean()
    out["yaw_rate_abs_mean"] = np.abs(arrays["proprio"][:, warmup:, 2]).mean()
    out["collisions"] = arrays["collision"].sum()
    bearing = arrays["shore_bearing"][:, warmup:]
    seen = np.isfinite(bearing)
    out["shore_right_share"] = (bearing[seen] < 0).mean() if seen.any() else np.nan
    return {k: float(v) for k, v in out.items()}


def evaluate(
    env: EnvBase,
    policy: TensorDictModuleBase,
    *,
    episodes: int,
    max_steps: int,
    warmup: int,
    save_to: str | Path | None = None,
) -> dict[str, float]:
    """Run the protocol; optionally save the per-step arrays as ``.npz``; return the summary."""
    arrays = episode_arrays(rollout_episodes(env, policy, episodes, max_steps))
    if save_to is not None:
        save_to = Path(save_to)
        save_to.parent.mkdir(parents=True, exist_ok=True)
        partial = save_to.with_name(f".{save_to.name}.tmp")
        with partial.open("wb") as file:
            np.savez_compressed(file, **arrays)
        partial.replace(save_to)  # a killed evaluation leaves no truncated .npz
    return summarize(arrays, min(warmup, max_steps - 1))


def evaluation_env(cfg: DictConfig, agent, seed: int, **overrides):
    """The evaluation condition: eval lake, no spawn offset, this run's perturbation;
    ``overrides``: further env kwargs (e.g. ``spawn_before_turn``)."""
    return make_env(
        cfg.robot,
        cfg.perturbation,
        lake=cfg.eval.lake,
        seed=seed,
        transforms=(agent.primer(),),
        **({"spawn_lateral": 0.0} | overrides),
    )


def evaluate_agent(
    cfg: DictConfig, agent, seed: int, save_to: str | Path | None = None, **overrides
) -> dict[str, float]:
    """``cfg.eval``'s protocol for ``agent``'s mode on :func:`evaluation_env` (one thread);
    the summary of :func:`summarize`, the per-step arrays saved to ``save_to`` if given."""
    env = evaluation_env(cfg, agent, seed, **overrides)
    with torch_threads(1):
        stats = evaluate(
            env,
            agent.policy(explore=False),
            episodes=cfg.eval.episodes,
            max_steps=cfg.eval.max_steps,
            warmup=cfg.eval.warmup,
            save_to=save_to,
        )
    env.close()
    return stats


def run_evaluation(
    cfg: DictConfig, agent, run: Run, tag: str, seed: int, **overrides
) -> dict[str, float]:
    """:func:`evaluate_agent`, saved as ``eval/<tag>.npz``, its keys as ``eval/<key>``."""
    stats = evaluate_agent(cfg, agent, seed, save_to=run.evals / f"{tag}.npz", **overrides)
    return {f"eval/{k}": v for k, v in stats.items()}
