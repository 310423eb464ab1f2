"""DQN (optionally double DQN) with epsilon-greedy exploration annealed by frames."""

from __future__ import annotations

from dataclasses import dataclass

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

    def validate(self) -> None:
        super().validate()
        c = type(self).__name__
        check(is_number(self.lr) and self.lr > 0, f"{c}.lr", "a number > 0", self.lr)
        check_bool(f"{c}.double_dqn", self.double_dqn)
        for name in ("eps_init", "eps_end"):
            v = getattr(self, name)
            check(is_number(v) and 0 <= v <= 1, f"{c}.{name}", "in [0, 1]", v)
        check_int(f"{c}.eps_annealing_frames", self.eps_annealing_frames, 1)


class DQN(Algorithm):
    """``QValueActor`` + ``EGreedyModule`` + ``DQNLoss`` (target: hard or soft updates)."""

    name = "dqn"
    config_class = DQNConfig
    action_space = "discrete"
    cfg: DQNConfig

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
        out = self.loss(batch)
        self._optimise(out["loss"], ["value"])
        self.target_updater.step()
        self.num_updates += 1
        return {"loss_value": float(out["loss"].detach())}

    @property
    def exploration_level(self) -> float:
        return float(self.exploration.eps)
