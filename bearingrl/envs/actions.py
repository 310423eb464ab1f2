"""What a valid action is (docs/model.md, section 6): the one definition, for the env and the evaluator.

Discrete: an integer tensor ``[*B]`` (or ``[*B, 1]``), each entry in ``[0, n_headings]``
(``n_headings`` is the null action). Continuous: a tensor ``[*B, 2]`` of finite numbers
(non-float dtypes are cast to float32). Every failure is a ``ValueError`` saying what was
expected and what came.
"""

from __future__ import annotations

import torch

from bearingrl.config import EnvConfig


def check_discrete_shape(action: torch.Tensor, batch_shape: torch.Size) -> torch.Tensor:
    """An integer ``[*B]`` or ``[*B, 1]`` action, returned as ``[*B]``."""
    if action.dtype.is_floating_point or action.dtype.is_complex or action.dtype == torch.bool:
        raise ValueError(f"action must be an integer tensor of shape {list(batch_shape)}, got dtype {action.dtype}")
    if action.shape == (*batch_shape, 1):
        action = action.squeeze(-1)
    if action.shape != batch_shape:
        raise ValueError(
            f"action must have shape {list(batch_shape)} (or {[*batch_shape, 1]}), got {list(action.shape)}"
        )
    return action


def check_discrete_range(low: int, high: int, n_actions: int) -> None:
    """The smallest and largest action index must lie in ``[0, n_actions - 1]``."""
    if low < 0 or high >= n_actions:
        bad = low if low < 0 else high
        raise ValueError(f"action must be in [0, {n_actions - 1}] (n_headings + null), got {bad}")


def check_continuous(action: torch.Tensor, batch_shape: torch.Size, finite: bool = True) -> torch.Tensor:
    """A ``[*B, 2]`` action (cast to float32 if it is not a float tensor); ``finite``: no NaN or inf."""
    if action.shape != (*batch_shape, 2):
        raise ValueError(f"action must have shape {[*batch_shape, 2]}, got {list(action.shape)}")
    if not action.dtype.is_floating_point:
        action = action.float()
    if finite and not bool(torch.isfinite(action).all()):
        raise ValueError("action must be finite (got NaN or inf)")
    return action


def check_action(action: torch.Tensor, config: EnvConfig, batch_shape: torch.Size) -> torch.Tensor:
    """The whole check for an env with ``config`` and batch shape ``batch_shape``; returns the
    action as the env reads it (discrete ``[*B]``, continuous ``[*B, 2]`` float)."""
    batch_shape = torch.Size(batch_shape)
    if config.action_space == "discrete":
        action = check_discrete_shape(action, batch_shape)
        if action.numel():
            low, high = (int(x) for x in torch.aminmax(action))
            check_discrete_range(low, high, config.n_actions)
        return action
    return check_continuous(action, batch_shape)


__all__ = ["check_action", "check_continuous", "check_discrete_range", "check_discrete_shape"]
