"""Evaluate a gymnasium-side policy (e.g. a stable-baselines3 model) on the fixed episodes.

``evaluate(gym_policy(model, **options), episodes=20)`` runs ``model.predict(obs,
deterministic=True)`` (or any callable ``obs -> actions``) on the project's evaluation
episodes, with the observations it was trained on: ``options`` are the observation options
given to ``gymnasium.make`` (``mean_cov``, ``egocentric``, ``frame_stack``, ``belief_grid``,
``flatten``) and the ``EnvConfig`` fields that change the observation or action interface.
The policy sees a batch of observations ``[B, ...]`` exactly as ``gymnasium.make_vec`` gives
them; it is scored like every other policy (``bearingrl.evaluation.evaluator``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from bearingrl.config import EnvConfig
from bearingrl.evaluation.policy_spec import PreparedPolicy


class GymPolicyModule(torch.nn.Module):
    """TensorDict module: gymnasium observations from the TensorDict -> ``predict`` -> ``"action"``."""

    def __init__(self, predict: Callable[[Any], Any], view, discrete: bool):
        super().__init__()
        self.predict = predict
        self.view = view
        self.discrete = discrete
        self.in_keys = list(view.keys)
        self.out_keys = ["action"]

    def forward(self, td):
        actions = np.asarray(self.predict(self.view(td)))
        batch = tuple(td.batch_size)
        if self.discrete:
            action = torch.as_tensor(actions.astype(np.int64).reshape(batch))
        else:
            action = torch.as_tensor(actions.astype(np.float32).reshape(*batch, 2))
        td.set("action", action.to(td.device) if td.device is not None else action)
        return td


def _predictor(model: Any) -> Callable[[Any], Any]:
    if hasattr(model, "predict"):
        return lambda obs: model.predict(obs, deterministic=True)[0]
    if callable(model):
        return model
    raise ValueError(f"model must have predict(obs, deterministic=True) or be callable, got {type(model).__name__}")


def gym_policy(model: Any, env_config: EnvConfig | None = None, label: str = "gym policy", **options: Any):
    """A ``PreparedPolicy`` for ``bearingrl.evaluation.evaluator``.

    Args:
        model: an object with ``predict(obs, deterministic=True) -> (actions, state)`` (a
            stable-baselines3 model) or a callable ``obs -> actions``.
        env_config: the evaluation world (default: the ``v1`` evaluation set's).
        label: the name in tables.
        **options: what was given to ``gymnasium.make`` for training; ``EnvConfig`` fields among
            them replace those of ``env_config``, reward options are ignored (every policy is
            scored on the same metrics).
    """
    from torchrl.envs import Compose

    from bearingrl.envs.features import observation_transforms
    from bearingrl.envs.gym_adapter import ObservationView, make_torchrl_env, split_options

    if env_config is None:
        from bearingrl.evaluation.eval_set import load_eval_set

        env_config = load_eval_set("v1").env
    env_fields = {f.name for f in dataclasses.fields(EnvConfig)}
    config_changes = {k: v for k, v in options.items() if k in env_fields}
    config = dataclasses.replace(env_config, **config_changes)
    _, gym_options = split_options({**dataclasses.asdict(config), **options})
    probe = make_torchrl_env(config, gym_options, (), "cpu")  # the observation spec, once
    view = ObservationView(probe.observation_spec, gym_options)
    predict = _predictor(model)
    discrete = config.action_space == "discrete"

    return PreparedPolicy(
        label=label,
        slug=label.replace(" ", "_"),
        make_module=lambda seed: GymPolicyModule(predict, view, discrete),
        env_config=config,
        make_transform=lambda: Compose(*observation_transforms(gym_options.features, config)),
        description=f"gymnasium policy {type(model).__name__}",
    )


__all__ = ["GymPolicyModule", "gym_policy"]
