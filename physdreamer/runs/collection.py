"""Collecting experience: one TorchRL collector per episode, random (or held random, or the
scripted controller's demonstrations) during the prefill, then the agent's exploring policy."""

from __future__ import annotations

from functools import partial

from omegaconf import DictConfig
from tensordict import TensorDictBase
from torchrl.collectors import Collector

from physdreamer.agent.policy import RECURRENT
from physdreamer.config import EPISODE_STEPS
from physdreamer.runs.environment import make_env, scripted_policy

RECURRENT_KEYS = (RECURRENT, ("next", RECURRENT))  # the policy's filter state: not data


def make_collector(cfg: DictConfig, agent, counters: dict) -> Collector:
    """TorchRL collector of the next episode (per env), from where ``counters`` stand: random
    during the prefill, then the agent's exploring policy. One collector per episode, its env
    seeded with ``seed + episodes``, so an episode is the same whether or not the run was
    resumed before it. With ``train.prefill_hold > 1`` the prefill's uniform random actions are
    each held that many steps (so the robot moves, not only jitters); ``train.prefill_policy=
    mixed`` (learning with demonstrations) prefills with the scripted controller, half of its
    segments a held random action, as ``pretrain.policy=mixed`` does."""
    env_fn = partial(
        make_env,
        cfg.robot,
        cfg.perturbation,
        seed=cfg.seed + counters["episodes"],
        num_envs=cfg.collector.num_envs,
        transforms=(agent.primer(),),
        peninsula_share=cfg.train.peninsula_share,
        spawn_reversed_share=cfg.train.spawn_reversed_share,
    )
    frames = EPISODE_STEPS * cfg.collector.num_envs
    random = cfg.train.prefill_episodes * EPISODE_STEPS > counters["env_steps"]
    mixed = random and cfg.train.prefill_policy == "mixed"
    held = random and (cfg.train.prefill_hold > 1 or mixed)
    policy = agent.policy(explore=True)
    if held:  # the controller with every (mixed: every other) segment a held random action
        segment = {"segment": cfg.train.prefill_hold} if cfg.train.prefill_hold > 1 else {}
        policy = scripted_policy(
            cfg.robot, random_segments=0.5 if mixed else 1.0,
            seed=cfg.seed + counters["episodes"], hold=cfg.agent.model.action_repeat, **segment,
        )
    return Collector(
        env_fn,
        policy,
        frames_per_batch=frames,
        total_frames=frames,
        init_random_frames=frames if random and not held else 0,
        backend="direct",
    )


def collection_metrics(batch: TensorDictBase) -> dict[str, float]:
    """The collected steps' mean rewards (``collect/*``): how the exploring policy (or the
    prefill) does in training, beside the evaluations."""
    return {
        f"collect/{key}": batch["next", key].mean().item()
        for key in ("reward_distance", "reward_velocity")
    }


#: how an agent step reduces the ``("next", ...)`` values of its env steps (others: the last's)
REDUCED_KEYS = {"reward": "mean", "reward_distance": "mean", "reward_velocity": "mean",
                "collision": "amax"}


def agent_steps(batch: TensorDictBase, action_repeat: int) -> TensorDictBase:
    """The collected env steps ``[*E, T]`` as the agent's steps ``[*E, T / k]`` for an action
    repeat of k: the root keys of each decision step (its observation and the action held for k
    steps) and the ``("next", ...)`` keys of the last of its k steps (the next decision's
    observation, the end flags), except ``REDUCED_KEYS``: the rewards are the mean over the k
    steps (so they keep their per-step scale), a collision is one in any of them. Episodes start
    at a decision (every collector starts at a reset); T must be a multiple of k. k = 1 returns
    ``batch``."""
    if action_repeat == 1:
        return batch
    time, steps = batch.ndim - 1, batch.shape[-1]
    if steps % action_repeat:
        raise ValueError(f"{steps} steps are not a multiple of action_repeat={action_repeat}")
    out = batch[..., ::action_repeat].exclude("next")
    nxt = batch.get("next")[..., action_repeat - 1 :: action_repeat].clone()
    for key, reduce in REDUCED_KEYS.items():
        if key in nxt.keys():
            grouped = batch.get(("next", key)).unflatten(time, (-1, action_repeat))
            nxt.set(key, getattr(grouped.float(), reduce)(time + 1).to(nxt.get(key).dtype))
    out.set("next", nxt)
    return out
