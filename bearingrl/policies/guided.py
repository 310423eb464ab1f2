"""The tree planner with a learned policy's preferences at its root.

``MCTSPolicy`` ranks the actions of every node by greedy's one-step estimate, and progressive
widening lets a node visited ``N`` times try only its ``ceil(widening * (N + 1) ** power)``
best-ranked actions: with twenty iterations the root tries five of the 26. ``PriorGuidedTree``
ranks the *root's* actions by a learned policy's scores instead (a discrete SAC actor's
``"logits"``, or a DQN's ``"action_value"``), as AlphaZero's policy prior narrows its search, and
leaves everything below the root to the tree: the learned policy proposes, the look-ahead over
the particle belief decides. Built from a spec by ``bearingrl.evaluation``
(``"mcts:iterations=20:depth=9+prior:pretrained:NAME"``), where the env carries the learned
policy's observation transforms (and its shield, when it was trained with one) and emits the
particle state the tree reads.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from bearingrl.policies.mcts import MCTSPolicy

PRIOR_SCORE_KEYS = ("logits", "action_value")  # read in this order from the learned policy's output


class PriorGuidedTree(TensorDictModuleBase):
    """``tree`` (an ``MCTSPolicy``) whose root actions are ranked by ``prior``'s scores.

    Args:
        prior: a TensorDict module over the env's observation that writes ``"logits"`` or
            ``"action_value"`` ``[*B, A]`` (larger = better) for the tree's ``A`` actions.
        tree: the planner; it decides, and writes ``"action"`` and ``"action_value"`` (its
            root ``Q``) over whatever the prior wrote.
    """

    def __init__(self, prior: TensorDictModuleBase, tree: MCTSPolicy):
        super().__init__()
        if not isinstance(tree, MCTSPolicy):
            raise ValueError(f"PriorGuidedTree.tree must be an MCTSPolicy, got {type(tree).__name__}")
        self.prior = prior
        self.tree = tree
        self.in_keys = list(dict.fromkeys([*prior.in_keys, *tree.in_keys]))
        self.out_keys = ["action", "action_value"]

    def scores(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The prior's scores ``[*B, A]`` on ``tensordict`` (left unchanged)."""
        with torch.no_grad():
            out = self.prior(tensordict.clone(False))
        for key in PRIOR_SCORE_KEYS:
            value = out.get(key, None)
            if value is not None:
                break
        else:
            raise ValueError(
                f"PriorGuidedTree: the prior wrote none of {list(PRIOR_SCORE_KEYS)}: it must be a discrete "
                "learned policy (SAC's logits or a DQN's action values)"
            )
        if value.shape[-1] != self.tree.n_actions:
            raise ValueError(
                f"PriorGuidedTree: the prior scores {value.shape[-1]} actions, the tree plans over "
                f"{self.tree.n_actions} (n_headings + 1)"
            )
        return value

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.tree.act(tensordict, root_prior=self.scores(tensordict).float())

    def __repr__(self) -> str:
        return f"PriorGuidedTree(tree={self.tree!r}, prior={type(self.prior).__name__})"


__all__ = ["PRIOR_SCORE_KEYS", "PriorGuidedTree"]
