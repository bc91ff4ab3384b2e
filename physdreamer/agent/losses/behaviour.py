"""The behaviour's objectives: the actor's (Dreamer v1 lambda-returns through imagination,
:class:`ActorLoss`) and the value's regression on the imagined returns (:class:`ValueLoss`)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives import LossModule

from physdreamer.agent.exploration import Disagreement
from physdreamer.agent.heads import MSEHead
from physdreamer.agent.imagination import imagine
from physdreamer.agent.losses.terms import PercentileScale, lambda_return, parameters_held_out
from physdreamer.agent.world_model import WorldModel

#: ``|m|`` beyond which the actor's pre-tanh mean is penalised (``ActorLoss.mean_penalty``)
MEAN_BOUND = 2.0


class ActorLoss(LossModule):
    """Actor objective through imagined trajectories: ``-mean(discount * R_lambda / S) -
    entropy_scale * mean(discount * H[pi])`` (Dreamer v1: ``S = 1``, no entropy term).

    Starts: every posterior latent ``k = 1..T`` of the world-model pass (``B x T`` of them), or
    ``imagine_subsample`` of them drawn without replacement: uniformly, or with
    ``start_temperature`` = tau in proportion to ``exp(r_k / tau)`` of the real reward on
    arriving there (the latents' ``"reward"``), which weights the actor's training towards the
    states where the task is being done (the line, for shore following). With ``H`` imagined
    latents ``s_1..s_H``, reward and value are the heads' means on them, ``R``
    (:func:`lambda_return`) covers ``s_1..s_{H-1}`` bootstrapped with ``v(s_H)``, and ``discount
    = gamma^t``. ``slow_value`` (an EMA copy of the value, DreamerV2's slow target), if given,
    supplies the values in ``R``. ``value_gradient=False`` keeps those values' level in ``R`` but
    no gradient through them: the actor's pathwise gradient then flows through the imagined
    rewards only, not through the critic's slope at imagined states it was never fitted around
    (docs/experiments/value-gradient.md). ``reinforce_scale`` > 0 adds the score-function
    (REINFORCE) estimator with the critic as baseline, ``reinforce_scale * log pi(a_t | s_t) *
    sg(A_t / S)`` with ``A_t = (1 - lambda) v(s_{t+1}) + lambda R_{t+1} - (v(s_t) - r(s_t)) /
    gamma`` (what ``R_t`` bootstraps from, less its expectation under the critic, whose values
    include the reward of arriving), for the
    actions taken at imagined latents ``s_1..s_{H-2}``: the critic's long-term information
    without its slope. ``return_scale`` (a :class:`PercentileScale`), if given,
    divides ``R`` by DreamerV3's ``max(1, P95 - P5)``. ``bonus`` (a :class:`Disagreement`), if
    given, adds its novelty bonus of each imagined transition (from ``s_i`` with the action
    taken there) to the reward of ``s_i``. ``mean_penalty`` > 0 adds ``mean_penalty *
    mean(relu(|m| - MEAN_BOUND)^2)`` over the actor's pre-``tanh`` means ``m`` at the imagined
    latents: beyond ``|m| = 2`` (a mode of 0.96) ``tanh`` is flat, so a mean pushed there early
    (by an untrained critic's slope) gets no gradient back and the actor stays at the bound
    (docs/experiments/actor-saturation.md); the penalty holds it where the objective's gradient
    still reaches it, and ``actor_saturated`` logs the share of means beyond. The world model
    (dynamics slot included) is held out of the graph: gradients flow through it and none lands
    in it. The value head is not held out, so that :class:`ValueLoss` reuses its raw outputs
    instead of running it again: differentiate ``loss_actor`` w.r.t. the actor's parameters
    only (the learner does, with ``torch.autograd.grad``). Returns ``(losses, trajectory
    [N, H - 1])`` with ``"feature"``, ``"reward"`` (predicted), ``"state_value"`` (the value
    head's raw output, attached), ``"lambda_target"`` and ``"discount"``; the losses also hold
    two diagnostics of the critic: ``imagined_reward`` (mean) and ``value_spread`` (the std of
    the values of the starts: near 0, the value tells no state from another).
    """

    @dataclass
    class _AcceptedKeys:
        """Keys written to the trajectory."""

        value: NestedKey = "state_value"
        lambda_target: NestedKey = "lambda_target"
        discount: NestedKey = "discount"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys

    def __init__(
        self,
        actor: nn.Module,
        value: MSEHead,
        world_model: WorldModel,
        *,
        horizon: int = 15,
        gamma: float = 0.97,
        lmbda: float = 0.95,
        imagine_subsample: int | None = None,
        start_temperature: float | None = None,
        entropy_scale: float = 0.0,
        slow_value: MSEHead | None = None,
        return_scale: PercentileScale | None = None,
        bonus: Disagreement | None = None,
        value_gradient: bool = True,
        reinforce_scale: float = 0.0,
        mean_penalty: float = 0.0,
    ) -> None:
        super().__init__()
        if start_temperature is not None and (imagine_subsample is None or start_temperature <= 0):
            raise ValueError(
                "start_temperature weights which imagine_subsample starts are drawn: it needs "
                f"imagine_subsample set and a temperature > 0, got {imagine_subsample}, "
                f"{start_temperature}"
            )
        self.actor, self.world_model = actor, world_model
        self.start_temperature = start_temperature
        self.__dict__["value"] = value  # not registered twice: ValueLoss owns it
        self.__dict__["slow_value"] = slow_value
        self.__dict__["return_scale"] = return_scale
        self.__dict__["bonus"] = bonus  # trained by its own loss (DisagreementLoss)
        self.horizon, self.gamma, self.lmbda = horizon, gamma, lmbda
        self.imagine_subsample, self.entropy_scale = imagine_subsample, entropy_scale
        self.value_gradient, self.reinforce_scale = value_gradient, reinforce_scale
        self.mean_penalty = mean_penalty

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def starts(self, latents: TensorDictBase) -> TensorDictBase:
        """Imagination starts ``[N]`` from world-model latents ``[B, T + 1]``."""
        start = latents[:, 1:].reshape(-1)
        count = self.imagine_subsample
        if count is None or count >= start.shape[0]:
            return start
        if self.start_temperature is None:
            return start[torch.randperm(start.shape[0], device=start.device)[:count]]
        # Gumbel top-k: ``count`` draws without replacement, each in proportion to exp(logit)
        logits = start["reward"].squeeze(-1) / self.start_temperature
        gumbel = -torch.empty_like(logits).exponential_().log()
        return start[(logits + gumbel).topk(count).indices]

    def forward(self, latents: TensorDictBase) -> tuple[TensorDict, TensorDict]:
        model, keys = self.world_model, self.tensor_keys
        with parameters_held_out(model):
            trajectory = imagine(self.starts(latents), self.actor, model, self.horizon)
            feature, proprio = trajectory["feature"], trajectory.get("proprio", None)
            reward = model.predict_reward(
                feature[:, :-1], None if proprio is None else proprio[:, :-1]
            )
        bonus = None
        if self.bonus is not None:
            with parameters_held_out(self.bonus):
                bonus = self.bonus.bonus(feature[:, :-1], trajectory["action"][:, 1:])
            reward = reward + bonus
        raw_value = self.value(feature)
        if self.slow_value is None:
            value = self.value.predict(raw_value)
        else:
            value = self.slow_value.predict(self.slow_value(feature))
        if not self.value_gradient:
            value = value.detach()
        returns = lambda_return(reward, value[:, :-1], value[:, -1], self.gamma, self.lmbda)
        steps = returns.shape[1]
        discount = self.gamma ** torch.arange(steps, device=returns.device, dtype=returns.dtype)
        discount = discount.reshape(1, steps, 1).expand_as(returns)
        scale = 1.0 if self.return_scale is None else self.return_scale.update(returns)
        entropy = trajectory["entropy"][:, :-1].unsqueeze(-1)
        per_step = returns / scale + self.entropy_scale * entropy
        if self.reinforce_scale > 0:
            per_step = per_step + self._reinforce(trajectory, reward, value, returns, scale)
        objective = discount * per_step
        out = trajectory[:, :-1]
        out.set("reward", reward.detach())
        out.set(keys.value, raw_value[:, :-1])
        out.set(keys.lambda_target, returns.detach())
        out.set(keys.discount, discount)
        loss_actor = -objective.mean()
        if self.mean_penalty > 0:
            excess = (self.actor.squash_input(feature.detach()).abs() - MEAN_BOUND).clamp_min(0)
            loss_actor = loss_actor + self.mean_penalty * excess.square().mean()
        losses = TensorDict(
            loss_actor=loss_actor,
            actor_entropy=entropy.detach().mean(),
            return_scale=torch.as_tensor(scale).detach(),
            imagined_reward=reward.detach().mean(),
            value_spread=value[:, 0].detach().std(),
        )
        if bonus is not None:
            losses["explore_bonus"] = bonus.detach().mean()
        if self.mean_penalty > 0:
            losses["actor_saturated"] = (excess > 0).float().mean().detach()
        return losses, out

    def _reinforce(self, trajectory, reward, value, returns, scale) -> torch.Tensor:
        """``[N, H - 1, 1]``, undiscounted: the score-function term of the actions at
        ``s_1..s_{H-2}``, zero at ``s_0`` (whose value this loss does not compute)."""
        baseline = (value[:, :-2] - reward[:, :-1]) / self.gamma  # of s_1..s_{H-2}
        target = (1 - self.lmbda) * value[:, 1:-1] + self.lmbda * returns[:, 1:]
        advantage = ((target - baseline) / scale).detach()
        log_prob = self.actor.score_log_prob(
            trajectory["feature"][:, :-2].detach(), trajectory["noise"][:, 1:-1]
        ).unsqueeze(-1)
        term = self.reinforce_scale * log_prob * advantage
        return torch.cat([torch.zeros_like(term[:, :1]), term], 1)


class ValueLoss(LossModule):
    """Value regression on the imagined trajectory, ``mean(discount * nll(v(s), sg R))`` with
    the value head's likelihood (``heads.py``), from the raw outputs :class:`ActorLoss` made
    (``"state_value"``): their graph also runs through the imagination, so differentiate
    ``loss_value`` w.r.t. the value's parameters only (this is Dreamer's ``v(sg s)``; the
    learner does it with ``torch.autograd.grad``).
    """

    @dataclass
    class _AcceptedKeys:
        """Trajectory keys read (imagination)."""

        value: NestedKey = "state_value"
        lambda_target: NestedKey = "lambda_target"
        discount: NestedKey = "discount"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys

    def __init__(self, value: MSEHead) -> None:
        super().__init__()
        self.value = value

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, trajectory: TensorDictBase) -> TensorDict:
        """``trajectory [N, H - 1]`` from :class:`ActorLoss`."""
        keys = self.tensor_keys
        nll = self.value.nll(trajectory.get(keys.value), trajectory.get(keys.lambda_target))
        return TensorDict(loss_value=(trajectory.get(keys.discount)[..., 0] * nll).mean())
