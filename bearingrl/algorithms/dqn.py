"""DQN (optionally double DQN) with epsilon-greedy exploration annealed by frames."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase

from bearingrl.algorithms.base import (
    LOSSES,
    UPDATE_IMPLS,
    Algorithm,
    AlgorithmConfig,
    module_params,
    observation_net,
    weighted_mean,
)
from bearingrl.algorithms.networks import make_qvalue_actor
from bearingrl.validation import check, check_bool, check_choice, check_int, is_number


@dataclass
class DQNConfig(AlgorithmConfig):
    """DQN hyper-parameters; epsilon goes linearly from ``eps_init`` to ``eps_end``."""

    lr: float = 2.5e-4
    double_dqn: bool = True
    target_update: str = "hard"
    eps_init: float = 1.0
    eps_end: float = 0.05
    eps_annealing_frames: int = 250_000
    # How a gradient update is computed: "direct" (the same double-DQN TD(0) loss on the batch's
    # tensors, cheaper per update on CPU for small networks: ``bearingrl bench update``, the
    # table in docs/performance.md) or
    # "torchrl" (``torchrl.objectives.DQNLoss`` through tensordict). Equal to float rounding
    # (tests/test_direct_updates.py); checkpoints load with either.
    update_impl: str = "direct"

    def validate(self) -> None:
        super().validate()
        c = type(self).__name__
        check(is_number(self.lr) and self.lr > 0, f"{c}.lr", "a number > 0", self.lr)
        check_bool(f"{c}.double_dqn", self.double_dqn)
        for name in ("eps_init", "eps_end"):
            v = getattr(self, name)
            check(is_number(v) and 0 <= v <= 1, f"{c}.{name}", "in [0, 1]", v)
        check_int(f"{c}.eps_annealing_frames", self.eps_annealing_frames, 1)
        check_choice(f"{c}.update_impl", self.update_impl, UPDATE_IMPLS)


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
        if self.cfg.update_impl == "torchrl":
            loss = self.loss(batch)["loss"]
        else:
            loss = self._direct_loss(batch)
        self._optimise(loss, ["value"])
        self.target_updater.step()
        self.num_updates += 1
        return {"loss_value": float(loss.detach())}

    # ------------------------------------------------------------------ the direct update

    def _direct_parts(self) -> tuple[torch.nn.Module, dict[str, torch.Tensor]]:
        """The Q-network and its target parameters by name. Read from the loss each time the
        loss's state is replaced (``load_state_dict``), so they never go stale."""
        if self._parts is None:
            net = observation_net(self.policy)
            target = module_params(self.loss.target_value_network_params, self.loss.value_network, net)
            self._parts = (net, target)
        return self._parts

    def _direct_loss(self, batch: TensorDictBase) -> torch.Tensor:
        """``DQNLoss`` (TD(0), ``delay_value``, double or plain DQN) computed on the batch's
        tensors: ``Q(s)[a]`` against ``r + gamma (1 - terminated) Q'(s')[a*]``, with ``a*`` the
        online (double DQN) or target network's best next action, kept to the next state's
        action mask when there is one. Writes ``"td_error"`` (the squared TD error) like
        ``DQNLoss``; prioritized replay's ``"priority_weight"`` weights the mean."""
        net, target_params = self._direct_parts()
        keys = self.layout.in_keys
        q = net(*(batch.get(k) for k in keys))
        action = batch.get("action")
        if action.dim() == q.dim():  # one-hot actions
            action = action.argmax(-1)
        pred = q.gather(-1, action.long().unsqueeze(-1)).squeeze(-1)
        nxt = batch.get("next")
        with torch.no_grad():
            next_inputs = tuple(nxt.get(k) for k in keys)
            next_target = torch.func.functional_call(net, target_params, next_inputs)
            chooser = net(*next_inputs) if self.cfg.double_dqn else next_target
            if self.action_mask_key is not None:
                mask = nxt.get(self.action_mask_key, default=None)
                if mask is not None:
                    chooser = chooser.masked_fill(~mask, torch.finfo(chooser.dtype).min)
            next_value = next_target.gather(-1, chooser.argmax(-1, keepdim=True)).squeeze(-1)
            not_terminated = (~nxt.get("terminated")).squeeze(-1).to(next_value.dtype)
            target = nxt.get("reward").squeeze(-1) + self.cfg.gamma * not_terminated * next_value
            batch.set("td_error", (pred - target).pow(2).unsqueeze(-1))
        return weighted_mean(LOSSES[self.cfg.loss_function](pred, target, reduction="none"), batch)

    @property
    def exploration_level(self) -> float:
        return float(self.exploration.eps)
