"""The off-policy training loop shared by DQN, DDPG, TD3 and SAC: factories, logging, checkpoints.

``OffPolicyTrainer(load_train_config("td3")).run()`` trains (the shipped td3 config);
``--resume`` continues from ``bearingrl.training.checkpoint``; ``load_policy(path)``
(``bearingrl.training.policy_io``) loads a trained policy for evaluation. Heavy modules are
imported on first use.
"""

from __future__ import annotations

_WHERE = {
    "OffPolicyTrainer": "bearingrl.training.trainer",
    "load_policy": "bearingrl.training.policy_io",
    "load_train_config": "bearingrl.training.config",
}


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'bearingrl.training' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(_WHERE[name]), name)
    globals()[name] = value  # later lookups skip this function
    return value


__all__ = ["OffPolicyTrainer", "load_policy", "load_train_config"]
