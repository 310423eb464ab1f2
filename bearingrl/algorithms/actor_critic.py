"""What DDPG and TD3 share: a deterministic actor, Gaussian or OU exploration noise, an actor
and a critic optimiser, the effective noise level."""

from __future__ import annotations

from typing import ClassVar

from bearingrl.algorithms.base import ActorCriticConfig, Algorithm, make_continuous_exploration
from bearingrl.algorithms.networks import make_actor


class ActorCritic(Algorithm):
    """A continuous-action learner over an ``ActorCriticConfig``: the actor is the policy, the
    exploration is ``make_continuous_exploration``, and the optimiser groups are ``"actor"``
    (``actor_lr``) and ``"critic"`` (``critic_lr``) over the loss's ``actor_network_params`` and
    its ``critic_params`` (``value_network_params`` for DDPG, ``qvalue_network_params`` for TD3).
    Subclasses give the loss and the update."""

    action_space = "continuous"
    critic_params: ClassVar[str]  # the loss attribute holding the critic's parameters
    cfg: ActorCriticConfig

    def make_policy(self):
        return make_actor(self.layout, self.action_spec, self.model_cfg)

    def make_exploration(self):
        return make_continuous_exploration(self.cfg, self.action_spec)

    def parameter_groups(self):
        return {
            "actor": (self.loss.actor_network_params.values(True, True), self.cfg.actor_lr),
            "critic": (getattr(self.loss, self.critic_params).values(True, True), self.cfg.critic_lr),
        }

    @property
    def exploration_level(self) -> float:
        return exploration_std(self.exploration, self.cfg)


def exploration_std(module, cfg: ActorCriticConfig) -> float:
    """Effective noise std as a fraction of the action half-range."""
    scale = module.eps if hasattr(module, "eps") else module.sigma
    return float(scale) * cfg.noise_std


__all__ = ["ActorCritic", "exploration_std"]
