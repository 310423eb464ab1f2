"""Discrete soft actor-critic (SAC for the headings): TorchRL's ``DiscreteSACLoss``.

The actor writes ``"logits"`` over the discrete actions; the deterministic policy (evaluation,
``bearingrl evaluate``) takes their argmax, and the collection samples from them (the policy's
own entropy is the exploration: no epsilon, no noise schedule). Twin Q-networks read the
observation and write one value per action (``"action_value"``); the targets are Polyak
averages (``tau``). The temperature ``alpha`` is learned to a target entropy of
``target_entropy_weight * ln(A)`` (``A`` actions), or fixed.

With the shield's safe-action mask (``task.shield.mode: mask``) the logits of unsafe actions are
set to ``MASKED_LOGIT`` before the softmax, in the policy, the sampling and the loss's targets:
a finite value, so that their probabilities are exactly zero in float32 and the loss's
``probability x log-probability`` sums stay finite (``-inf`` logits give ``0 x inf = nan``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from bearingrl.algorithms.base import Algorithm, AlgorithmConfig
from bearingrl.algorithms.networks import ObservationNet, greedy_scores_input
from bearingrl.validation import check, check_bool, check_int, is_number

MASKED_LOGIT = -1.0e4  # exp(-1e4 - logsumexp) is 0 in float32


@dataclass
class SACConfig(AlgorithmConfig):
    """Discrete SAC hyper-parameters (the shared ones, ``gamma``, ``tau``, ... in ``AlgorithmConfig``)."""

    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    alpha_lr: float = 3e-4
    alpha_init: float = 0.1
    fixed_alpha: bool = False
    # the target entropy is this fraction of the uniform policy's, ln(A): torchrl's "auto" is 0.98,
    # which keeps the policy close to uniform over 25 headings
    target_entropy_weight: float = 0.5
    num_qvalue_nets: int = 2
    # > 0: the actor's logits are greedy's scores (task.features.greedy_scores) times this, plus
    # what the network writes: the policy starts at greedy's ranking and learns a correction to it
    greedy_prior_scale: float = field(default=0.0, metadata={"omit_when": 0.0})

    def validate(self) -> None:
        super().validate()
        c = type(self).__name__
        v = self.greedy_prior_scale
        check(is_number(v) and 0 <= v <= 100, f"{c}.greedy_prior_scale", "in [0, 100]", v)
        for name in ("actor_lr", "critic_lr", "alpha_lr", "alpha_init"):
            v = getattr(self, name)
            check(is_number(v) and v > 0, f"{c}.{name}", "a number > 0", v)
        check_bool(f"{c}.fixed_alpha", self.fixed_alpha)
        w = self.target_entropy_weight
        check(is_number(w) and 0 < w <= 1, f"{c}.target_entropy_weight", "in (0, 1]", w)
        check_int(f"{c}.num_qvalue_nets", self.num_qvalue_nets, 1)


class MaskedLogits(nn.Module):
    """``ObservationNet`` logits, with ``MASKED_LOGIT`` where the last input (a safe-action mask
    ``bool [*, A]``) is false, when ``masked``. With ``prior_index`` the input there (greedy's
    scores ``[*, A]``) times ``prior_scale`` is added before the mask: a residual policy, the
    network's logits a learned correction to greedy's ranking."""

    def __init__(self, net: ObservationNet, masked: bool, prior_index: int | None = None, prior_scale: float = 0.0):
        super().__init__()
        self.net = net
        self.masked = masked
        self.prior_index = prior_index
        self.prior_scale = float(prior_scale)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        observation, mask = (inputs[:-1], inputs[-1]) if self.masked else (inputs, None)
        logits = self.net(*observation)
        if self.prior_index is not None:
            logits = logits + self.prior_scale * observation[self.prior_index].to(logits.dtype)
        return logits if mask is None else logits.masked_fill(~mask.to(torch.bool), MASKED_LOGIT)


class SampleFromLogits(TensorDictModuleBase):
    """The collection's exploration: replaces the policy's argmax ``"action"`` by a draw from
    ``softmax("logits")`` (torch's global generator, seeded by the trainer), unless the
    exploration type is deterministic."""

    in_keys = ["logits"]
    out_keys = ["action"]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        from torchrl.envs.utils import ExplorationType, exploration_type

        if exploration_type() not in (ExplorationType.RANDOM, None):
            return td  # deterministic (evaluation): keep the argmax, as EGreedyModule does
        logits = td.get("logits")
        draw = torch.distributions.Categorical(logits=logits).sample()
        td.set("action", draw.to(td.get("action").dtype) if "action" in td.keys() else draw)
        return td

    def step(self, frames: int = 1) -> None:
        """Nothing anneals: the exploration is the policy's entropy."""


def make_categorical_actor(
    layout, action_spec, model_cfg, action_mask_key: str | None, greedy_prior_scale: float = 0.0
):
    """A ``ProbabilisticActor`` over ``Categorical(logits)``: ``"logits"`` and, deterministic by
    default, the argmax ``"action"``; ``greedy_prior_scale > 0`` adds greedy's scores times it
    to the logits (``MaskedLogits``)."""
    from tensordict.nn import InteractionType, TensorDictModule
    from torchrl.modules import ProbabilisticActor

    n_actions = int(action_spec.space.n)
    prior = {}
    if greedy_prior_scale > 0:
        index, _ = greedy_scores_input(layout, "SACConfig.greedy_prior_scale", n_actions)
        prior = {"prior_index": index, "prior_scale": greedy_prior_scale}
    net = MaskedLogits(ObservationNet(layout, n_actions, model_cfg), masked=action_mask_key is not None, **prior)
    in_keys = [*layout.in_keys, *([action_mask_key] if action_mask_key else [])]
    return ProbabilisticActor(
        TensorDictModule(net, in_keys=in_keys, out_keys=["logits"]),
        in_keys=["logits"],
        out_keys=["action"],
        spec=action_spec,
        distribution_class=torch.distributions.Categorical,
        default_interaction_type=InteractionType.DETERMINISTIC,
    )


def make_action_values(layout, action_spec, model_cfg):
    """A Q-network writing one value per action, ``"action_value"`` ``[*, A]``."""
    from torchrl.modules import ValueOperator

    net = ObservationNet(layout, int(action_spec.space.n), model_cfg)
    return ValueOperator(net, in_keys=layout.in_keys, out_keys=["action_value"])


class SoftActorCritic(Algorithm):
    """What the discrete and the continuous SAC share: one optimiser each for the actor, the
    critics and (unless fixed) ``log_alpha``; one update summing the three losses; the
    temperature as the exploration level. Subclasses give the policy, exploration and loss."""

    def parameter_groups(self):
        groups = {
            "actor": (self.loss.actor_network_params.values(True, True), self.cfg.actor_lr),
            "critic": (self.loss.qvalue_network_params.values(True, True), self.cfg.critic_lr),
        }
        if not self.cfg.fixed_alpha:
            groups["alpha"] = ([self.loss.log_alpha], self.cfg.alpha_lr)
        return groups

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        out = self.loss(batch)  # writes "td_error" into batch (prioritized replay)
        extra, metrics = self.extra_actor_loss(batch)
        total = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
        if extra is not None:
            total = total + extra
        self._optimise(total, list(self.optimizers))
        self.target_updater.step()
        self.num_updates += 1
        return {
            "loss_actor": float(out["loss_actor"].detach()),
            "loss_qvalue": float(out["loss_qvalue"].detach()),
            "alpha": float(out["alpha"]),
            "entropy": float(out["entropy"]),
            **metrics,
        }

    def extra_actor_loss(self, batch: TensorDictBase) -> tuple[torch.Tensor | None, dict[str, float]]:
        """A term added to the actor's loss (none here), with the numbers to log."""
        return None, {}

    @property
    def exploration_level(self) -> float:
        """The temperature ``alpha`` (the entropy's weight in the actor's objective)."""
        return float(self.loss.log_alpha.detach().exp())


class SAC(SoftActorCritic):
    """``DiscreteSACLoss``: twin Q-networks, a categorical actor, a learned temperature; one
    optimiser each for the actor, the critics and ``log_alpha``."""

    name = "sac"
    config_class = SACConfig
    action_space = "discrete"
    cfg: SACConfig

    def make_policy(self):
        return make_categorical_actor(
            self.layout, self.action_spec, self.model_cfg, self.action_mask_key, self.cfg.greedy_prior_scale
        )

    def make_exploration(self):
        return SampleFromLogits()

    def make_loss(self):
        from torchrl.objectives import DiscreteSACLoss

        c = self.cfg
        n_actions = int(self.action_spec.space.n)
        critic = make_action_values(self.layout, self.action_spec, self.model_cfg).to(self.device)
        return DiscreteSACLoss(
            self.policy,
            critic,
            action_space=self.action_spec,
            num_actions=n_actions,
            num_qvalue_nets=c.num_qvalue_nets,
            loss_function=c.loss_function,
            alpha_init=c.alpha_init,
            fixed_alpha=c.fixed_alpha,
            target_entropy=c.target_entropy_weight * math.log(n_actions),
            delay_qvalue=True,
        )
