"""The uniformly random baseline, with the TensorDict interface of a learned policy."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from bearingrl.config import EnvConfig


class RandomPolicy(TensorDictModuleBase):
    """Uniformly random actions from the policy's own seeded generator.

    Reads the batch shape of the env's TensorDict (via ``"seeker"``) and writes ``"action"``:
    for a discrete env an ``int64 [*B]`` index uniform over the ``n_headings + 1`` actions
    (the null action included), for a continuous env ``float32 [*B, 2]`` uniform in
    ``[-1, 1]^2``. Its generator is separate from the env's, so the env's noise stream is the
    same whatever the policy draws.
    """

    def __init__(self, config: EnvConfig | None = None, seed: int = 0, device: torch.device | str = "cpu"):
        super().__init__()
        self.config = config if config is not None else EnvConfig()
        self.in_keys = ["seeker"]
        self.out_keys = ["action"]
        self.device = torch.device(device)
        self.generator = torch.Generator(device=self.device)
        self.set_seed(seed)

    def set_seed(self, seed: int) -> None:
        self.generator.manual_seed(int(seed))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        batch = tensordict.batch_size
        if self.config.action_space == "discrete":
            action = torch.randint(
                self.config.n_actions, batch, generator=self.generator, device=self.device, dtype=torch.int64
            )
        else:
            action = torch.rand((*batch, 2), generator=self.generator, device=self.device) * 2.0 - 1.0
        tensordict.set("action", action.to(tensordict.device) if tensordict.device is not None else action)
        return tensordict

    def __repr__(self) -> str:
        return f"RandomPolicy(action_space={self.config.action_space!r})"
