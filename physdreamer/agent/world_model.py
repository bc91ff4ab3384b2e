"""The world model: environment RSSM (+ laser encoder / decoder), the dynamics slot and the
reward head; and, with no dynamics slot, the single-RSSM Dreamer baselines.

Timing (docs/design.md §4). A replay slice is a TensorDict ``[B, T]`` in TorchRL's convention: root
``laser``/``proprio`` are ``o_t``/``x_t``, ``action`` is ``a_t`` (taken after observing them),
``("next", "reward")`` is ``r_{t+1}``, ``is_init`` marks ``t`` as an episode's first step. The
filter runs over the ``K = T + 1`` observations of the slice, ``k = 0..T``:

* ``o_k, x_k`` = root ``laser, proprio`` at ``t = k`` for ``k < T``; ``("next", ...)`` at
  ``t = T - 1`` for ``k = T``;
* environment prior for ``k`` consumes ``(S_env_{k-1}, x_{k-1})`` (the baselines: ``a_{k-1}``);
  its posterior corrects with ``embed(o_k)`` (``dreamer_proprio``: ``[embed(o_k), x_k]``);
* dynamics prior for ``k`` consumes ``(S_dyn_{k-1}, a_{k-1})``, its posterior corrects with ``x_k``;
* a reset — ``k = 0`` (every slice starts from the initial latent) or ``is_init[k]`` — replaces
  ``S_{k-1}``, ``x_{k-1}`` and ``a_{k-1}`` by the initial latent and zeros;
* reward ``r_{t+1}`` is predicted from ``S_{k = t+1}`` (terms whose ``k`` is a reset are masked).

The acting policy (``policy.py``) runs the same step online: at an episode start it filters
``o_0`` from the initial latent with zero inputs, exactly as the ``k = 0`` step does here.
Latent TensorDicts use the keys ``("env" | "dyn", "state" | "belief")`` and ``"proprio"``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn

from envs.shore_following import (
    DISTANCE_REWARD_FLOOR,
    LASER_MAX_RANGE,
    REVERSING_REWARD,
    REVERSING_SPEED,
    TARGET_DISTANCE,
)
from physdreamer.agent.dynamics.base import DynamicsModel
from physdreamer.agent.heads import MSEHead
from physdreamer.agent.models import LaserDecoder, LaserEncoder, inverse_range
from physdreamer.agent.rssm import RSSM, open_loop_windows, roll_prior

ENV_INPUTS = ("proprio", "action")
REWARD_INPUTS = ("env", "env_and_dyn", "env_and_x")
X_HAT_TIMINGS = ("previous", "current")
LASER_TARGETS = ("inverse", "range")
VELOCITY_REWARDS = ("learned", "analytic")
DISTANCE_REWARDS = ("learned", "head")


def distance_reward(distance: torch.Tensor, target_distance: float) -> torch.Tensor:
    """The simulator's ``r_distance`` (``envs.shore_following.distance_reward``) in torch."""
    error = target_distance - distance
    return (2.5 * (1.0 - 0.5 * error.square())).clamp_min(DISTANCE_REWARD_FLOOR)


def velocity_reward(forward_speed: torch.Tensor, target_speed: float) -> torch.Tensor:
    """The simulator's ``r_velocity`` (``envs.shore_following.velocity_reward``) in torch:
    ``forward_speed [*B, 1]`` -> ``[*B, 1]``, differentiable."""
    reward = 1.0 - (target_speed - forward_speed).abs() / target_speed
    return torch.where(forward_speed <= REVERSING_SPEED, REVERSING_REWARD, reward)


def reward_input_dim(
    reward_input: str, env_feature: int, dyn_feature: int, proprio_dim: int
) -> int:
    """Input size of the reward head for ``reward_input`` (see :class:`WorldModel`)."""
    _check_choice("reward_input", reward_input, REWARD_INPUTS)
    extra = {"env": 0, "env_and_dyn": dyn_feature, "env_and_x": proprio_dim}[reward_input]
    return env_feature + extra


