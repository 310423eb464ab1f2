"""One rule for valid actions: the env refuses exactly what the evaluator refuses, with the same words."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from bearingrl import EnvConfig, RadiolocationEnv
from bearingrl.envs.actions import check_action
from bearingrl.evaluation.evaluator import check_action as check_policy_action
from bearingrl.evaluation.policy_spec import PolicyError

SMALL = dict(n_particles=50, bins=10, obs_bins=5, horizon=5)
B = torch.Size([3])

BAD = [
    ("discrete", torch.zeros(3), r"action must be an integer tensor of shape \[3\], got dtype torch\.float32"),
    ("discrete", torch.zeros(3, dtype=torch.bool), r"an integer tensor of shape \[3\], got dtype torch\.bool"),
    ("discrete", torch.zeros(3, 2, dtype=torch.int64), r"action must have shape \[3\] \(or \[3, 1\]\), got \[3, 2\]"),
    ("discrete", torch.tensor([0, 25, 1]), r"action must be in \[0, 24\] \(n_headings \+ null\), got 25"),
    ("discrete", torch.tensor([0, -1, 1]), r"action must be in \[0, 24\] \(n_headings \+ null\), got -1"),
    ("continuous", torch.zeros(3, 3), r"action must have shape \[3, 2\], got \[3, 3\]"),
    ("continuous", torch.tensor([[0.0, 1.0], [float("nan"), 0.0], [0.0, 0.0]]), r"action must be finite"),
]


@pytest.mark.parametrize("space, action, message", BAD)
def test_the_env_and_the_evaluator_refuse_the_same_actions_with_the_same_message(space, action, message):
    config = EnvConfig(action_space=space, **SMALL)
    with pytest.raises(ValueError, match=message):
        check_action(action, config, B)
    env = RadiolocationEnv(config, batch_size=B, seed=0)
    td = env.reset()
    td["action"] = action
    with pytest.raises(ValueError, match=message):
        env.step(td)
    with pytest.raises(PolicyError, match=r"^policy .p.: .*" + message):
        check_policy_action("p", TensorDict({"action": action}, batch_size=B), config, B)


def test_valid_actions_pass_in_the_shape_the_env_reads():
    discrete = EnvConfig(**SMALL)
    assert check_action(torch.tensor([[0], [24], [3]]), discrete, B).shape == B
    continuous = EnvConfig(action_space="continuous", **SMALL)
    out = check_action(torch.ones(3, 2, dtype=torch.int64), continuous, B)  # cast, as the env does
    assert out.dtype == torch.float32 and out.shape == (3, 2)
