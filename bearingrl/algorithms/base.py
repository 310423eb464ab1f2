"""The small interface every off-policy algorithm implements, and the parts they share.

An ``Algorithm`` owns its networks (built from the env's specs), its TorchRL loss, its target
updater, its exploration module and its optimisers (one per parameter group). The training
loop only calls ``collection_policy``, ``exploration_step(frames)``, ``update(batch)``,
``exploration_level`` and ``state_dict`` / ``load_state_dict``; ``policy`` is the
deterministic policy used for evaluation and saved for ``bearingrl evaluate``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torch import nn

from bearingrl.algorithms.networks import ModelConfig, ObservationLayout
from bearingrl.validation import check, check_choice, check_int, is_number

TARGET_UPDATES = ("soft", "hard")
LOSS_FUNCTIONS = ("l2", "l1", "smooth_l1")
LOSSES = {"l2": F.mse_loss, "l1": F.l1_loss, "smooth_l1": F.smooth_l1_loss}  # elementwise, as torchrl's
OPTIMIZER_IMPLS = ("fused", "foreach", "for_loop")
NOISE_TYPES = ("gaussian", "ou")


@dataclass
class AlgorithmConfig:
    """Hyper-parameters every algorithm has. Subclasses add their own fields."""

    gamma: float = 0.99
    loss_function: str = "l2"
    target_update: str = "soft"  # "soft" (Polyak, tau per update) | "hard" (copy every interval updates)
    tau: float = 0.005
    hard_update_interval: int = 50  # in gradient updates
    grad_clip_norm: float | None = None
    weight_decay: float = 0.0
    # Adam's implementation: "fused" (one kernel for all parameters: faster steps on CPU for
    # small networks, docs/performance.md) | "foreach" | "for_loop" (torch's CPU default before).
    optimizer_impl: str = "fused"

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        c = type(self).__name__
        check(is_number(self.gamma) and 0 <= self.gamma < 1, f"{c}.gamma", "in [0, 1)", self.gamma)
        check_choice(f"{c}.loss_function", self.loss_function, LOSS_FUNCTIONS)
        check_choice(f"{c}.target_update", self.target_update, TARGET_UPDATES)
        check(is_number(self.tau) and 0 < self.tau <= 1, f"{c}.tau", "in (0, 1]", self.tau)
        check_int(f"{c}.hard_update_interval", self.hard_update_interval, 1)
        g = self.grad_clip_norm
        check(g is None or (is_number(g) and g > 0), f"{c}.grad_clip_norm", "null or a number > 0", g)
        w = self.weight_decay
        check(is_number(w) and w >= 0, f"{c}.weight_decay", "a number >= 0", w)
        check_choice(f"{c}.optimizer_impl", self.optimizer_impl, OPTIMIZER_IMPLS)


@dataclass
class ActorCriticConfig(AlgorithmConfig):
    """Shared by DDPG and TD3. Noise levels are fractions of the action half-range."""

    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    noise: str = "gaussian"  # "gaussian" (AdditiveGaussianModule) | "ou" (Ornstein-Uhlenbeck)
    noise_std: float = 0.1  # exploration noise std (OU: its sigma), times the action half-range
    noise_scale_init: float = 1.0  # the noise is multiplied by a factor annealed linearly
    noise_scale_end: float = 1.0  #   from init to end over noise_annealing_frames
    noise_annealing_frames: int = 100_000
    ou_theta: float = 0.15

    def validate(self) -> None:
        super().validate()
        c = type(self).__name__
        for name in ("actor_lr", "critic_lr", "noise_std", "ou_theta"):
            v = getattr(self, name)
            check(is_number(v) and v > 0, f"{c}.{name}", "a number > 0", v)
        check_choice(f"{c}.noise", self.noise, NOISE_TYPES)
        for name in ("noise_scale_init", "noise_scale_end"):
            v = getattr(self, name)
            check(is_number(v) and v >= 0, f"{c}.{name}", "a number >= 0", v)
        check_int(f"{c}.noise_annealing_frames", self.noise_annealing_frames, 1)


def action_half_range(action_spec) -> float:
    """Mean half-width of a bounded continuous action spec (the unit of the noise settings)."""
    return float(((action_spec.space.high - action_spec.space.low) / 2).mean())


class SoftTargetUpdate:
    """Polyak averaging of every target parameter of a TorchRL loss in one call:
    ``target <- target + tau (online - target)``, the update of ``torchrl.objectives.SoftUpdate``
    (same pairs, same arithmetic; tests/test_direct_updates.py) without its per-network
    tensordict plumbing.

    The pairs are the loss's ``target_<name>_params`` and ``<name>_params`` entries that are
    distinct tensors (as ``SoftUpdate`` pairs them); they are looked up again after ``reset``,
    which ``Algorithm.load_state_dict`` calls.
    """

    def __init__(self, loss, tau: float):
        self.loss = loss
        self.tau = float(tau)
        self._pairs: tuple[list[torch.Tensor], list[torch.Tensor]] | None = None
        associated = getattr(loss, "_has_update_associated", {})  # silences the loss's "no updater" warning
        for key in associated:
            associated[key] = True
        if not self.pairs()[0]:
            raise ValueError(f"{type(loss).__name__} has no target parameters to update")

    def pairs(self) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """``(online, target)``: the paired tensors, in the same order."""
        if self._pairs is None:
            online, target = [], []
            for name, module in self.loss.named_children():
                if not (name.startswith("target_") and name.endswith("_params")):
                    continue
                source = dict(getattr(self.loss, name[len("target_") :]).flatten_keys(".").items())
                for key, t in module.flatten_keys(".").items():
                    s = source.get(key)
                    if s is not None and s.requires_grad and not t.is_set_to(s.data):
                        online.append(s)
                        target.append(t.data)
            self._pairs = (online, target)
        return self._pairs

    def step(self) -> None:
        online, target = self.pairs()
        with torch.no_grad():
            torch._foreach_lerp_(target, [p.detach() for p in online], self.tau)

    def reset(self) -> None:
        """Forget the cached pairs (after the loss's tensors were replaced)."""
        self._pairs = None


def make_target_updater(loss, cfg: AlgorithmConfig):
    """``SoftTargetUpdate`` (``target_update: soft``) or TorchRL's ``HardUpdate``."""
    from torchrl.objectives import HardUpdate

    if cfg.target_update == "hard":
        return HardUpdate(loss, value_network_update_interval=cfg.hard_update_interval)
    return SoftTargetUpdate(loss, cfg.tau)


def observation_net(module: nn.Module) -> nn.Module:
    """The one ``ObservationNet`` inside a policy or critic (found by type through
    ``nn.Module.modules``, not by its position in TorchRL's wrappers)."""
    from bearingrl.algorithms.networks import ObservationNet

    found = [m for m in module.modules() if isinstance(m, ObservationNet)]
    if len(found) != 1:
        raise ValueError(f"expected one ObservationNet inside {type(module).__name__}, found {len(found)}")
    return found[0]


def module_params(params, module: nn.Module, inside: nn.Module) -> dict[str, torch.Tensor]:
    """The entries of a loss's parameter tensordict ``params`` (taken from ``module``) that
    belong to its sub-module ``inside``, named as in ``inside`` (for ``functional_call``)."""
    prefix = next(name for name, m in module.named_modules() if m is inside)
    prefix = f"{prefix}." if prefix else ""
    flat = params.flatten_keys(".")
    return {k[len(prefix) :]: v for k, v in flat.items() if k.startswith(prefix)}


def weighted_mean(loss: torch.Tensor, batch: TensorDictBase) -> torch.Tensor:
    """The mean of a per-sample loss, weighted by prioritized replay's ``"priority_weight"``
    when the batch has it (``sum(w l) / sum(w)``, as TorchRL's losses reduce)."""
    weights = batch.get("priority_weight", default=None)
    if weights is None:
        return loss.mean()
    weights = weights.reshape(loss.shape)
    return (loss * weights).sum() / weights.sum()


def make_continuous_exploration(cfg: ActorCriticConfig, action_spec) -> nn.Module:
    """Gaussian or OU exploration noise, its scale annealed linearly in frames."""
    from torchrl.modules import AdditiveGaussianModule, OrnsteinUhlenbeckProcessModule

    std = cfg.noise_std * action_half_range(action_spec)
    if cfg.noise == "ou":
        return OrnsteinUhlenbeckProcessModule(
            spec=action_spec,
            eps_init=cfg.noise_scale_init,
            eps_end=cfg.noise_scale_end,
            annealing_num_steps=cfg.noise_annealing_frames,
            theta=cfg.ou_theta,
            sigma=std,
            safe=False,
        )
    return AdditiveGaussianModule(
        spec=action_spec,
        sigma_init=cfg.noise_scale_init,
        sigma_end=cfg.noise_scale_end,
        annealing_num_steps=cfg.noise_annealing_frames,
        std=std,
    )


class Algorithm(ABC):
    """One off-policy algorithm: networks, loss, target updater, exploration, optimisers.

    Args:
        cfg: the algorithm's hyper-parameters (``config_class``).
        model_cfg: network shapes.
        layout: the observation keys and shapes the networks read.
        action_spec: the env's *unbatched* action spec.
        device: where the networks live.
        action_mask_key: where the env writes a safe-action mask ``bool [*B, A]``: for a
            discrete learner the greedy action and the exploration keep to it, and so does the
            target's choice of next action; for a continuous learner that ``learns_through_shield``
            (the shield's ``project`` mode) it is the safe candidate headings, which its actor's
            loss reads. ``None``: no mask.
    """

    name: ClassVar[str]  # the key in ``bearingrl.algorithms.registry.ALGORITHMS``
    config_class: ClassVar[type[AlgorithmConfig]]
    action_space: ClassVar[str]  # "discrete" | "continuous" (``action_kind`` of the env's action spec)
    # a continuous learner whose actor's loss reads the shield's safe headings (shield mode "project")
    learns_through_shield: ClassVar[bool] = False

    def __init__(
        self,
        cfg: AlgorithmConfig,
        model_cfg: ModelConfig,
        layout: ObservationLayout,
        action_spec,
        device="cpu",
        action_mask_key: str | None = None,
    ):
        kind = action_kind(action_spec)
        if kind != self.action_space:
            raise ValueError(f"{self.name} needs a {self.action_space} action space; the env's is {kind}")
        if action_mask_key is not None and self.action_space != "discrete" and not self.learns_through_shield:
            raise ValueError(
                f"{self.name}: an action mask (action_mask_key) needs a discrete action space, or a continuous "
                "learner that learns through the shield (csac)"
            )
        self.action_mask_key = action_mask_key
        self.cfg = cfg
        self.model_cfg = model_cfg
        self.layout = layout
        self.action_spec = action_spec
        self.device = torch.device(device)
        self.policy: TensorDictModuleBase = self.make_policy().to(self.device)
        self.exploration: nn.Module = self.make_exploration().to(self.device)
        self.loss = self.make_loss().to(self.device)
        self.loss.make_value_estimator(gamma=cfg.gamma)
        self.target_updater = make_target_updater(self.loss, cfg)
        impl = {"fused": {"fused": True}, "foreach": {"foreach": True}, "for_loop": {"foreach": False}}
        self.optimizers = {
            group: torch.optim.Adam(list(params), lr=lr, weight_decay=cfg.weight_decay, **impl[cfg.optimizer_impl])
            for group, (params, lr) in self.parameter_groups().items()
        }
        self.num_updates = 0
        self._parts: Any = None  # a direct update's cached views of the loss's tensors (None: rebuild)
        self._collection_policy = TensorDictSequential(self.policy, self.exploration)

    # ------------------------------------------------------------------ what differs

    @abstractmethod
    def make_policy(self) -> TensorDictModuleBase:
        """The deterministic policy writing ``"action"``."""

    @abstractmethod
    def make_exploration(self) -> nn.Module:
        """The exploration module placed after the policy during collection."""

    @abstractmethod
    def make_loss(self):
        """The TorchRL loss module (it owns the target parameters)."""

    @abstractmethod
    def parameter_groups(self) -> dict[str, tuple[Iterable[torch.Tensor], float]]:
        """``{group: (parameters, learning rate)}``; one optimiser per group."""

    @abstractmethod
    def update(self, batch: TensorDictBase) -> dict[str, float]:
        """One gradient update on a replay sample; returns scalar metrics (losses).

        Writes ``"td_error"`` into ``batch`` for prioritized replay.
        """

    @property
    @abstractmethod
    def exploration_level(self) -> float:
        """The current epsilon or effective noise std (fraction of the action half-range)."""

    # ------------------------------------------------------------------ shared

    @property
    def collection_policy(self) -> TensorDictSequential:
        """``policy`` followed by the exploration module (what the collector runs)."""
        return self._collection_policy

    def exploration_step(self, frames: int) -> None:
        """Anneal the exploration by ``frames`` collected frames."""
        self.exploration.step(frames)

    def _optimise(self, loss: torch.Tensor, groups: Iterable[str]) -> None:
        groups = list(groups)
        for g in groups:
            self.optimizers[g].zero_grad(set_to_none=True)
        loss.backward()
        for g in groups:
            opt = self.optimizers[g]
            if self.cfg.grad_clip_norm is not None:
                params = [p for pg in opt.param_groups for p in pg["params"]]
                torch.nn.utils.clip_grad_norm_(params, self.cfg.grad_clip_norm)
            opt.step()

    def state_dict(self) -> dict[str, Any]:
        """Parameters and targets (through the loss), optimisers, exploration and counters."""
        return {
            "loss": self.loss.state_dict(),
            "exploration": self.exploration.state_dict(),
            "optimizers": {k: opt.state_dict() for k, opt in self.optimizers.items()},
            "num_updates": self.num_updates,
            "target_updater_counter": getattr(self.target_updater, "counter", None),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.loss.load_state_dict(state["loss"])
        self.exploration.load_state_dict(state["exploration"])
        for k, opt in self.optimizers.items():
            opt.load_state_dict(state["optimizers"][k])
        self.num_updates = int(state["num_updates"])
        if state.get("target_updater_counter") is not None:
            self.target_updater.counter = state["target_updater_counter"]
        if hasattr(self.target_updater, "reset"):
            self.target_updater.reset()
        self._parts = None  # a direct update's views of the loss's tensors: rebuilt on next use


def action_kind(action_spec) -> str:
    """``"discrete"`` for categorical / one-hot specs, else ``"continuous"``."""
    from bearingrl._compat import Categorical, OneHot

    return "discrete" if isinstance(action_spec, (Categorical, OneHot)) else "continuous"


def detach_metrics(td: TensorDictBase | dict, keys: Iterable[str]) -> dict[str, float]:
    return {k: float(td[k].detach().mean()) for k in keys if k in td.keys()}


__all__ = [
    "observation_net",
    "ActorCriticConfig",
    "Algorithm",
    "AlgorithmConfig",
    "action_half_range",
    "action_kind",
    "make_continuous_exploration",
    "make_target_updater",
    "module_params",
    "SoftTargetUpdate",
    "weighted_mean",
]
