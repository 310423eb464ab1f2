"""Continuous soft actor-critic (``csac``): TorchRL's ``SACLoss`` over the velocity action.

The actor is a tanh-Gaussian policy: the observation network writes a mean and a scale per
action dimension (``NormalParamExtractor``), ``TanhNormal`` squashes a draw onto the action
bounds. The deterministic policy (evaluation, ``bearingrl evaluate``) takes the distribution's
deterministic sample (the squashed mean); the collection samples from it, so the exploration is
the policy's own entropy, as for the discrete SAC (no noise schedule). Twin state-action
critics with Polyak-averaged targets (``tau``), no separate value network (SAC v2), and a
temperature ``alpha`` learned to a target entropy of ``target_entropy_per_dim`` per action
dimension (``-1`` per dimension is the usual ``-dim(A)``), or fixed.

The shield works in ``replace`` mode (``task.shield``): an unsafe velocity is replaced by the
safe heading nearest to it before the env steps, and the replay buffer holds the executed
action, so the critics learn the values of the actions that ran. In ``project`` mode the actor
also learns through it: the env writes the shield's safe candidate headings into every
observation (so the buffer holds them), and the critics read every action through its
projection onto the safe set (``envs.shield.safe_projection``, straight through: the value is
the projected action's, the gradient passes to the action unchanged), in the actor's loss and
in the targets' next actions alike. So the critics are only ever asked about actions the
shield lets run, which are the ones they have data for: in replace mode the actor's proposals
are replaced at 88 % of the decisions of a trained policy, and the critics, never trained on
them, extrapolate. ``safety_weight`` adds a penalty on the squared distance from the actor's
deterministic action to its projection (0: none).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from bearingrl.algorithms.base import AlgorithmConfig
from bearingrl.algorithms.networks import ObservationNet, greedy_scores_input, make_critic
from bearingrl.algorithms.sac import SoftActorCritic
from bearingrl.validation import check, check_bool, check_int, is_number


@dataclass
class CSACConfig(AlgorithmConfig):
    """Continuous SAC hyper-parameters (the shared ones, ``gamma``, ``tau``, ... in ``AlgorithmConfig``)."""

    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    alpha_lr: float = 3e-4
    alpha_init: float = 0.2
    fixed_alpha: bool = False
    target_entropy_per_dim: float = -1.0  # the target entropy is this times the action dimension
    num_qvalue_nets: int = 2
    scale_lb: float = 1e-3  # the smallest scale of the Gaussian before the tanh
    # shield mode "project": the actor's penalty per squared unit of distance from its action to
    # the action's projection onto the safe set (0: none)
    safety_weight: float = 0.0
    # > 0: the actor's mean starts at greedy's best heading (task.features.greedy_scores) at this
    # fraction of full speed, and the network writes a correction to it (pre-tanh, so the policy's
    # support stays the action box); 0: none
    greedy_prior_speed: float = field(default=0.0, metadata={"omit_when": 0.0})

    def validate(self) -> None:
        super().validate()
        c = type(self).__name__
        v = self.greedy_prior_speed
        check(is_number(v) and 0 <= v <= 0.99, f"{c}.greedy_prior_speed", "in [0, 0.99]", v)
        for name in ("actor_lr", "critic_lr", "alpha_lr", "alpha_init", "scale_lb"):
            v = getattr(self, name)
            check(is_number(v) and v > 0, f"{c}.{name}", "a number > 0", v)
        v = self.safety_weight
        check(is_number(v) and 0 <= v <= 1000, f"{c}.safety_weight", "in [0, 1000]", v)
        check_bool(f"{c}.fixed_alpha", self.fixed_alpha)
        v = self.target_entropy_per_dim
        check(is_number(v) and -10 <= v <= 10, f"{c}.target_entropy_per_dim", "in [-10, 10]", v)
        check_int(f"{c}.num_qvalue_nets", self.num_qvalue_nets, 1)


class GreedyPriorMean(nn.Module):
    """Greedy's action as a tanh-Gaussian's mean: the input, greedy's scores ``[*, A]`` over the
    discrete actions (``A - 1`` headings, the null action last), picks its best action, whose
    unit velocity times ``speed`` is mapped through the inverse of the actor's squashing onto
    ``[low, high]``: ``atanh(2 (a - low) / (high - low) - 1)``, ``[*, 2]``."""

    def __init__(self, n_actions: int, speed: float, low: torch.Tensor, high: torch.Tensor):
        super().__init__()
        from bearingrl.sim.world import discrete_directions

        action = speed * discrete_directions(n_actions - 1)  # [A, 2] in (n, e), as the env's action
        low, high = low.to(torch.float32).cpu(), high.to(torch.float32).cpu()
        if not ((action > low) & (action < high)).all():
            raise ValueError(
                f"greedy's actions at speed {speed} must lie inside the action bounds [{low.tolist()}, {high.tolist()}]"
            )
        self.register_buffer("loc", torch.atanh(2 * (action - low) / (high - low) - 1), persistent=False)

    def forward(self, scores: torch.Tensor) -> torch.Tensor:
        return self.loc[scores.argmax(-1)]


class _LocScale(nn.Module):
    """``ObservationNet`` writing ``2 x dim`` numbers, split into a mean and a positive scale;
    with ``prior`` (a ``GreedyPriorMean``) the prior's mean, from the input at ``prior_index``,
    is added to the network's: a residual policy around greedy's action."""

    def __init__(self, net: ObservationNet, scale_lb: float, prior: nn.Module | None = None, prior_index: int = 0):
        super().__init__()
        from tensordict.nn import NormalParamExtractor

        self.net = net
        self.split = NormalParamExtractor(scale_lb=scale_lb)
        self.prior = prior
        self.prior_index = prior_index

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, scale = self.split(self.net(*inputs))
        if self.prior is not None:
            loc = loc + self.prior(inputs[self.prior_index])
        return loc, scale


def make_tanh_normal_actor(layout, action_spec, model_cfg, scale_lb: float, greedy_prior_speed: float = 0.0):
    """A ``ProbabilisticActor`` over ``TanhNormal(loc, scale)`` onto the action bounds,
    deterministic (the squashed mean) by default; it also writes the draw's log-probability.
    ``greedy_prior_speed > 0``: the mean is greedy's action plus the network's correction
    (``GreedyPriorMean``)."""
    from tensordict.nn import InteractionType, TensorDictModule
    from torchrl.modules import ProbabilisticActor, TanhNormal

    dim = int(action_spec.shape[-1])
    prior = {}
    if greedy_prior_speed > 0:
        index, n_actions = greedy_scores_input(layout, "CSACConfig.greedy_prior_speed")  # n_headings + 1 scores
        low, high = action_spec.space.low, action_spec.space.high
        prior = {"prior": GreedyPriorMean(n_actions, greedy_prior_speed, low, high), "prior_index": index}
    net = _LocScale(ObservationNet(layout, 2 * dim, model_cfg), scale_lb, **prior)
    return ProbabilisticActor(
        TensorDictModule(net, in_keys=layout.in_keys, out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        out_keys=["action"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        default_interaction_type=InteractionType.DETERMINISTIC,
        return_log_prob=False,
    )


class PolicyEntropy(TensorDictModuleBase):
    """The collection's exploration for a stochastic actor: nothing to add (the actor samples
    when the collector asks for random exploration) and nothing to anneal."""

    in_keys: list = []
    out_keys: list = []

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        return td

    def step(self, frames: int = 1) -> None:
        """Nothing anneals: the exploration is the policy's entropy."""


