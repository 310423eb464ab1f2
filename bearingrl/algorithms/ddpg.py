"""DDPG: deterministic actor, one critic, target networks for both (soft updates)."""

from __future__ import annotations

from dataclasses import dataclass

from tensordict import TensorDictBase

from bearingrl.algorithms.base import ActorCriticConfig, Algorithm, make_continuous_exploration
from bearingrl.algorithms.networks import make_actor, make_critic


@dataclass
class DDPGConfig(ActorCriticConfig):
    """DDPG hyper-parameters (all shared with TD3; see ``ActorCriticConfig``)."""


class DDPG(Algorithm):
    """``DDPGLoss``; actor and critic step together after one backward over the summed losses.

    (Stepping the critic before the actor's backward would modify weights the actor loss
    still needs: torchrl's actor loss reads detached views of the critic parameters.)
    """

    name = "ddpg"
    config_class = DDPGConfig
    action_space = "continuous"
    cfg: DDPGConfig

    def make_policy(self):
        return make_actor(self.layout, self.action_spec, self.model_cfg)

    def make_exploration(self):
        return make_continuous_exploration(self.cfg, self.action_spec)

    def make_loss(self):
        from torchrl.objectives import DDPGLoss

        self.critic = make_critic(self.layout, self.action_spec, self.model_cfg).to(self.device)
        return DDPGLoss(
            self.policy, self.critic, loss_function=self.cfg.loss_function, delay_actor=True, delay_value=True
        )

    def parameter_groups(self):
        return {
            "actor": (self.loss.actor_network_params.values(True, True), self.cfg.actor_lr),
            "critic": (self.loss.value_network_params.values(True, True), self.cfg.critic_lr),
        }

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        out = self.loss(batch)
        self._optimise(out["loss_actor"] + out["loss_value"], ["actor", "critic"])
        self.target_updater.step()
        self.num_updates += 1
        return {"loss_actor": float(out["loss_actor"].detach()), "loss_value": float(out["loss_value"].detach())}

    @property
    def exploration_level(self) -> float:
        return exploration_std(self.exploration, self.cfg)


def exploration_std(module, cfg: ActorCriticConfig) -> float:
    """Effective noise std as a fraction of the action half-range."""
    scale = module.eps if hasattr(module, "eps") else module.sigma
    return float(scale) * cfg.noise_std