def reset_mask(batch: TensorDictBase) -> torch.Tensor:
    """``keep [B, T + 1]`` bool: False at ``k = 0`` and where ``is_init[k]`` (see module doc)."""
    batch_size, steps = batch.batch_size
    device = batch.get("proprio").device
    keep = torch.ones(batch_size, steps + 1, dtype=torch.bool, device=device)
    keep[:, 0] = False
    is_init = batch.get("is_init", None)
    if is_init is not None:
        keep[:, 1:steps] = ~is_init.reshape(batch_size, steps)[:, 1:]
    return keep


def observed_sequence(batch: TensorDictBase, key: str) -> torch.Tensor:
    """``o_k`` / ``x_k`` for ``k = 0..T``: root ``key`` then the last ``("next", key)``."""
    return torch.cat([batch.get(key), batch.get(("next", key))[:, -1:]], 1)


def previous_sequence(batch: TensorDictBase, key: str) -> torch.Tensor:
    """``u_{k-1}`` for ``k = 0..T``: zeros then root ``key`` (zeroed at resets by the filters)."""
    value = batch.get(key)
    return torch.cat([torch.zeros_like(value[:, :1]), value], 1)


class WorldModel(nn.Module):
    """Encoder, environment RSSM, laser decoder, reward head and the dynamics slot.

    ``env_input``: what the environment transition consumes ("proprio": PhysDreamer, needs a
    dynamics slot; "action": the baselines). ``embed_proprio``: append ``x`` to the laser
    embedding (``dreamer_proprio``). ``reward_input``: "env_and_dyn" (``[S_env, sg(S_dyn)]``),
    "env_and_x" (``[S_env, x]``) or "env" (baselines). ``x_hat_timing``: in imagination the
    environment transition to ``k+1`` consumes ``x_hat_k`` ("previous", the paper's Eq. 3) or
    ``x_hat_{k+1}`` ("current"); ``x_hat`` is decoded from the dynamics prior's mean.
    ``laser_target``: what the decoder reconstructs, "inverse" (``1/r - 0.5``, Dreamer v1's
    input, nearly blind to distance at 10 m) or "range" (``r / r_max``), a Gaussian of std
    ``laser_std``. ``velocity_reward``: "learned" (the reward head predicts ``r``) or
    "analytic" (the head predicts ``r_distance``; ``r_velocity`` is computed from the imagined
    ``x_hat`` with ``target_speed``, as the authors' later code does; needs a dynamics slot).
    ``distance_reward``: "learned" (by the reward head) or "head": ``distance_head`` learns the
    distance to the shore ``d`` from ``S_env`` alone (a smooth regression target, where
    ``r_distance`` has a -20 cliff), and ``r_distance`` is computed from ``d_hat``. The reward
    head learns what is left of ``r`` (``r_distance`` as a diagnostic when nothing is left).
    """

    def __init__(
        self,
        encoder: LaserEncoder,
        env_rssm: RSSM,
        laser_decoder: LaserDecoder,
        reward_head: MSEHead,
        dynamics: DynamicsModel | None,
        *,
        distance_head: MSEHead | None = None,
        action_dim: int,
        proprio_dim: int = 3,
        env_input: str = "proprio",
        embed_proprio: bool = False,
        reward_input: str = "env_and_dyn",
        x_hat_timing: str = "previous",
        laser_target: str = "inverse",
        laser_std: float = 1.0,
        velocity_reward: str = "learned",
        target_speed: float = 1.0,
        distance_reward: str = "learned",
    ) -> None:
        super().__init__()
        _check_choice("distance_reward", distance_reward, DISTANCE_REWARDS)
        if (distance_reward == "head") != (distance_head is not None):
            raise ValueError("distance_reward='head' needs a distance_head, and only it uses one")
        _check_choice("env_input", env_input, ENV_INPUTS)
        _check_choice("laser_target", laser_target, LASER_TARGETS)
        _check_choice("velocity_reward", velocity_reward, VELOCITY_REWARDS)
        if velocity_reward == "analytic" and dynamics is None:
            raise ValueError("velocity_reward='analytic' needs a dynamics slot (its x_hat)")
        if not laser_std > 0 or not target_speed > 0:
            raise ValueError(f"need laser_std > 0, target_speed > 0: {laser_std}, {target_speed}")
        _check_choice("reward_input", reward_input, REWARD_INPUTS)
        _check_choice("x_hat_timing", x_hat_timing, X_HAT_TIMINGS)
        baseline = dynamics is None
        if baseline != (env_input == "action") or baseline != (reward_input == "env"):
            raise ValueError(
                "a dynamics slot needs env_input='proprio' and a reward_input other than 'env'; "
                "without one (Dreamer baselines) use env_input='action', reward_input='env'"
            )
        self.encoder, self.env_rssm, self.laser_decoder = encoder, env_rssm, laser_decoder
        self.reward_head, self.dynamics = reward_head, dynamics
        self.action_dim, self.proprio_dim = action_dim, proprio_dim
        self.env_input, self.embed_proprio = env_input, embed_proprio
        self.reward_input, self.x_hat_timing = reward_input, x_hat_timing
        self.laser_target_kind, self.laser_std = laser_target, laser_std
        self.velocity_reward, self.target_speed = velocity_reward, target_speed
        self.distance_head = distance_head

    @property
    def env_feature_dim(self) -> int:
        return self.env_rssm.feature_dim

    @property
    def feature_dim(self) -> int:
        """Size of ``[S_env, S_dyn]``, what the actor and the value read."""
        dyn = 0 if self.dynamics is None else self.dynamics.feature_dim
        return self.env_feature_dim + dyn

    def env_model_parameters(self) -> list[nn.Parameter]:
        """Encoder, environment RSSM, laser decoder and the distance head if any (it reads
        ``S_env`` alone); not the reward head, not the slot."""
        modules = (self.encoder, self.env_rssm, self.laser_decoder)
        if self.distance_head is not None:
            modules += (self.distance_head,)
        return [p for m in modules for p in m.parameters()]

    # ---- features and reward ----------------------------------------------------------------
    def latent_parts(self, latent: TensorDictBase) -> tuple[torch.Tensor, ...]:
        """``(env state, env belief[, dyn state, dyn belief])`` of a latent TensorDict."""
        groups = ("env",) if self.dynamics is None else ("env", "dyn")
        return tuple(latent.get((g, part)) for g in groups for part in ("state", "belief"))

    def feature(self, latent: TensorDictBase) -> torch.Tensor:
        """``[S_env state, S_env belief, S_dyn state, S_dyn belief]`` ``[*B, feature_dim]``."""
        return self.parts_feature(self.latent_parts(latent))

    def parts_feature(self, parts: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """The feature of :meth:`latent_parts` ``parts``; the slot says which of ``S_dyn``
        (``DynamicsModel.feature_parts``: all of it but the randomised slot's parameters)."""
        if self.dynamics is not None:
            parts = (*parts[:2], *self.dynamics.feature_parts(*parts[2:]))
        return torch.cat(parts, -1)

    def reward_raw(self, feature: torch.Tensor, proprio: torch.Tensor | None) -> torch.Tensor:
        """The reward head's raw output (see ``heads.py``) from ``feature [*B, F]`` and, for
        ``reward_input="env_and_x"``, ``proprio [*B, X]``. In the world-model loss the dynamics
        features come from a no-grad filter, which is the ``sg(S_dyn)`` of docs/design.md §4."""
        if self.reward_input == "env_and_dyn":
            return self.reward_head(feature)
        env_feature = feature[..., : self.env_feature_dim]
        if self.reward_input == "env":
            return self.reward_head(env_feature)
        return self.reward_head(torch.cat([env_feature, proprio], -1))

    def reward_target(self, batch: TensorDictBase) -> torch.Tensor:
        """What the reward head learns ``[B, T, 1]``: ``r_{t+1}`` less its components that are
        computed (``velocity_reward``/``distance_reward``); with both computed, ``r_distance``
        (a diagnostic: imagination does not use it)."""
        key = ("next", "reward")
        if self.velocity_reward == "analytic":
            key = ("next", "reward_distance")
        elif self.distance_head is not None:
            key = ("next", "reward_velocity")
        if key not in batch.keys(True):
            raise KeyError(f"the reward options need {key} in the batch")
        return batch.get(key).reshape(*batch.batch_size, 1)

    def predict_reward(self, feature: torch.Tensor, proprio: torch.Tensor | None) -> torch.Tensor:
        """Mean reward ``[*B, 1]`` (deterministic) of latents ``feature [*B, F]`` whose decoded
        or observed proprio is ``proprio [*B, X]`` (None for the baselines)."""
        if self.distance_head is not None:
            reward = distance_reward(self.predict_distance(feature), TARGET_DISTANCE)
        else:
            reward = self.reward_head.predict(self.reward_raw(feature, proprio))
        if self.velocity_reward == "analytic":
            reward = reward + velocity_reward(proprio[..., :1], self.target_speed)
        elif self.distance_head is not None:  # the reward head learns r_velocity
            reward = reward + self.reward_head.predict(self.reward_raw(feature, proprio))
        return reward

    def distance_raw(self, feature: torch.Tensor) -> torch.Tensor:
        """The distance head's raw output from the environment part of ``feature``."""
        return self.distance_head(feature[..., : self.env_feature_dim])

    def predict_distance(self, feature: torch.Tensor) -> torch.Tensor:
        """Predicted distance to the shore ``[*B, 1]`` (m)."""
        return self.distance_head.predict(self.distance_raw(feature))

    def predict_laser(self, feature: torch.Tensor) -> torch.Tensor:
        """Mean of the laser target ``[*B, L]`` from the environment part of ``feature``."""
        return self.laser_decoder(feature[..., : self.env_feature_dim])

    def laser_target(self, laser: torch.Tensor) -> torch.Tensor:
        """What :meth:`predict_laser` reconstructs from ``laser [*B, L]`` (ranges, m)."""
        if self.laser_target_kind == "range":
            return laser / LASER_MAX_RANGE
        return inverse_range(laser, self.encoder.min_range)

    def laser_nll(self, feature: torch.Tensor, laser: torch.Tensor) -> torch.Tensor:
        """Gaussian (std ``laser_std``) NLL of the scan without its constant, ``[*B]``."""
        error = self.predict_laser(feature) - self.laser_target(laser)
        return 0.5 * (error / self.laser_std).square().sum(-1)

    # ---- filtering ------------------------------------------------------------------------
    def _embed(self, laser: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:
        embed = self.encoder(laser)
        return torch.cat([embed, proprio], -1) if self.embed_proprio else embed

    def observe(self, batch: TensorDictBase) -> TensorDict:
        """Filter both RSSMs over a replay slice ``[B, T]``; returns a TensorDict ``[B, T + 1]``
        with ``("env" | "dyn", key)`` for ``key`` in :data:`rssm.SEQUENCE_KEYS`, ``"laser"``,
        ``"proprio"`` (the observed ``o_k, x_k``), ``"env_input"`` (what the environment
        transition into ``k`` consumed) and ``"keep"``. The dynamics slot is filtered
        without gradient: it is trained separately (``DynamicsLoss``)."""
        keep = reset_mask(batch)
        laser, proprio = observed_sequence(batch, "laser"), observed_sequence(batch, "proprio")
        prev_action = previous_sequence(batch, "action")
        env_inputs = (
            previous_sequence(batch, "proprio") if self.env_input == "proprio" else prev_action
        )
        out = TensorDict(
            env=self.env_rssm.observe(self._embed(laser, proprio), env_inputs, keep),
            laser=laser,
            proprio=proprio,
            env_input=env_inputs,
            keep=keep,
            batch_size=keep.shape,
        )
        if self.dynamics is not None:
            with torch.no_grad():
                out["dyn"] = self.dynamics.filter(proprio, prev_action, keep)
        return out

    def open_loop_env(
        self, latents: TensorDictBase, steps: int, stride: int = 1, sample: bool = True
    ) -> tuple[torch.Tensor, ...]:
        """The environment prior rolled ``steps`` steps open loop from the filtered latents
        ``k = 0, stride, .. <= T - steps`` of ``latents [B, T + 1]`` (:meth:`observe`), driven by
        the observed inputs, as imagination with an exact physics engine would be. Returns the
        features of latents ``k + 1 .. k + steps``, ``[B, S, steps, F_env]`` (``S`` starts),
        and ``valid`` (no episode start in the window) ``[B, S, steps]``. ``sample``: each
        prior state is a sample, or (False) the prior's mean."""
        env = latents["env"]
        state, belief, inputs, valid = open_loop_windows(
            env["state"], env["belief"], latents["env_input"], latents["keep"], steps, stride
        )
        states, beliefs = roll_prior(self.env_rssm, state, belief, inputs, sample)
        return torch.cat([states, beliefs], -1).reshape(*valid.shape, -1), valid

    def initial_recurrent(self, batch_shape: torch.Size, device=None) -> TensorDict:
        """The online filter's state before an episode: initial latents and zero previous
        ``"action"``/``"proprio"``."""
        state, belief = self.env_rssm.initial(batch_shape, device)
        out = TensorDict(
            env=dict(state=state, belief=belief), batch_size=batch_shape, device=device
        )
        if self.dynamics is not None:
            state, belief = self.dynamics.initial(batch_shape, device)
            out["dyn"] = dict(state=state, belief=belief)
        out["action"] = torch.zeros(*batch_shape, self.action_dim, device=device)
        out["proprio"] = torch.zeros(*batch_shape, self.proprio_dim, device=device)
        return out

    def filter_step(
        self,
        recurrent: TensorDictBase,
        laser: torch.Tensor,
        proprio: torch.Tensor,
        is_init: torch.Tensor,
    ) -> TensorDict:
        """One online filter step (step ``k`` of :meth:`observe`). ``recurrent`` (layout of
        :meth:`initial_recurrent`) holds ``S_{k-1}`` and the previous action and proprio;
        ``laser [*B, L]``, ``proprio [*B, X]``, ``is_init [*B, 1]``. Returns the latent ``S_k``
        (``"env"``, ``"dyn"``)."""
        batch_shape = recurrent.batch_size
        initial = self.initial_recurrent(batch_shape, recurrent.device)
        recurrent = initial.where(is_init.reshape(batch_shape), recurrent)
        _, _, _, belief = self.env_rssm.prior_step(
            recurrent.get(("env", "state")),
            recurrent.get(("env", "belief")),
            recurrent.get(self.env_input),
        )
        _, _, state = self.env_rssm.posterior_step(belief, self._embed(laser, proprio))
        out = TensorDict(env=dict(state=state, belief=belief), batch_size=batch_shape)
        if self.dynamics is not None:
            _, _, _, dyn_belief = self.dynamics.prior_step(
                recurrent.get(("dyn", "state")),
                recurrent.get(("dyn", "belief")),
                recurrent.get("action"),
            )
            _, _, dyn_state = self.dynamics.posterior_step(dyn_belief, proprio)
            out["dyn"] = dict(state=dyn_state, belief=dyn_belief)
        return out

    # ---- imagination ----------------------------------------------------------------------
    def imagine_step(
        self,
        latent: tuple[torch.Tensor, ...],
        x_hat: torch.Tensor | None,
        action: torch.Tensor,
        env_noise: torch.Tensor,
    ) -> tuple[tuple[torch.Tensor, ...], torch.Tensor | None]:
        """One imagined step: the dynamics prior with ``action [N, A]`` is the physics engine,
        the environment prior the renderer. ``latent`` = :meth:`latent_parts`; ``x_hat [N, X]``
        decoded for the current latent (None for the baselines); ``env_noise [N, stoch]``.
        Returns the next latent and its ``x_hat``."""
        env_state, env_belief = latent[:2]
        if self.dynamics is None:
            _, _, env_state, env_belief = self.env_rssm.prior_step(
                env_state, env_belief, action, env_noise
            )
            return (env_state, env_belief), None
        dyn_mean, _, dyn_state, dyn_belief = self.dynamics.prior_step(*latent[2:], action)
        next_x_hat = self.dynamics.decode(dyn_mean, dyn_belief)
        env_in = x_hat if self.x_hat_timing == "previous" else next_x_hat
        _, _, env_state, env_belief = self.env_rssm.prior_step(
            env_state, env_belief, env_in, env_noise
        )
        return (env_state, env_belief, dyn_state, dyn_belief), next_x_hat


def _check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}")