class CSAC(SoftActorCritic):
    """``SACLoss`` (v2, no value network): twin critics, a tanh-Gaussian actor, a learned
    temperature; one optimiser each for the actor, the critics and ``log_alpha``."""

    name = "csac"
    config_class = CSACConfig
    action_space = "continuous"
    learns_through_shield = True
    cfg: CSACConfig

    def extra_actor_loss(self, batch: TensorDictBase) -> tuple[torch.Tensor | None, dict[str, float]]:
        """Shield mode ``project``: ``safety_weight`` x the mean squared distance from the actor's
        deterministic action to its projection onto the safe set the batch's mask records."""
        if self.action_mask_key is None or self.cfg.safety_weight == 0:
            return None, {}
        from tensordict.nn import InteractionType, set_interaction_type

        from bearingrl.envs.shield import safe_projection

        td = batch.select(*self.policy.in_keys).copy()
        with set_interaction_type(InteractionType.DETERMINISTIC):
            action = self.policy(td).get("action")
        target = safe_projection(action.detach(), batch.get(self.action_mask_key).to(torch.bool))
        gap = (action - target).square().sum(-1).mean()
        unsafe = (target != action.detach()).any(-1).float().mean()
        return self.cfg.safety_weight * gap, {"safety_gap": float(gap.detach()), "unsafe_share": float(unsafe)}

    def make_policy(self):
        c = self.cfg
        return make_tanh_normal_actor(self.layout, self.action_spec, self.model_cfg, c.scale_lb, c.greedy_prior_speed)

    def make_exploration(self):
        return PolicyEntropy()

    def make_loss(self):
        from torchrl.objectives import SACLoss

        c = self.cfg
        # shield mode "project" (a mask key): the critic reads the action that runs
        critic = make_critic(self.layout, self.action_spec, self.model_cfg, self.action_mask_key)
        critic = critic.to(self.device)
        return SACLoss(
            self.policy,
            critic,
            num_qvalue_nets=c.num_qvalue_nets,
            loss_function=c.loss_function,
            alpha_init=c.alpha_init,
            fixed_alpha=c.fixed_alpha,
            action_spec=self.action_spec,
            target_entropy=c.target_entropy_per_dim * int(self.action_spec.shape[-1]),
            delay_qvalue=True,
        )


__all__ = ["CSAC", "CSACConfig", "GreedyPriorMean", "PolicyEntropy", "make_tanh_normal_actor"]
