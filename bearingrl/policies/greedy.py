"""The greedy planner: the argmax of the one-step look-ahead over the discrete headings
(``sim.lookahead``, whose docstring says how an action is scored; docs/results.md, "How the
greedy planner scores an action"). Nothing it computes reads the true target.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from bearingrl.sim import FUSED_FALLBACK
from bearingrl.sim.emitters import state_batch_shape
from bearingrl.sim.lookahead import OneStepLookahead

STATE_KEYS = (("state", "particles"), ("state", "weights"), ("state", "seeker"))


def read_belief_state(tensordict: TensorDictBase, planner: str) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(particles [*B, N, 4], weights [*B, N], seeker [*B, 3])`` from the env's ``"state"``
    entry; ``KeyError`` saying how to build the env when one is missing (``planner`` names the
    policy that needs them)."""
    state = tensordict.get("state", None)  # one nested lookup, then plain keys (cheaper)
    particles, weights, seeker = (
        (None, None, None) if state is None else (state.get(key[1], None) for key in STATE_KEYS)
    )
    if particles is None or weights is None or seeker is None:
        raise KeyError(
            f"{planner} reads the particles: build the env with RadiolocationEnv(..., emit_state=True) "
            f"so the TensorDict holds {list(STATE_KEYS)}"
        )
    return particles, weights, seeker


class GreedyPolicy(OneStepLookahead, TensorDictModuleBase):
    """One-step lookahead over the discrete actions, maximising the expected eq. 10 reward
    (``sim.lookahead.OneStepLookahead.expected_rewards``).

    Its arguments are ``OneStepLookahead``'s (the config, ``samples`` K, ``seed``, ``lambdas``,
    ``max_branch_elements``, ``device``, ``backend`` and ``fused_rng``).

    Reads ``("state", "particles") [*B, N, 4]``, ``("state", "weights") [*B, N]`` and
    ``("state", "seeker") [*B, 3]`` (``RadiolocationEnv(..., emit_state=True)``) and writes
    ``"action"``: ``int64 [*B]`` for a discrete env; for a continuous env, the chosen heading's
    unit vector ``[*B, 2]`` in (n, e) (zeros for the null action).
    """

    in_keys = list(STATE_KEYS)
    out_keys = ["action"]

    # ------------------------------------------------------------------ module interface

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        particles, weights, seeker = read_belief_state(tensordict, "GreedyPolicy")
        k = self.config.n_emitters
        batch_shape = state_batch_shape(weights, k)
        n = weights.shape[-1]
        if k > 1:
            flat = particles.reshape(-1, k, n, 4), weights.reshape(-1, k, n), seeker.reshape(-1, 3)
            index = self.joint_rewards(*flat).argmax(-1).reshape(batch_shape)
        elif self._fused is not None and weights.dim() == 2:  # no reshapes, argmax in the kernel's glue
            index = self._fused.decide(particles, weights, seeker, self.generator, self.samples)
        else:
            flat = particles.reshape(-1, n, 4), weights.reshape(-1, n), seeker.reshape(-1, 3)
            if self._fused is not None:
                index = self._fused.decide(*flat, self.generator, self.samples).reshape(batch_shape)
            else:
                with torch.no_grad():  # the fused path makes no autograd graph (numpy)
                    index = self.expected_rewards(*flat).argmax(-1).reshape(batch_shape)
        if self.config.action_space == "discrete":
            action = index
        else:
            action = self.unit_directions[index]
        tensordict.set("action", action)
        return tensordict

    def __repr__(self) -> str:
        backend = "" if self.backend == "eager" else f", {self.backend}"
        if self.backend == "fused" and self._fused is None:
            backend = f", fused->{FUSED_FALLBACK}"
        return f"GreedyPolicy(samples={self.samples}, lambdas={self.lambdas}, n_actions={self.n_actions}{backend})"
