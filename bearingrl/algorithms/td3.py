"""TD3: twin critics with clipped double-Q targets, target policy smoothing, delayed actor.

With the shield in ``project`` mode (``task.shield.mode``) it learns through the shield as DDPG
and the continuous SAC do: every critic reads its action through the projection onto the safe
headings the observation records (straight through), in the critics' loss, the target's
smoothed next action and the actor's loss alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase

from bearingrl.algorithms.actor_critic import ActorCritic
from bearingrl.algorithms.base import (
    LOSSES,
    ActorCriticConfig,
    action_half_range,
    module_params,
    observation_net,
    weighted_mean,
)
from bearingrl.algorithms.networks import make_critic, projected_straight_through
from bearingrl.validation import check, check_choice, check_int, is_number

UPDATE_IMPLS = ("direct", "torchrl")  # how a TD3 update is computed (``TD3Config.update_impl``)


@dataclass
class TD3Config(ActorCriticConfig):
    """TD3 extras. ``policy_noise`` and ``noise_clip`` are fractions of the action half-range
    (as in the TD3 paper; torchrl's loss takes them in absolute units)."""

    policy_delay: int = 2  # actor and target updates every policy_delay critic updates
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    num_qvalue_nets: int = 2
    # "direct": ``TD3Loss``'s value and actor losses computed on the batch's tensors (the same
    # numbers, tests/test_direct_updates.py; docs/performance.md for the speed) | "torchrl":
    # ``torchrl.objectives.TD3Loss`` through tensordict. Checkpoints load with either.
    update_impl: str = "direct"

    def validate(self) -> None:
        super().validate()
        c = type(self).__name__
        check_int(f"{c}.policy_delay", self.policy_delay, 1)
        for name in ("policy_noise", "noise_clip"):
            v = getattr(self, name)
            check(is_number(v) and v >= 0, f"{c}.{name}", "a number >= 0", v)
        check_int(f"{c}.num_qvalue_nets", self.num_qvalue_nets, 1)
        check_choice(f"{c}.update_impl", self.update_impl, UPDATE_IMPLS)


class TD3(ActorCritic):
    """``TD3Loss``: the critics update every step, the actor and the targets every
    ``policy_delay`` steps (``value_loss`` and ``actor_loss`` are called separately)."""

    name = "td3"
    config_class = TD3Config
    critic_params = "qvalue_network_params"
    learns_through_shield = True
    cfg: TD3Config

    def make_loss(self):
        from torchrl.objectives import TD3Loss

        c = self.cfg
        scale = action_half_range(self.action_spec)
        # shield mode "project" (a mask key): the critic reads the action that runs
        critic = make_critic(self.layout, self.action_spec, self.model_cfg, self.action_mask_key)
        critic = critic.to(self.device)
        return TD3Loss(
            self.policy,
            critic,
            action_spec=self.action_spec,
            num_qvalue_nets=c.num_qvalue_nets,
            policy_noise=c.policy_noise * scale,
            noise_clip=c.noise_clip * scale,
            loss_function=c.loss_function,
            delay_actor=True,
            delay_qvalue=True,
        )

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        direct = self.cfg.update_impl == "direct"
        if direct:
            value_loss, td_error = self._direct_value_loss(batch)
        else:
            value_loss, meta = self.loss.value_loss(batch)
            td_error = meta["td_error"].detach()
        self._optimise(value_loss, ["critic"])
        batch.set("td_error", td_error.max(0)[0] if td_error.dim() > 1 else td_error)
        self.num_updates += 1
        metrics = {"loss_value": float(value_loss.detach())}
        if self.num_updates % self.cfg.policy_delay == 0:
            actor_loss = self._direct_actor_loss(batch) if direct else self.loss.actor_loss(batch)[0]
            self._optimise(actor_loss, ["actor"])
            self.target_updater.step()
            metrics["loss_actor"] = float(actor_loss.detach())
        return metrics

    # ------------------------------------------------------------------ the direct update

    def _direct_parts(self) -> dict[str, Any]:
        """The actor and critic networks, the action bounds and the loss's parameters by name
        (critics stacked ``[num_qvalue_nets, ...]``). Read again after ``load_state_dict``."""
        if self._parts is None:
            loss = self.loss
            actor = observation_net(self.policy)
            critic = observation_net(loss.qvalue_network)
            self._parts = {
                "actor": actor,
                "critic": critic,
                "actor_params": module_params(loss.actor_network_params, loss.actor_network, actor),
                "target_actor_params": module_params(loss.target_actor_network_params, loss.actor_network, actor),
                "critic_params": module_params(loss.qvalue_network_params, loss.qvalue_network, critic),
                "target_critic_params": module_params(loss.target_qvalue_network_params, loss.qvalue_network, critic),
                "low": loss.min_action,
                "high": loss.max_action,
            }
        return self._parts

    def _act(self, params: dict[str, torch.Tensor], obs: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """The actor's action: ``tanh`` of its output mapped onto the action bounds."""
        parts = self._direct_parts()
        squashed = torch.func.functional_call(parts["actor"], params, obs).tanh()
        return parts["low"] + (parts["high"] - parts["low"]) * (squashed + 1) / 2

    def _critics(self, params: dict[str, torch.Tensor], obs: tuple[torch.Tensor, ...], action, n: int, safe=None):
        """``[n, B]``: the first ``n`` critics' values of ``(obs, action)``; with ``safe`` (the
        recorded safe headings, project mode) of the action's projection, straight through."""
        critic = self._direct_parts()["critic"]
        if safe is not None:
            action = projected_straight_through(action, safe)
        inputs = (*obs, action)
        return torch.stack(
            [torch.func.functional_call(critic, {k: v[i] for k, v in params.items()}, inputs) for i in range(n)]
        ).squeeze(-1)

    def _safe(self, td: TensorDictBase):
        """The safe headings ``td`` records (project mode), else None."""
        return None if self.action_mask_key is None else td.get(self.action_mask_key)

    def _direct_value_loss(self, batch: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """``TD3Loss.value_loss``: every critic against ``r + gamma (1 - terminated) min_i
        Q'_i(s', a')``, with ``a'`` the target actor's action plus clipped Gaussian noise
        (drawn first, as ``TD3Loss`` draws it), kept to the action bounds. Returns the loss
        (the per-critic losses summed, then the weighted mean) and the squared TD errors
        ``[num_qvalue_nets, B]``."""
        parts = self._direct_parts()
        keys = self.layout.in_keys
        loss = self.loss
        action = batch.get("action")
        noise = (torch.randn_like(action) * loss.policy_noise).clamp(-loss.noise_clip, loss.noise_clip)
        n = self.cfg.num_qvalue_nets
        nxt = batch.get("next")
        with torch.no_grad():
            next_obs = tuple(nxt.get(k) for k in keys)
            next_action = (self._act(parts["target_actor_params"], next_obs) + noise).clamp(parts["low"], parts["high"])
            next_value = self._critics(parts["target_critic_params"], next_obs, next_action, n, self._safe(nxt))
            next_value = next_value.min(0)[0]
            not_terminated = (~nxt.get("terminated")).squeeze(-1).to(next_value.dtype)
            target = nxt.get("reward").squeeze(-1) + self.cfg.gamma * not_terminated * next_value
        current = self._critics(parts["critic_params"], tuple(batch.get(k) for k in keys), action, n, self._safe(batch))
        td_error = (current - target).pow(2).detach()
        per_sample = LOSSES[self.cfg.loss_function](current, target.expand_as(current), reduction="none").sum(0)
        return weighted_mean(per_sample, batch), td_error

    def _direct_actor_loss(self, batch: TensorDictBase) -> torch.Tensor:
        """``TD3Loss.actor_loss``: ``-Q_1(s, actor(s))`` through the first critic's detached
        parameters, the weighted mean over the batch."""
        parts = self._direct_parts()
        obs = tuple(batch.get(k) for k in self.layout.in_keys)
        frozen = {k: v.detach() for k, v in parts["critic_params"].items()}
        value = self._critics(frozen, obs, self._act(parts["actor_params"], obs), 1, self._safe(batch))[0]
        return weighted_mean(-value, batch)
