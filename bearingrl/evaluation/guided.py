"""Tree specs with a learned prior: ``<mcts spec>+prior:<learned spec>``.

``"mcts:iterations=20:depth=9+prior:pretrained:sac_entropy_shield_front_back_avg5"`` runs the tree
planner with the root's actions ranked by the learned policy's scores
(``bearingrl.policies.guided.PriorGuidedTree``). The env is the learned policy's: its observation
transforms (and its shield, when it was trained with one) over a base env that emits the
particle state the tree reads. The learned spec is a shipped policy or a checkpoint of a
discrete learner (SAC or DQN).
"""

from __future__ import annotations

from dataclasses import replace

PRIOR_MARK = "+prior:"


def split_prior(text: str) -> tuple[str, str] | None:
    """``"mcts:depth=9+prior:pretrained:x"`` -> ``("mcts:depth=9", "pretrained:x")``; ``None``
    for a spec without ``+prior:``; ``ValueError`` when either side is empty or the left is
    not an ``mcts`` spec."""
    if PRIOR_MARK not in text:
        return None
    tree, _, prior = text.partition(PRIOR_MARK)
    tree, prior = tree.strip(), prior.strip()
    if not tree or not prior:
        raise ValueError(f"policy spec {text!r}: '+prior:' needs a tree spec before it and a learned policy after it")
    if tree.split(":", 1)[0].strip() != "mcts":
        raise ValueError(f"policy spec {text!r}: '+prior:' guides the tree planner only (an 'mcts' spec), got {tree!r}")
    return tree, prior


def prior_help() -> str:
    """The ``+prior:`` suffix for ``--help`` texts."""
    return (
        "\nmcts spec + learned prior: <mcts spec>+prior:<learned spec>, the root's actions ranked by a"
        " discrete learner's scores"
        " (e.g. mcts:iterations=20:depth=9+prior:pretrained:sac_entropy_shield_front_back_avg5)"
    )


def prepare_guided(spec, learned, tree):
    """The ``PreparedPolicy`` of a guided tree (``spec.kind == "guided"``): ``learned`` is the
    prior's ``PreparedPolicy`` (a checkpoint), ``tree`` the tree spec's, prepared in the
    learned policy's world (its seed offset and parameter checks as for any planner)."""
    from bearingrl.policies.guided import PriorGuidedTree

    prior = learned.make_module(0)
    make_tree = tree.make_module

    def make_module(seed: int):
        return PriorGuidedTree(prior, make_tree(seed))

    return replace(
        learned,
        label=spec.label,
        slug=spec.slug,
        make_module=make_module,
        needs_state=True,
        description=f"{tree.description} with the root ranked by {learned.description}",
        fingerprint=f"guided {tree.fingerprint} prior {learned.fingerprint}",
    )


__all__ = ["PRIOR_MARK", "prepare_guided", "prior_help", "split_prior"]
