"""The belief-MDP as a batched TorchRL environment.

Observation keys: ``"belief"`` ``[*B, m_obs, m_obs]`` (normalised particle histogram,
row = north bin, column = east bin) and ``"seeker"`` ``[*B, 4]`` = ``[n/L, e/L, sin h, cos h]``.
Every step also writes the reward terms ``("reward_terms", "entropy" | "tracking" |
"collision")`` (each in [0, 1]) and the metrics ``("info", "tracking_error")`` (m),
``("info", "near_collision")`` (bool, true target within d), ``("info", "entropy_norm")``.
With ``emit_state=True`` the privileged ``("state", "particles")`` ``[*B, N, 4]``,
``("state", "weights")`` ``[*B, N]``, ``("state", "target")`` ``[*B, 4]`` and
``("state", "seeker")`` ``[*B, 3]`` (n, e, h rad) are added.

With ``K = EnvConfig.n_emitters > 1`` emitters (``bearingrl.sim.emitters``) the beliefs stack:
``"belief"`` is ``[*B, K, m_obs, m_obs]``, the state keys ``[*B, K, N, 4]``, ``[*B, K, N]`` and
``[*B, K, 4]`` (the seeker stays ``[*B, 3]``); the reward, its terms, ``tracking_error`` and
``entropy_norm`` are means over the emitters, ``near_collision`` says whether any emitter is
within d, and ``("info", "tracking_error_emitters")`` ``[*B, K]`` holds each emitter's error.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase

from bearingrl._compat import Bounded, Categorical, Composite, EnvBase, Unbounded, new_tensordict
from bearingrl.config import EnvConfig
from bearingrl.envs.actions import check_continuous, check_discrete_range, check_discrete_shape
from bearingrl.sim import TABLE_COLUMNS, BeliefSummary, SimState, make_simulator, step_table
from bearingrl.sim.emitters import emitter_axis, join_near_collision, join_table, to_rows
from bearingrl.sim.randomize import (
    FILTER_PARAMETER_NAMES,
    EpisodeParams,
    draw_episode_params,
    episode_simulator,
    filter_parameters,
    fixed_episode_params,
)
from bearingrl.sim.sensors import FrontBackSensor
from bearingrl.sim.world import discrete_directions

_TABLE_WIDTH = len(TABLE_COLUMNS)
_TABLE_SPLIT = (1, 1, 1, 1, 1, 1, 4)  # 6 scalar columns, then the 4 of the "seeker" observation


def reads_state(module) -> bool:
    """Whether a TensorDict module (a planner, a policy) reads the privileged ``("state", ...)``
    keys, judged by its ``in_keys``: its env must then be built with ``emit_state=True``."""
    keys = getattr(module, "in_keys", None) or []
    return any((key if isinstance(key, tuple) else (key,))[0] == "state" for key in keys)


class RadiolocationEnv(EnvBase):
    """Bearing-only radiolocation with a particle-filter belief, batched over ``batch_size``.

    Args:
        config: the world, sensor, filter and reward parameters.
        batch_size: ``[]`` or ``[B]``; every environment is simulated independently.
        device: where all tensors live.
        seed: seeds the env's own ``torch.Generator``; ``None`` draws one from torch's RNG.
        emit_state: also output the privileged particles, weights, target and raw seeker pose.
        validate_actions: check every action's shape, finiteness and range (clear errors).
            ``False`` skips the finiteness and range checks (not the shape): the simulator then
            reads a continuous action with a NaN or an infinity as the null action on every
            backend, and a discrete index outside ``[0, n_headings]`` raises ``IndexError``
            (a negative one counts from the end, as numpy indexing does). No backend reads or
            writes out of bounds whatever the action (docs/model.md, section 6).
    """

    batch_locked = True

    def __init__(
        self,
        config: EnvConfig | None = None,
        batch_size: Sequence[int] | torch.Size = (),
        device: torch.device | str = "cpu",
        seed: int | None = 0,
        emit_state: bool = False,
        validate_actions: bool = True,
    ):
        config = config if config is not None else EnvConfig()
        if not isinstance(config, EnvConfig):
            raise TypeError(f"config must be an EnvConfig, got {type(config).__name__}")
        config.validate()
        batch_size = torch.Size(batch_size)
        if len(batch_size) > 1:
            raise ValueError(f"batch_size must be [] or [B], got {list(batch_size)}")
        if len(batch_size) == 1 and batch_size[0] < 1:
            raise ValueError(f"batch_size must be [] or [B] with B >= 1, got {list(batch_size)}")
        super().__init__(device=device, batch_size=batch_size)
        self.config = config
        self.simulator = self._base_simulator = make_simulator(config)
        # config.randomize: each episode's world, per env (drawn at every reset; docs/model.md, section 8)
        self._episode: EpisodeParams | None = None
        self._fixed_filter_parameters: torch.Tensor | None = None  # without randomize: computed once
        mixed = "front_back_prob" in (config.randomize or {})  # the sensor type drawn per episode
        self._front_back_sensor = FrontBackSensor.from_config(config) if mixed else None
        self.emit_state = emit_state
        self.validate_actions = validate_actions
        self._n_envs = batch_size.numel() if len(batch_size) else 1
        self._k = config.n_emitters  # the simulator runs n_envs * K rows (sim.emitters)
        self._rng = torch.Generator(device=self.device)
        self._directions = discrete_directions(config.n_headings).to(self.device)
        self._velocities = self._directions * config.seeker_speed_mps  # [n_actions, 2] m/s
        # CPU: discrete actions are checked and looked up in numpy (a torch call costs 3-8 us here).
        self._velocities_np = self._velocities.numpy() if self.device.type == "cpu" else None
        self._sim_state: SimState | None = None
        self._steps = torch.zeros(self._n_envs, dtype=torch.int64, device=self.device)
        self._make_specs()
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.set_seed(seed)

    # ------------------------------------------------------------------ specs

    def _make_specs(self) -> None:
        bs, cfg, dev = self.batch_size, self.config, self.device
        unit = dict(dtype=torch.float32, device=dev)
        flag = dict(dtype=torch.bool, device=dev)
        k = emitter_axis(cfg.n_emitters)
        obs = Composite(
            belief=Bounded(0.0, 1.0, shape=(*bs, *k, cfg.obs_bins, cfg.obs_bins), **unit),
            seeker=Bounded(-1.0, 1.0, shape=(*bs, 4), **unit),
            reward_terms=Composite(
                entropy=Bounded(0.0, 1.0, shape=(*bs, 1), **unit),
                tracking=Bounded(0.0, 1.0, shape=(*bs, 1), **unit),
                collision=Bounded(0.0, 1.0, shape=(*bs, 1), **unit),
                shape=bs,
                device=dev,
            ),
            info=Composite(
                tracking_error=Unbounded(shape=(*bs, 1), **unit),
                near_collision=Categorical(2, shape=(*bs, 1), **flag),
                entropy_norm=Bounded(0.0, 1.0, shape=(*bs, 1), **unit),
                shape=bs,
                device=dev,
            ),
            shape=bs,
            device=dev,
        )
        if k:
            obs["info", "tracking_error_emitters"] = Unbounded(shape=(*bs, *k), **unit)
        if self.emit_state:
            n = cfg.n_particles
            obs["state"] = Composite(
                particles=Unbounded(shape=(*bs, *k, n, 4), **unit),
                weights=Bounded(0.0, 1.0, shape=(*bs, *k, n), **unit),
                target=Unbounded(shape=(*bs, *k, 4), **unit),
                seeker=Unbounded(shape=(*bs, 3), **unit),
                shape=bs,
                device=dev,
            )
        self.observation_spec = obs
        if cfg.action_space == "discrete":
            self.action_spec = Categorical(cfg.n_actions, shape=bs, dtype=torch.int64, device=dev)
        else:
            self.action_spec = Bounded(-1.0, 1.0, shape=(*bs, 2), **unit)
        self.reward_spec = Unbounded(shape=(*bs, 1), **unit)
        self.done_spec = Composite(
            done=Categorical(2, shape=(*bs, 1), **flag),
            terminated=Categorical(2, shape=(*bs, 1), **flag),
            truncated=Categorical(2, shape=(*bs, 1), **flag),
            shape=bs,
            device=dev,
        )

    # ------------------------------------------------------------------ seeding

    def _set_seed(self, seed: int | None) -> None:
        if seed is not None:
            self._rng.manual_seed(int(seed))

    @property
    def generator(self) -> torch.Generator:
        """The env's own random number generator (all sim randomness comes from it)."""
        return self._rng

    # ------------------------------------------------------------------ simulator state, resume snapshots

    @property
    def sim_state(self) -> SimState:
        """The current simulator state (privileged: particles and the true target)."""
        if self._sim_state is None:
            raise RuntimeError("RadiolocationEnv: call reset() before reading the state")
        return self._sim_state

    @property
    def is_reset(self) -> bool:
        """Whether ``reset()`` has run (so there is a simulator state to read or snapshot)."""
        return self._sim_state is not None

    def get_resume_snapshot(self) -> dict:
        """A copy of everything an episode in progress needs to continue exactly: the simulator
        state, the step counts, the generator state and each env's randomized world (for
        checkpoints)."""
        st = self.sim_state
        return {
            "seeker": st.seeker.clone(),
            "target": st.target.clone(),
            "particles": st.particles.clone(),
            "logw": None if st.logw is None else st.logw.clone(),
            "steps": self._steps.clone(),
            "generator": self._rng.get_state(),
            "episode_params": None if self._episode is None else self._episode.state_dict(),
        }

    def restore_resume_snapshot(self, snapshot: dict) -> None:
        """Restore what ``get_resume_snapshot`` returned (shapes must match this env)."""
        n, particles = self._n_envs * self._k, snapshot["particles"]
        if tuple(particles.shape) != (4, n, self.config.n_particles):
            raise ValueError(
                f"resume snapshot has particles of shape {list(particles.shape)}, "
                f"this env needs {[4, n, self.config.n_particles]}"
            )
        dev = self.device
        logw = snapshot.get("logw")
        self._sim_state = SimState(
            snapshot["seeker"].to(dev).clone(),
            snapshot["target"].to(dev).clone(),
            particles.to(dev).clone(),
            None if logw is None else logw.to(dev).clone(),
        )
        self._steps = snapshot["steps"].to(dev).clone()
        self._rng.set_state(snapshot["generator"])
        episode = snapshot.get("episode_params")
        if (episode is None) != (self.config.randomize is None):
            raise ValueError("resume snapshot and env disagree on EnvConfig.randomize (one randomizes, one does not)")
        if episode is not None:
            self._set_episode(EpisodeParams.from_state_dict(episode, dev))

    @property
    def filter_parameters(self) -> torch.Tensor:
        """``[*batch_size, 3]``: what the filter of each env's episode assumes (its bearing noise,
        prior speed range and sensor, ``sim.randomize.FILTER_PARAMETER_NAMES``); constant
        columns unless ``config.randomize`` is set."""
        width = len(FILTER_PARAMETER_NAMES)
        if self._episode is not None:
            return filter_parameters(self._episode).view(*self.batch_size, width)
        if self._fixed_filter_parameters is None:
            fixed = fixed_episode_params(self.config, self._n_envs, self.device)
            self._fixed_filter_parameters = filter_parameters(fixed).view(*self.batch_size, width)
        return self._fixed_filter_parameters

    def _set_episode(self, episode: EpisodeParams) -> None:
        self._episode = episode
        self.simulator = episode_simulator(self._base_simulator, episode, self._front_back_sensor)

    @property
    def step_counts(self) -> torch.Tensor:
        """Steps taken in the current episode of every env, ``int64 [n_envs]``."""
        return self._steps

    # ------------------------------------------------------------------ actions

    def action_to_velocity(self, action: torch.Tensor) -> torch.Tensor:
        """Map a batch of actions (``[n_envs]`` indices or ``[n_envs, 2]``) to velocities (m/s).

        A continuous action is scaled into the unit disc (``a / max(|a|, 1)``) and times
        ``seeker_speed_mps``, for any finite magnitude: the norm is taken of ``a / m`` with
        ``m = max(max_i |a_i|, 1)``, so it cannot overflow (``|a|^2`` does in float32 beyond
        about 1e19). Actions inside the unit square give the same bits as the plain formula.
        """
        if self.config.action_space == "discrete":
            return self._velocities[action]
        speed = self.config.seeker_speed_mps
        largest = action.abs().amax(-1, keepdim=True).clamp(min=1.0)
        unit = action / largest  # exact (division by 1) inside the unit square
        # |a| / m = |unit| and max(|a|, 1) / m = max(|unit|, 1 / m): a / max(|a|, 1) = unit / that
        norm = torch.maximum(torch.linalg.vector_norm(unit, dim=-1, keepdim=True), largest.reciprocal())
        return unit * (speed / norm)

    def _check_action(self, action: torch.Tensor) -> torch.Tensor:
        """The action as ``[n_envs]`` int64 or ``[n_envs, 2]`` float (``bearingrl.envs.actions``;
        ``validate_actions=False`` skips the range and finiteness checks, not the shape)."""
        if self.config.action_space == "discrete":
            action = check_discrete_shape(action, self.batch_size)
            if self.validate_actions:
                low, high = (int(x) for x in torch.aminmax(action))
                check_discrete_range(low, high, self.config.n_actions)
            return action.reshape(self._n_envs).long()
        return check_continuous(action, self.batch_size, finite=self.validate_actions).reshape(self._n_envs, 2)

    def _step_velocity(self, action: torch.Tensor) -> torch.Tensor:
        """The checked action's velocity ``[n_envs, 2]`` (m/s). Discrete actions on the CPU are
        checked and looked up in numpy: one torch call instead of five."""
        if self._velocities_np is None or self.config.action_space != "discrete" or action.requires_grad:
            return self.action_to_velocity(self._check_action(action))
        index = check_discrete_shape(action, self.batch_size).numpy().reshape(self._n_envs)
        if not self.validate_actions:
            return torch.from_numpy(self._velocities_np[index])
        low = int(index.min())
        if low < 0:  # numpy would wrap a negative index
            check_discrete_range(low, int(index.max()), self.config.n_actions)
        try:  # the lookup checks the upper bound
            return torch.from_numpy(self._velocities_np[index])
        except IndexError:
            check_discrete_range(low, int(index.max()), self.config.n_actions)  # raises the named ValueError
            raise

    # ------------------------------------------------------------------ reset / step

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        n = self._n_envs
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(n)
        if self.config.randomize is not None:  # new worlds for the envs that start an episode
            drawn = draw_episode_params(self.config, n, self._rng, self.device)
            self._set_episode(drawn if self._episode is None or mask is None else self._episode.where(mask, drawn))
        fresh = self.simulator.initial_state(n, self._rng, self.device)
        if self._sim_state is None or mask is None:
            self._sim_state = fresh
            self._steps.zero_()
        else:
            self._sim_state = self._sim_state.where(to_rows(mask, self._k), fresh)
            self._steps = torch.where(mask, torch.zeros_like(self._steps), self._steps)
        summary = self.simulator.summarise(self._sim_state)
        out = self._observation(summary)
        false = torch.zeros(*self.batch_size, 3, dtype=torch.bool, device=self.device)
        out["done"], out["terminated"], out["truncated"] = false.split(1, -1)
        return new_tensordict(out, self.batch_size, self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._sim_state is None:
            raise RuntimeError("RadiolocationEnv: call reset() before step()")
        velocity = to_rows(self._step_velocity(tensordict.get("action")), self._k)
        self._sim_state, _, summary = self.simulator.step_and_summarise(self._sim_state, velocity, self._rng)
        self._steps = self._steps + 1
        out = self._observation(summary, with_reward=True)
        truncated = self._column(self._steps >= self.config.horizon)
        out["done"] = truncated
        out["terminated"] = torch.zeros_like(truncated)
        out["truncated"] = truncated.clone()
        return new_tensordict(out, self.batch_size, self.device)

    def _column(self, per_env: torch.Tensor) -> torch.Tensor:
        """``[n_envs]`` -> ``[*batch_size, 1]``."""
        return per_env.view(*self.batch_size, 1)

    def _observation(self, summary: BeliefSummary, with_reward: bool = False) -> dict:
        bs = self.batch_size
        st = self._sim_state
        table = summary.table if summary.table is not None else step_table(st, summary, self.simulator.params)
        k = self._k
        table = join_table(table, k)  # the means over each env's emitters (K = 1: the table itself)
        # Every small key is a view of one [*B, 10] table (TABLE_COLUMNS): one split, no op per key.
        entropy, tracking, collision, error, entropy_norm, reward, seeker = table.view(*bs, _TABLE_WIDTH).split(
            _TABLE_SPLIT, -1
        )
        out = {
            # float32 sums of masses can exceed 1 by an ulp; the spec is Bounded(0, 1)
            "belief": summary.belief.clamp(max=1.0).view(*bs, *emitter_axis(k), *summary.belief.shape[1:]),
            "seeker": seeker,
            "reward_terms": {"entropy": entropy, "tracking": tracking, "collision": collision},
            "info": {
                "tracking_error": error,
                "near_collision": self._column(join_near_collision(summary.near_collision, k)),
                "entropy_norm": entropy_norm,
            },
        }
        if k > 1:
            out["info"]["tracking_error_emitters"] = summary.tracking_error_m.view(*bs, k)
        if with_reward:
            out["reward"] = reward
        if self.emit_state:
            n, emitters = self.config.n_particles, emitter_axis(k)
            weights = (
                torch.full((self._n_envs * k, n), 1.0 / n, device=self.device)
                if st.logw is None
                else torch.softmax(st.logw, -1)
            )
            out["state"] = {
                "particles": st.particles.permute(1, 2, 0).reshape(*bs, *emitters, n, 4),
                "weights": weights.reshape(*bs, *emitters, n),
                "target": st.target.reshape(*bs, *emitters, 4),
                "seeker": st.seeker[::k].reshape(*bs, 3),
            }
        return out
