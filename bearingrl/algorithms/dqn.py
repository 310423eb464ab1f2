"""DQN (optionally double DQN) with epsilon-greedy exploration annealed by frames."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase

from bearingrl.algorithms.base import Algorithm, AlgorithmConfig
from bearingrl.algorithms.networks import make_qvalue_actor
from bearingrl.validation import check, check_bool, check_int, is_number


@dataclass
class DQNConfig(AlgorithmConfig):
    """DQN hyper-parameters; epsilon goes linearly from ``eps_init`` to ``eps_end``."""

    lr: float = 2.5e-4
    double_dqn: bool = True
    target_update: str = "hard"
    eps_init: float = 1.0
    eps_end: float = 0.05
    eps_annealing_frames: int = 250_000
    # ``torch.compile`` the DQNLoss forward (the update's loss; the backward follows it): as cheap
    # per update as a hand-written loss on this CPU (``bearingrl bench update``, the table in
    # docs/performance.md), compiled once at the first update. False: the loss runs eagerly. A
    # machine where compiling fails (no C++ compiler) falls back to eager with one warning.
    compile: bool = True

    def validate(self) -> None:
        super().validate()
        c = type(self).__name__
        check(is_number(self.lr) and self.lr > 0, f"{c}.lr", "a number > 0", self.lr)
        check_bool(f"{c}.double_dqn", self.double_dqn)
        for name in ("eps_init", "eps_end"):
            v = getattr(self, name)
            check(is_number(v) and 0 <= v <= 1, f"{c}.{name}", "in [0, 1]", v)
        check_int(f"{c}.eps_annealing_frames", self.eps_annealing_frames, 1)
        check_bool(f"{c}.compile", self.compile)


class DQN(Algorithm):
    """``QValueActor`` + ``EGreedyModule`` + ``DQNLoss`` (target: hard or soft updates)."""

    name = "dqn"
    config_class = DQNConfig
    action_space = "discrete"
    cfg: DQNConfig

    _compiled = None  # the compiled DQNLoss forward, made at the first update
    _eager = False  # True once compiling has failed on this machine

    def make_policy(self):
        return make_qvalue_actor(self.layout, self.action_spec, self.model_cfg, self.action_mask_key)

    def make_exploration(self):
        from torchrl.modules import EGreedyModule

        c = self.cfg
        return EGreedyModule(
            self.action_spec,
            eps_init=c.eps_init,
            eps_end=c.eps_end,
            annealing_num_steps=c.eps_annealing_frames,
            action_mask_key=self.action_mask_key,  # random actions drawn from the allowed ones
        )

    def make_loss(self):
        """``DQNLoss`` over the policy. With an action mask the target keeps to the next state's
        mask: the value network's ``QValueModule`` masks the Q-values before its argmax, so the
        max (DQN) or the online network's choice (double DQN) is over the allowed next actions."""
        from torchrl.objectives import DQNLoss

        return DQNLoss(
            self.policy, loss_function=self.cfg.loss_function, delay_value=True, double_dqn=self.cfg.double_dqn
        )

    def parameter_groups(self):
        return {"value": (self.loss.value_network_params.values(True, True), self.cfg.lr)}

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        loss = self._loss_value(batch)
        self._optimise(loss, ["value"])
        self.target_updater.step()
        self.num_updates += 1
        return {"loss_value": float(loss.detach())}

    def _loss_value(self, batch: TensorDictBase) -> torch.Tensor:
        """``DQNLoss(batch)["loss"]``, through the compiled forward where ``compile`` is on."""
        if not self.cfg.compile or self._eager:
            return self.loss(batch)["loss"]
        if self._compiled is None:
            import logging

            # on a CPU-only machine inductor logs "No CUDA runtime is found, using CUDA_HOME=..."
            # while it compiles: true and of no use here
            logging.getLogger("torch.utils.cpp_extension").setLevel(logging.ERROR)
            self._compiled = torch.compile(self.loss.forward)
        try:
            return self._compiled(batch)["loss"]
        except Exception as err:  # inductor needs a C++ compiler; without one, run eagerly
            if self.num_updates > 0:
                raise  # it compiled before: this is not a compiler problem
            reason = (str(err).strip().splitlines() or [type(err).__name__])[0]
            warnings.warn(f"torch.compile of DQNLoss failed ({reason}); DQN updates run eagerly", stacklevel=2)
            self._eager = True
            return self.loss(batch)["loss"]

    @property
    def exploration_level(self) -> float:
        return float(self.exploration.eps)
