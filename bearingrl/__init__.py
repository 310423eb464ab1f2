"""bearingrl: deep reinforcement learning for bearing-only radiolocation.

``from bearingrl import EnvConfig, RadiolocationEnv``. Importing the package registers the
gymnasium id ``bearingrl/Radiolocation-v0`` (``gymnasium.make`` and, batched,
``gymnasium.make_vec``); torchrl is imported only when a TorchRL class
is first used.
"""

from __future__ import annotations

from bearingrl.config import EnvConfig

__version__ = "0.1.0"
GYM_ID = "bearingrl/Radiolocation-v0"


def _register_gymnasium() -> None:
    try:
        import gymnasium
    except ImportError:  # pragma: no cover - gymnasium is a hard dependency
        return
    if GYM_ID not in gymnasium.registry:
        # No max_episode_steps here: the env truncates itself at its own horizon and reports it
        # as ``spec.max_episode_steps`` (a registered limit would cut a longer horizon short).
        gymnasium.register(
            id=GYM_ID,
            entry_point="bearingrl.envs.gym_adapter:RadiolocationGymEnv",
            vector_entry_point="bearingrl.envs.gym_vector:RadiolocationVectorEnv",
        )


_register_gymnasium()


def __getattr__(name: str):
    if name == "RadiolocationEnv":
        from bearingrl.envs.radiolocation import RadiolocationEnv

        globals()[name] = RadiolocationEnv  # later lookups skip this function
        return RadiolocationEnv
    raise AttributeError(f"module 'bearingrl' has no attribute {name!r}")


__all__ = ["EnvConfig", "RadiolocationEnv", "GYM_ID", "__version__"]
