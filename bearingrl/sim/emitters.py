"""Several emitters (``EnvConfig.n_emitters = K``, 1 to 4): how one env's K beliefs are laid out
and how their step outputs are joined (docs/model.md, section 9).

Each emitter transmits on its own channel, so every measurement is labelled with the emitter it
came from, and the K filters are independent given the seeker's path. The simulator therefore
runs ``B * K`` *rows*: row ``b * K + k`` is emitter ``k`` of env ``b``, with its own target,
particles and measurement, and a copy of env ``b``'s seeker (the seekers of an env's rows move
with the same velocity from the same pose, so they stay equal bit for bit on every backend).
Nothing in the filter, the sensors or the kernels knows about K: this module is where rows
become envs.

Joining a step (``join_table``, ``join_near_collision``): the reward terms, the tracking error
and ``H_n`` are the means over the env's emitters; a near collision is a step where *any*
emitter is within ``d`` (a collision with one emitter is one collision). With ``K = 1`` every
function returns its input unchanged, so the single-emitter world is the same bit for bit.
"""

from __future__ import annotations

import torch

# TABLE_COLUMNS' first six are per-emitter scalars (averaged); the last four are the seeker's.
_SCALAR_COLUMNS = 6


def to_rows(per_env: torch.Tensor, k: int) -> torch.Tensor:
    """``[B, ...]`` -> ``[B * K, ...]``: every env's value repeated for each of its emitters."""
    return per_env if k == 1 else per_env.repeat_interleave(k, dim=0)


def mean_over_emitters(per_row: torch.Tensor, k: int) -> torch.Tensor:
    """``[B * K, ...]`` -> ``[B, ...]``: the mean over each env's emitters."""
    return per_row if k == 1 else per_row.view(-1, k, *per_row.shape[1:]).mean(1)


def emitter_axis(k: int) -> tuple[int, ...]:
    """The emitters' axis of a per-env key: ``(K,)`` with several emitters, ``()`` with one (the
    env's keys then keep their single-emitter shapes)."""
    return (k,) if k > 1 else ()


def state_batch_shape(weights: torch.Tensor, k: int) -> torch.Size:
    """The batch shape of the env's ``("state", "weights")`` ``[*B, N]`` (``[*B, K, N]`` with
    ``K > 1`` emitters): ``*B``."""
    return weights.shape[: weights.dim() - 1 - len(emitter_axis(k))]


def join_table(table: torch.Tensor, k: int) -> torch.Tensor:
    """A step's ``[B * K, 10]`` table (``sim.types.TABLE_COLUMNS``) -> ``[B, 10]``: the reward
    terms, error, ``H_n`` and reward averaged over the emitters; the seeker columns of the env's
    first row (all its rows hold the same seeker)."""
    if k == 1:
        return table
    rows = table.view(-1, k, table.shape[-1])
    return torch.cat((rows[:, :, :_SCALAR_COLUMNS].mean(1), rows[:, 0, _SCALAR_COLUMNS:]), -1)


def join_near_collision(near: torch.Tensor, k: int) -> torch.Tensor:
    """``bool [B * K]`` -> ``[B]``: whether any of the env's emitters is within ``d``."""
    return near if k == 1 else near.view(-1, k).any(1)


def flatten_beliefs(
    particles: torch.Tensor, weights: torch.Tensor, seeker: torch.Tensor, k: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A planner's view of the env's ``("state", ...)`` keys as rows: ``particles [B, K, N, 4]``,
    ``weights [B, K, N]``, ``seeker [B, 3]`` -> ``([B*K, N, 4], [B*K, N], [B*K, 3])``
    (unchanged for ``K = 1``, where the keys are ``[B, N, 4]``, ``[B, N]``, ``[B, 3]``)."""
    if k == 1:
        return particles, weights, seeker
    n = weights.shape[-1]
    return particles.reshape(-1, n, 4), weights.reshape(-1, n), to_rows(seeker, k)
