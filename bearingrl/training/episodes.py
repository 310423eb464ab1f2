"""Per-episode running sums of per-step keys, kept in the TensorDict (like ``RewardSum``).

``EpisodeSums({"return_raw": "reward_raw", ...})`` writes ``("episode", "return_raw")`` etc.
``[*B, 1]``, plus ``("episode", "length")``; at a step with ``done`` they hold the finished
episode's totals. The sums live in the data, not in the transform, so partial resets of a
batched env and checkpointed collector state stay correct.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs.transforms import Transform

from bearingrl._compat import Composite, Unbounded

RADIOLOCATION_SUMS = {
    "return": "reward",
    "return_raw": "reward_raw",
    "entropy": ("reward_terms", "entropy"),
    "tracking": ("reward_terms", "tracking"),
    "collision": ("reward_terms", "collision"),
    "tracking_error_m": ("info", "tracking_error"),
    "near_collision": ("info", "near_collision"),
}
GYM_SUMS = {"return": "reward"}


class EpisodeSums(Transform):
    """Running sums ``("episode", name)`` of ``{name: per-step key}``, and the episode length."""

    def __init__(self, keys: dict[str, str | tuple[str, ...]]):
        names = list(keys)
        super().__init__(in_keys=list(keys.values()), out_keys=[("episode", n) for n in names])
        self.names = names
        self.length_key = ("episode", "length")

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            value = next_tensordict.get(in_key).to(torch.float32)
            next_tensordict.set(out_key, tensordict.get(out_key) + value.reshape(tensordict.get(out_key).shape))
        next_tensordict.set(self.length_key, tensordict.get(self.length_key) + 1.0)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        shape = (*tensordict_reset.batch_size, 1)
        reset = None if tensordict is None else tensordict.get("_reset", None)
        for out_key in [*self.out_keys, self.length_key]:
            zeros = torch.zeros(shape, dtype=torch.float32, device=tensordict_reset.device)
            prev = None if tensordict is None else tensordict.get(out_key, None)
            if prev is None or reset is None:
                tensordict_reset.set(out_key, zeros)
            else:
                tensordict_reset.set(out_key, torch.where(reset.reshape(shape), zeros, prev))
        return tensordict_reset

    def transform_observation_spec(self, observation_spec):
        shape = observation_spec.shape
        device = observation_spec.device
        specs = {n: Unbounded(shape=(*shape, 1), dtype=torch.float32, device=device) for n in [*self.names, "length"]}
        observation_spec["episode"] = Composite(specs, shape=shape, device=device)
        return observation_spec

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:  # not meaningful outside an env
        return tensordict


def finished_episodes(data: TensorDictBase) -> dict[str, torch.Tensor]:
    """``{name: [n_finished]}`` totals of the episodes that end inside a collected batch."""
    done = data.get(("next", "done")).squeeze(-1)
    if not bool(done.any()):
        return {}
    episode = data.get(("next", "episode"))
    return {name: episode.get(name).squeeze(-1)[done] for name in episode.keys()}
