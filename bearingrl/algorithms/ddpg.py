"""DDPG: deterministic actor, one critic, target networks for both (soft updates).

With the shield in ``project`` mode (``task.shield.mode``) it learns through the shield as the
continuous SAC does (``bearingrl.algorithms.csac``): the critic reads every action through its
projection onto the safe headings the observation records (straight through), in the actor's
loss and in the target's next action alike.
"""

from __future__ import annotations

from dataclasses import dataclass

from tensordict import TensorDictBase

from bearingrl.algorithms.actor_critic import ActorCritic
from bearingrl.algorithms.base import ActorCriticConfig
from bearingrl.algorithms.networks import make_critic


@dataclass
class DDPGConfig(ActorCriticConfig):
    """DDPG hyper-parameters (all shared with TD3; see ``ActorCriticConfig``)."""


class DDPG(ActorCritic):
    """``DDPGLoss``; actor and critic step together after one backward over the summed losses.

    (Stepping the critic before the actor's backward would modify weights the actor loss
    still needs: torchrl's actor loss reads detached views of the critic parameters.)
    """

    name = "ddpg"
    config_class = DDPGConfig
    critic_params = "value_network_params"
    learns_through_shield = True
    cfg: DDPGConfig

    def make_loss(self):
        from torchrl.objectives import DDPGLoss

        # shield mode "project" (a mask key): the critic reads the action that runs
        critic = make_critic(self.layout, self.action_spec, self.model_cfg, self.action_mask_key)
        self.critic = critic.to(self.device)
        return DDPGLoss(
            self.policy, self.critic, loss_function=self.cfg.loss_function, delay_actor=True, delay_value=True
        )

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        out = self.loss(batch)
        self._optimise(out["loss_actor"] + out["loss_value"], ["actor", "critic"])
        self.target_updater.step()
        self.num_updates += 1
        return {"loss_actor": float(out["loss_actor"].detach()), "loss_value": float(out["loss_value"].detach())}
