"""The off-policy training loop shared by DQN, DDPG, TD3 and SAC: factories, logging, checkpoints.

``OffPolicyTrainer(load_train_config("td3")).run()`` trains (the shipped td3 config);
``--resume`` continues from ``bearingrl.training.checkpoint``; ``load_policy(path)``
(``bearingrl.training.policy_io``) loads a trained policy for evaluation. Heavy modules are
imported on first use.
"""

from __future__ import annotations


def __getattr__(name: str):
    if name == "OffPolicyTrainer":
        from bearingrl.training.trainer import OffPolicyTrainer

        return OffPolicyTrainer
    if name == "load_policy":
        from bearingrl.training.policy_io import load_policy

        return load_policy
    if name == "load_train_config":
        from bearingrl.training.config import load_train_config

        return load_train_config
    raise AttributeError(f"module 'bearingrl.training' has no attribute {name!r}")


__all__ = ["OffPolicyTrainer", "load_policy", "load_train_config"]
