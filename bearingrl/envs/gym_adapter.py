"""A gymnasium view of the radiolocation environment (numpy observations).

``gymnasium.make("bearingrl/Radiolocation-v0", **options)`` once ``bearingrl`` is imported.
``options`` are ``EnvConfig`` fields (the world, sensor, filter, reward weights) and the
observation and reward options of the training config (``GYM_OPTIONS``):

- ``mean_cov`` (bool): add ``"belief_features"`` ``Box(-f32max, f32max, (11,))``, the belief mean,
  spread and the mean's offset in the seeker's frame (``bearingrl.envs.features``);
- ``egocentric`` (bool): the grid is ``"belief_ego"`` (the belief in the seeker's frame)
  instead of ``"belief"``;
- ``frame_stack`` (int in [1, 16]): stack the last K observations (grid ``(K, m, m)``, vectors
  ``(K * D,)``);
- ``belief_grid`` (bool, default true): include the grid at all (false needs ``mean_cov``);
- ``flatten`` (bool): one ``Box`` (the grid flattened, then the vectors) instead of a ``Dict``;
- ``reward`` (a name of ``bearingrl.envs.transforms.REWARD_TRANSFORMS``), ``reward_params``
  (its parameters), ``reward_loc`` and ``reward_scale``: the agent gets
  ``(shaped reward - reward_loc) * reward_scale``; ``info["reward_raw"]`` keeps the un-shaped
  eq. 10 objective.

With no option the observation is ``Dict("belief": Box(0, 1, (m, m)), "seeker": Box(-1, 1,
(4,)))``. Actions are ``Discrete(n_headings + 1)`` or ``Box(-1, 1, (2,))``, checked by the same
rules and with the same messages as ``RadiolocationEnv``. Rewards are floats; episodes end by
truncation at the horizon (``terminated`` is always False, ``spec.max_episode_steps`` is the
horizon) and stepping on without ``reset()`` raises ``gymnasium.error.ResetNeeded``. ``info``
holds the reward terms and metrics as floats. ``render_mode="rgb_array"`` draws the particles,
the tracks and the safe-distance circle (``bearingrl.evaluation.episode_plot``).

The backend is ``fused`` (one numba kernel per step) where it runs (the CPU, the bearing and
front/back sensors, no ``randomize``, numba importable) and ``eager`` elsewhere, unless
``backend=...`` is given (``default_backend``).

Seeding follows gymnasium: ``reset(seed=s)`` reseeds ``np_random``, and every ``reset()``
seeds the simulator's generator from ``np_random``, so unseeded envs play different episodes
and a seeded env replays the same ones.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces

from bearingrl.config import EnvConfig
from bearingrl.envs.features import FeaturesConfig, observation_keys

GYM_OPTIONS = (
    "mean_cov",
    "egocentric",
    "frame_stack",
    "belief_grid",
    "flatten",
    "reward",
    "reward_params",
    "reward_loc",
    "reward_scale",
)
RENDER_FPS = 8
_INFO_KEYS = (
    ("reward_entropy", ("reward_terms", "entropy")),
    ("reward_tracking", ("reward_terms", "tracking")),
    ("reward_collision", ("reward_terms", "collision")),
    ("reward_raw", "reward_raw"),
    ("tracking_error", ("info", "tracking_error")),
    ("entropy_norm", ("info", "entropy_norm")),
)


@dataclass(frozen=True)
class GymOptions:
    """The gymnasium-side observation and reward options (see the module docstring)."""

    features: FeaturesConfig = field(default_factory=FeaturesConfig)
    belief_grid: bool = True
    flatten: bool = False
    reward: str = "none"
    reward_params: Mapping[str, Any] = field(default_factory=dict)
    reward_loc: float = 0.0
    reward_scale: float = 1.0

    def __post_init__(self) -> None:
        from bearingrl.envs.make import check_reward_options

        for name in ("belief_grid", "flatten"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")
        if not self.belief_grid and not self.features.mean_cov:
            raise ValueError("belief_grid=False (no belief grid in the observation) needs mean_cov=True")
        check_reward_options(self.reward, self.reward_params, self.reward_loc, self.reward_scale)


def default_backend(config: EnvConfig, device: Any = "cpu") -> str:
    """The backend of a gymnasium env built without ``backend=...``: ``"fused"`` where its
    kernels run ``config`` on ``device`` without a fallback, ``"eager"`` elsewhere."""
    if config.randomize is not None:
        return "eager"
    from bearingrl.sim import fused_unavailable
    from bearingrl.sim.factory import sim_params_from_config
    from bearingrl.sim.sensors import sensor_from_config

    reason = fused_unavailable(sim_params_from_config(config), sensor_from_config(config), device)
    return "eager" if reason else "fused"


def split_options(options: Mapping[str, Any], device: Any = "cpu") -> tuple[EnvConfig, GymOptions]:
    """``(EnvConfig, GymOptions)`` from ``gymnasium.make`` keyword arguments (the backend
    ``default_backend``'s where none is given); unknown names raise ``ValueError`` listing the
    valid ones."""
    env_fields = {f.name for f in dataclasses.fields(EnvConfig)}
    unknown = sorted(set(options) - env_fields - set(GYM_OPTIONS))
    if unknown:
        raise ValueError(
            f"unknown option(s) {unknown}; valid options: {list(GYM_OPTIONS)}, render_mode, device "
            f"and the EnvConfig fields {sorted(env_fields)}"
        )
    config = EnvConfig(**{k: v for k, v in options.items() if k in env_fields})
    config.validate()
    if "backend" not in options:
        config = dataclasses.replace(config, backend=default_backend(config, device))
    feature_names = ("mean_cov", "egocentric", "frame_stack")
    features = FeaturesConfig(**{k: options[k] for k in feature_names if k in options})
    rest = {k: options[k] for k in GYM_OPTIONS if k in options and k not in feature_names}
    if rest.get("reward_params") is None:
        rest.pop("reward_params", None)
    return config, GymOptions(features=features, **rest)


def make_torchrl_env(config: EnvConfig, options: GymOptions, batch_size=(), device="cpu", seed: int | None = 0):
    """The TorchRL ``TransformedEnv`` a gymnasium env with these options runs on."""
    from bearingrl.envs.make import make_radiolocation_env

    return make_radiolocation_env(
        config,
        batch_size,
        features=options.features,
        reward=options.reward,
        reward_params=options.reward_params,
        reward_loc=options.reward_loc,
        reward_scale=options.reward_scale,
        device=device,
        seed=seed,
    )


def _box(spec) -> spaces.Box:
    """The TorchRL spec's box (an ``Unbounded`` spec spans the float32 range, as in TorchRL;
    gymnasium's checker warns about infinite bounds)."""
    return spaces.Box(
        spec.space.low.detach().cpu().numpy().astype(np.float32),
        spec.space.high.detach().cpu().numpy().astype(np.float32),
        shape=tuple(spec.shape),
        dtype=np.float32,
    )


class ObservationView:
    """Turns the TorchRL env's TensorDict (batch ``[]`` or ``[B]``) into gymnasium observations
    (numpy ``float32``, clipped to the space's bounds)."""

    def __init__(self, unbatched_spec, options: GymOptions):
        grid, vectors = observation_keys(options.features)
        self.keys = ([grid] if options.belief_grid else []) + vectors
        self.boxes = {key: _box(unbatched_spec[key]) for key in self.keys}
        self.flatten = options.flatten
        if self.flatten:
            low = np.concatenate([self.boxes[k].low.reshape(-1) for k in self.keys])
            high = np.concatenate([self.boxes[k].high.reshape(-1) for k in self.keys])
            self.space: spaces.Space = spaces.Box(low, high, dtype=np.float32)
        else:
            self.space = spaces.Dict({k: self.boxes[k] for k in self.keys})

    def __call__(self, td) -> np.ndarray | dict[str, np.ndarray]:
        lead = tuple(td.batch_size)
        out = {}
        for key in self.keys:
            box = self.boxes[key]
            value = td.get(key).detach().cpu().numpy().astype(np.float32, copy=True)
            np.clip(value, box.low, box.high, out=value)  # float32 sums can pass a bound by an ulp
            out[key] = value
        if self.flatten:
            return np.concatenate([out[k].reshape(*lead, -1) for k in self.keys], axis=-1)
        return out


def step_info(td) -> dict[str, np.ndarray]:
    """The reward terms and metrics of a TensorDict (batch ``[]`` or ``[B]``) as numpy arrays
    of shape ``batch``: float64 values and the bool ``near_collision``."""
    lead = tuple(td.batch_size)
    info = {}
    for name, key in _INFO_KEYS:
        value = td.get(key, None)
        if value is not None:
            info[name] = value.detach().cpu().numpy().astype(np.float64).reshape(lead)
    info["near_collision"] = td.get(("info", "near_collision")).detach().cpu().numpy().reshape(lead).astype(bool)
    return info


def action_tensor(action: Any, discrete: bool, batch_shape: list[int]) -> torch.Tensor:
    """A tensor for ``RadiolocationEnv``'s own checks (which give the messages); only what the
    env cannot even receive (a string, ``None``, an object) is refused here, in its words."""
    if isinstance(action, torch.Tensor):
        return action
    array = np.asarray(action)
    if array.dtype.kind not in "biuf":
        what = f"an integer tensor of shape {batch_shape}" if discrete else f"a tensor of shape {[*batch_shape, 2]}"
        raise ValueError(f"action must be {what}, got {type(action).__name__} {action!r}")
    if not discrete and array.dtype.kind == "f":
        array = array.astype(np.float32)
    return torch.from_numpy(np.ascontiguousarray(array))


def gym_action_space(config: EnvConfig) -> spaces.Space:
    """One env's action space: ``Discrete(n_actions)`` for the discrete headings, else the
    continuous heading, a ``Box(-1, 1, (2,))``."""
    if config.action_space == "discrete":
        return spaces.Discrete(config.n_actions)
    return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)


