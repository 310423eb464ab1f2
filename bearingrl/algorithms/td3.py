"""TD3: twin critics with clipped double-Q targets, target policy smoothing, delayed actor."""

from __future__ import annotations

from dataclasses import dataclass

from tensordict import TensorDictBase

from bearingrl.algorithms.base import ActorCriticConfig, Algorithm, action_half_range, make_continuous_exploration
from bearingrl.algorithms.ddpg import exploration_std
from bearingrl.algorithms.networks import make_actor, make_critic
from bearingrl.validation import check, check_int, is_number


@dataclass
class TD3Config(ActorCriticConfig):
    """TD3 extras. ``policy_noise`` and ``noise_clip`` are fractions of the action half-range
    (as in the TD3 paper; torchrl's loss takes them in absolute units)."""

    policy_delay: int = 2  # actor and target updates every policy_delay critic updates
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    num_qvalue_nets: int = 2

    def validate(self) -> None:
        super().validate()
        c = type(self).__name__
        check_int(f"{c}.policy_delay", self.policy_delay, 1)
        for name in ("policy_noise", "noise_clip"):
            v = getattr(self, name)
            check(is_number(v) and v >= 0, f"{c}.{name}", "a number >= 0", v)
        check_int(f"{c}.num_qvalue_nets", self.num_qvalue_nets, 1)


class TD3(Algorithm):
    """``TD3Loss``: the critics update every step, the actor and the targets every
    ``policy_delay`` steps (``value_loss`` and ``actor_loss`` are called separately)."""

    name = "td3"
    config_class = TD3Config
    action_space = "continuous"
    cfg: TD3Config

    def make_policy(self):
        return make_actor(self.layout, self.action_spec, self.model_cfg)

    def make_exploration(self):
        return make_continuous_exploration(self.cfg, self.action_spec)

    def make_loss(self):
        from torchrl.objectives import TD3Loss

        c = self.cfg
        scale = action_half_range(self.action_spec)
        critic = make_critic(self.layout, self.action_spec, self.model_cfg).to(self.device)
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

    def parameter_groups(self):
        return {
            "actor": (self.loss.actor_network_params.values(True, True), self.cfg.actor_lr),
            "critic": (self.loss.qvalue_network_params.values(True, True), self.cfg.critic_lr),
        }

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        value_loss, meta = self.loss.value_loss(batch)
        self._optimise(value_loss, ["critic"])
        td_error = meta["td_error"].detach()
        batch.set("td_error", td_error.max(0)[0] if td_error.dim() > 1 else td_error)
        self.num_updates += 1
        metrics = {"loss_value": float(value_loss.detach())}
        if self.num_updates % self.cfg.policy_delay == 0:
            actor_loss, _ = self.loss.actor_loss(batch)
            self._optimise(actor_loss, ["actor"])
            self.target_updater.step()
            metrics["loss_actor"] = float(actor_loss.detach())
        return metrics

    @property
    def exploration_level(self) -> float:
        return exploration_std(self.exploration, self.cfg)