class HorizonSpec:
    """``spec`` for the gymnasium envs here: ``gymnasium.make``/``make_vec`` record the registered
    spec (``max_episode_steps`` None: the env truncates itself, so no ``TimeLimit`` is stacked on
    top); it reports the horizon of this env's ``config``."""

    _spec = None

    @property
    def spec(self):
        return self._spec

    @spec.setter
    def spec(self, value) -> None:
        self._spec = None if value is None else dataclasses.replace(value, max_episode_steps=self.config.horizon)


class RadiolocationGymEnv(HorizonSpec, gymnasium.Env):
    """Gymnasium adapter over one (unbatched) ``RadiolocationEnv`` and its transforms.

    Args:
        render_mode: ``None`` or ``"rgb_array"`` (an ``[H, W, 3]`` uint8 picture of the state).
        device: where the TorchRL env runs.
        **options: ``EnvConfig`` fields and ``GYM_OPTIONS`` (see the module docstring).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": RENDER_FPS}

    def __init__(self, render_mode: str | None = None, device: str = "cpu", **options: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.config, self.options = split_options(options, device)
        self.render_mode = render_mode
        self._env = make_torchrl_env(self.config, self.options, (), device)
        self._view = ObservationView(self._env.observation_spec, self.options)
        self.observation_space = self._view.space
        self._discrete = self.config.action_space == "discrete"
        self.action_space = gym_action_space(self.config)
        self._td = None
        self._ended = False
        self._frames: list[dict[str, np.ndarray]] = []
        self._figure = None

    @property
    def torchrl_env(self):
        """The TorchRL ``TransformedEnv`` this adapter steps."""
        return self._env

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._env.set_seed(int(self.np_random.integers(2**63 - 1)))
        self._td = self._env.reset()
        self._ended = False
        self._frames = []
        self._record_frame()
        return self._view(self._td), self._info(self._td)

    def step(self, action):
        if self._td is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        if self._ended:
            raise gymnasium.error.ResetNeeded(
                f"the episode was truncated at the horizon ({self.config.horizon} steps); call reset() before step()"
            )
        self._td.set("action", action_tensor(action, self._discrete, []))
        out = self._env.step(self._td).get("next")
        self._td = out
        truncated = bool(out.get("truncated"))
        self._ended = truncated or bool(out.get("terminated"))
        self._record_frame()
        return self._view(out), float(out.get("reward")), False, truncated, self._info(out)

    @staticmethod
    def _info(td) -> dict[str, Any]:
        info = step_info(td)
        return {k: bool(v) if v.dtype == bool else float(v) for k, v in info.items()}

    # ------------------------------------------------------------------ rendering

    def _record_frame(self) -> None:
        if self.render_mode is None:
            return
        state = self._env.base_env.sim_state
        if self._frames:  # only the latest state's particles are drawn
            self._frames[-1].pop("particles", None)
        self._frames.append(
            {
                "particles": state.particles[:, 0, :].T.detach().cpu().numpy().copy(),
                "seeker": state.seeker[0].detach().cpu().numpy().copy(),
                "target": state.target[0].detach().cpu().numpy().copy(),
            }
        )

    def render(self) -> np.ndarray | None:
        """The current state as an ``[H, W, 3]`` uint8 array (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' to make()")
            return None
        if not self._frames:
            raise gymnasium.error.ResetNeeded("call reset() before render()")
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        from bearingrl.evaluation.episode_plot import draw_snapshot

        if self._figure is None:
            self._figure = Figure(figsize=(5, 5), dpi=80)
            FigureCanvasAgg(self._figure)
            self._figure.add_subplot()
        ax = self._figure.axes[0]
        ax.clear()
        t = len(self._frames) - 1
        draw_snapshot(ax, {"config": self.config, "frames": self._frames}, t, legend=True)
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        self._figure.tight_layout()
        canvas = self._figure.canvas
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        self._figure = None
        super().close()


__all__ = [
    "GYM_OPTIONS",
    "GymOptions",
    "HorizonSpec",
    "ObservationView",
    "RadiolocationGymEnv",
    "action_tensor",
    "gym_action_space",
    "make_torchrl_env",
    "default_backend",
    "split_options",
    "step_info",
]
