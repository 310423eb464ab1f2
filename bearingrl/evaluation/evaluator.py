"""Run a policy on the fixed evaluation episodes and measure it (docs/model.md, section 5: the metrics).

``evaluate(policy, env_config, episodes, seed)`` simulates the episodes in batched
``RadiolocationEnv``s of ``chunk_size`` episodes (chunk seeds from ``chunk_seeds``). The env
draws all its randomness from its own generator and independently of the actions, so every
policy sees the same initial seeker and target and the same sensor and filter noise stream;
policies draw from their own generators. Metrics come from the ``("reward_terms", ...)`` and
``("info", ...)`` keys of every step, never from the policy's reward, so a policy trained on a
shaped reward is scored on the seed's eq. 10 objective.

Same inputs, same machine, same thread count -> bit-identical per-episode metrics.
Decision latency is measured separately (``measure_latency``): it is not deterministic.
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bearingrl.config import EnvConfig
from bearingrl.envs.actions import check_action as check_env_action
from bearingrl.evaluation.eval_set import EvalSet, chunk_seeds
from bearingrl.evaluation.policy_spec import PolicyError, PolicySpec, PreparedPolicy, prepare_policy
from bearingrl.stats.metrics import Estimate, StepRecords, aggregate, check_lost_track_m, episode_metrics

DEFAULT_SEED = 20240601


@dataclass
class EvaluationResult:
    """Everything one policy's evaluation produced.

    ``per_episode``: metric name -> ``[E]``; ``summary``: metric name -> ``Estimate``;
    ``records``: the per-step ``StepRecords`` ``[E, T]``; ``episode``: the recorded first
    episode (frames for figures) or None; ``latency``: filled by ``measure_latency``.
    """

    label: str
    slug: str
    description: str
    env_config: EnvConfig
    seeds: list[tuple[int, int]]
    per_episode: dict[str, np.ndarray]
    summary: dict[str, Estimate]
    records: StepRecords
    episode: dict[str, Any] | None = None
    latency: dict[str, float] = field(default_factory=dict)
    wall_s: float = 0.0
    privileged: bool = False  # the policy reads the true target: a reference, not a baseline
    outside_training: str = ""  # a learned policy off its training world: how (compare fills it)
    fingerprint: str = ""  # what identifies the policy (PreparedPolicy.fingerprint; compare fills it)


# --------------------------------------------------------------------------- acting


def check_action(label: str, td, config: EnvConfig, batch_shape: torch.Size) -> None:
    """Raise ``PolicyError`` naming the policy unless ``td["action"]`` is a valid action for the
    env (the env's own rule: ``bearingrl.envs.actions.check_action``)."""
    action = td.get("action", None) if hasattr(td, "get") else None
    if action is None:
        raise PolicyError(label, "wrote no 'action' into the TensorDict")
    if not isinstance(action, torch.Tensor):
        raise PolicyError(label, f"'action' must be a tensor, got {type(action).__name__}")
    try:
        check_env_action(action, config, batch_shape)
    except ValueError as err:
        raise PolicyError(label, str(err)) from None


def act(label: str, module, td, config: EnvConfig):
    """Call the policy on ``td`` and validate its action; every failure is a ``PolicyError``."""
    try:
        out = module(td)
    except PolicyError:
        raise
    except Exception as err:
        hint = ""
        if "None" in str(err) or isinstance(err, KeyError):
            hint = (
                "; if it reads observation features (e.g. 'belief_features'), pass their transform: "
                "evaluate(policy, config, transform=BeliefMeanCovariance(config))"
            )
        raise PolicyError(label, f"raised {type(err).__name__}: {err}{hint}") from err
    out = td if out is None else out
    check_action(label, out, config, td.batch_size)
    return out


# --------------------------------------------------------------------------- envs


def make_eval_env(prepared: PreparedPolicy, batch: int, seed: int):
    """The env a policy is evaluated in: a base ``RadiolocationEnv`` (emitting the state keys if
    the policy reads them) under the policy's transform, if any. Returns ``(env, base_env)``."""
    from bearingrl.envs import RadiolocationEnv

    base = RadiolocationEnv(prepared.env_config, batch_size=[batch], seed=seed, emit_state=prepared.needs_state)
    if prepared.make_transform is None:
        return base, base
    from torchrl.envs import TransformedEnv

    return TransformedEnv(base, prepared.make_transform()), base


def _frame(base, row: int) -> dict[str, np.ndarray]:
    """Env ``row``'s particles, seeker and target (with several emitters, its first emitter's)."""
    state = base.sim_state
    row = row * base.config.n_emitters
    return {
        "particles": state.particles[:, row, :].T.numpy().copy(),  # [N, 4]
        "seeker": state.seeker[row].numpy().copy(),
        "target": state.target[row].numpy().copy(),
    }


# StepRecords field -> the env key it is read from (under "next": the state after each step)
RECORD_KEYS = {
    "entropy": ("reward_terms", "entropy"),
    "tracking": ("reward_terms", "tracking"),
    "collision": ("reward_terms", "collision"),
    "tracking_error_m": ("info", "tracking_error"),
    "near_collision": ("info", "near_collision"),
    "entropy_norm": ("info", "entropy_norm"),
}


def step_records(rollout) -> StepRecords:
    """The ``StepRecords`` ``[E, T]`` of a rollout TensorDict ``[E, T]`` of a radiolocation env
    (``env.rollout`` of a batched env: every step's ``("next", ...)`` keys)."""
    nxt = rollout.get("next")
    shape = tuple(rollout.batch_size)
    return StepRecords(**{name: nxt.get(key).reshape(shape).cpu().numpy() for name, key in RECORD_KEYS.items()})


def _run_chunk(prepared, module, batch, seed, record_episode, progress, steps=None):
    from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

    from bearingrl.envs.shield import SafetyShield

    env, base = make_eval_env(prepared, batch, seed)
    config = prepared.env_config
    rows: dict[str, list[np.ndarray]] = {k: [] for k in RECORD_KEYS}
    parts = getattr(env, "transform", None)
    parts = list(getattr(parts, "transforms", [parts])) if parts is not None else []
    shields = [t for t in parts if isinstance(t, SafetyShield)]
    replaced_rows, bound_rows = [], []
    frames = []
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.reset()
        bound, previous = _position_bound(config, batch), base.sim_state.target.numpy().copy()
        if record_episode:
            frames.append(_frame(base, 0))
        for _ in range(config.horizon if steps is None else min(steps, config.horizon)):
            td = act(prepared.label, module, td, config)
            for shield in shields:
                shield.last_replaced = None
            td = env.step(td)
            nxt = td.get("next")
            for name, key in RECORD_KEYS.items():
                rows[name].append(nxt.get(key).reshape(batch).numpy().copy())
            replaced = np.zeros(batch, dtype=bool)
            for shield in shields:  # the shields' inverse passes ran in this step
                if shield.last_replaced is not None:
                    replaced |= shield.last_replaced.reshape(batch).cpu().numpy()
            replaced_rows.append(replaced)
            if bound is not None:
                target = base.sim_state.target.numpy().copy()
                reflected = np.sign(target[:, 2:4]) * np.sign(previous[:, 2:4]) < 0  # a wall flipped it
                bound_rows.append(bound.step(base.sim_state.seeker[:, :2].numpy(), target, reflected))
                previous = target
            else:
                bound_rows.append(np.full(batch, np.nan))
            if record_episode:
                frames.append(_frame(base, 0))
            td = step_mdp(td)
            if progress is not None:
                progress.update(batch)
    records = StepRecords(
        **{k: np.stack(v, axis=1) for k, v in rows.items()},
        shield_replaced=np.stack(replaced_rows, 1),
        pcrb_position_mse=np.stack(bound_rows, 1).astype(np.float32),
    )
    return records, frames


def _position_bound(config: EnvConfig, batch: int):
    """The PCRB recursion of ``stats.pcrb`` for a world where it applies (the bearing sensor, the
    target's start drawn from the world's distribution, one world for every episode, one
    emitter: the bound is of one emitter's error), else ``None`` (the bound is then NaN)."""
    if config.sensor != "bearing" or config.target_start is not None or config.randomize or config.n_emitters > 1:
        return None
    from bearingrl.stats.pcrb import BearingPCRB, start_covariance

    cov = start_covariance(config.domain_size_m, config.target_speed_mps)
    return BearingPCRB(batch, config.dt_s, config.sigma_deg, cov)


def run_chunk(prepared: PreparedPolicy, env_seed: int, size: int, record_frames: bool = False):
    """One chunk of a set with independent chunks (``chunk_policy_seeds``): ``size`` episodes in
    one batched env seeded with ``env_seed``, the policy built afresh with that seed.
    ``(records, frames)``: its ``StepRecords`` and, with ``record_frames``, its first episode's
    frames (else empty)."""
    return _run_chunk(prepared, prepared.make_module(env_seed), size, env_seed, record_frames, None)


def with_transform(prepared: PreparedPolicy, transform: Any) -> PreparedPolicy:
    """``prepared`` with ``transform`` (a TorchRL ``Transform``, copied for every env, or a
    function returning one) put over its evaluation envs, before any transform of its own."""
    import copy
    import dataclasses

    make = transform if callable(transform) and not hasattr(transform, "transform_observation_spec") else None
    if make is None:
        template = transform

        def make():
            return copy.deepcopy(template)

    own = prepared.make_transform
    if own is None:
        return dataclasses.replace(prepared, make_transform=make)
    from torchrl.envs import Compose

    return dataclasses.replace(prepared, make_transform=lambda: Compose(make(), own()))


def _progress_bar(progress, total: int, label: str):
    """``(bar, owned)``: a new tqdm bar when ``progress`` is True, the caller's bar (anything
    with ``update(n)``) as is, or ``None``."""
    if progress is False or progress is None:
        return None, False
    if progress is not True:
        return progress, False
    import sys

    from tqdm.auto import tqdm

    # In a log file (not a terminal) a bar line every 30 s, not every 0.1 s.
    interval = 0.1 if sys.stderr.isatty() else 30.0
    return tqdm(total=total, desc=label, unit="env-step", leave=False, mininterval=interval), True


def evaluate(
    policy: str | PolicySpec | PreparedPolicy | Any,
    env_config: EnvConfig | EvalSet | None = None,
    episodes: int = 100,
    seed: int = DEFAULT_SEED,
    *,
    chunk_size: int = 50,
    burn_in_steps: int = 20,
    confidence_threshold: float = 0.5,
    lost_track_m: float | None = None,
    record_episode: bool = True,
    progress: Any = False,
    chunk_policy_seeds: bool = False,
    chunk_cache: str | Path | None = None,
    transform: Any = None,
) -> EvaluationResult:
    """Evaluate one policy on ``episodes`` seeded episodes; see the module docstring.

    ``policy`` is a spec (``"random"``, ``"greedy:K=4"``, a checkpoint path), a ``PolicySpec``,
    a ``PreparedPolicy`` or a TensorDict module writing ``"action"``. Raises ``PolicyError``
    (naming the policy) if the policy raises or returns an invalid action.

    ``transform``: for a policy handed over as a module, the observation transform(s) it reads
    (e.g. ``BeliefMeanCovariance(config)`` for ``"belief_features"``), put over every
    evaluation env: a TorchRL ``Transform`` (copied per env) or a function returning one.

    ``chunk_policy_seeds``: build the policy afresh for every chunk, seeded with the chunk's
    seed (chunks are then independent); otherwise one policy, seeded with ``seed``, runs through
    every chunk (evaluation set v1). ``chunk_cache`` (a folder; only with
    ``chunk_policy_seeds``): finished chunks are stored there and loaded instead of rerun
    (``evaluation.chunks``), so a killed evaluation resumes. ``progress``: ``True`` for a bar
    of its own, or a caller's bar (anything with ``update(n)``) advanced by env steps.

    ``lost_track_m``: the error above which an episode's last steps count as a lost track
    (``None``: the world's safe distance d; ``metrics.episode_metrics``).

    ``env_config`` may be an ``EvalSet`` (``load_eval_set("v2val_default")``): its world,
    episodes, seed, chunk size, burn-in, confidence threshold, lost-track threshold and chunk
    seeding are then used, and ``episodes``, ``seed``, ``chunk_size``, ``burn_in_steps``,
    ``confidence_threshold``, ``lost_track_m`` and ``chunk_policy_seeds`` must be left at their
    defaults (change the set with ``EvalSet.with_overrides`` instead).
    """
    if isinstance(env_config, EvalSet):
        given = {"episodes": episodes, "seed": seed, "chunk_size": chunk_size, "burn_in_steps": burn_in_steps,
                 "confidence_threshold": confidence_threshold, "chunk_policy_seeds": chunk_policy_seeds,
                 "lost_track_m": lost_track_m}  # fmt: skip
        defaults = inspect.signature(evaluate).parameters
        clash = [k for k, value in given.items() if value != defaults[k].default]
        if clash:
            raise ValueError(
                f"evaluate: with an EvalSet, {clash} come from the set; use eval_set.with_overrides(...) to change them"
            )
        s = env_config
        env_config, episodes, seed, chunk_size = s.env, s.episodes, s.seed, s.chunk_size
        burn_in_steps, confidence_threshold, chunk_policy_seeds = (
            s.burn_in_steps,
            s.confidence_threshold,
            s.chunk_policy_seeds,
        )
        lost_track_m = s.lost_track_m
    for name, value, low in (("episodes", episodes, 1), ("chunk_size", chunk_size, 1), ("seed", seed, 0),
                             ("burn_in_steps", burn_in_steps, 0)):  # fmt: skip
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"evaluate: {name} must be an integer >= {low}, got {value!r}")
    check_lost_track_m("evaluate: lost_track_m", lost_track_m)
    env_config = env_config if env_config is not None else EnvConfig()
    prepared = policy if isinstance(policy, PreparedPolicy) else prepare_policy(policy, env_config)
    if transform is not None:
        prepared = with_transform(prepared, transform)
    if chunk_cache is not None and not chunk_policy_seeds:
        raise ValueError("evaluate: chunk_cache needs chunk_policy_seeds=True (chunks must be independent)")
    seeds = chunk_seeds(seed, episodes, chunk_size)
    module = None if chunk_policy_seeds else prepared.make_module(seed)
    horizon = prepared.env_config.horizon
    cache = None
    if chunk_cache is not None:
        from bearingrl.evaluation.chunks import ChunkCache

        cache = ChunkCache(chunk_cache, prepared.slug, prepared.label, prepared.fingerprint, prepared.env_config)
    bar, owned = _progress_bar(progress, episodes * horizon, prepared.label)
    start = time.perf_counter()
    parts, episode = [], None
    try:
        for index, (env_seed, size) in enumerate(seeds):
            want_frames = record_episode and index == 0
            loaded = cache.load(index, env_seed, size, want_frames) if cache is not None else None
            if loaded is not None:
                records, frames = loaded
                if bar is not None:
                    bar.update(size * horizon)
            else:
                chunk_module = prepared.make_module(env_seed) if chunk_policy_seeds else module
                records, frames = _run_chunk(prepared, chunk_module, size, env_seed, want_frames, bar)
                if cache is not None:
                    cache.save(index, env_seed, size, records, frames)
            parts.append(records)
            if frames:
                episode = {
                    "config": prepared.env_config,
                    "frames": frames,
                    "label": prepared.label,
                    "episode_label": f"episode 1 of {episodes}",
                }
    finally:
        if bar is not None and owned:
            bar.close()
    records = StepRecords.concatenate(parts)
    per_episode = episode_metrics(
        records, burn_in_steps, confidence_threshold, prepared.env_config.safe_distance_m, lost_track_m
    )
    if episode is not None:
        episode["tracking_error"] = records.tracking_error_m[0].tolist()
        episode["entropy_norm"] = records.entropy_norm[0].tolist()
    return EvaluationResult(
        label=prepared.label,
        slug=prepared.slug,
        description=prepared.description,
        env_config=prepared.env_config,
        seeds=seeds,
        per_episode=per_episode,
        summary=aggregate(per_episode, records.steps),
        records=records,
        episode=episode,
        wall_s=time.perf_counter() - start,
        privileged=prepared.privileged,
    )


def record_episode(
    policy: str | PolicySpec | PreparedPolicy | Any,
    env_config: EnvConfig | None = None,
    seed: int = 0,
    steps: int | None = None,
) -> dict[str, Any]:
    """Run one episode (env seed ``seed``, B = 1) and keep every state for figures and GIFs:
    ``{"config", "label", "episode_label", "frames", "tracking_error", "entropy_norm"}`` (see
    ``episode_plot``).
    The policy's own generator is seeded with ``seed`` too."""
    env_config = env_config if env_config is not None else EnvConfig()
    prepared = policy if isinstance(policy, PreparedPolicy) else prepare_policy(policy, env_config)
    records, frames = _run_chunk(prepared, prepared.make_module(seed), 1, seed, True, None, steps)
    return {
        "config": prepared.env_config,
        "label": prepared.label,
        "episode_label": f"env seed {seed}",
        "frames": frames,
        "tracking_error": records.tracking_error_m[0].tolist(),
        "entropy_norm": records.entropy_norm[0].tolist(),
    }


# --------------------------------------------------------------------------- latency


def measure_latency(
    policy: str | PolicySpec | PreparedPolicy | Any,
    env_config: EnvConfig | None = None,
    batch_size: int = 1,
    decisions: int = 20,
    warmup: int = 3,
    seed: int = 0,
) -> dict[str, float]:
    """Wall time of the policy's decisions on a ``batch_size`` env (the env steps between
    decisions are not timed): ``{"ms_per_call", "ms_per_env", "batch_size", "decisions"}``,
    medians over ``decisions`` calls after ``warmup``."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

    env_config = env_config if env_config is not None else EnvConfig()
    prepared = policy if isinstance(policy, PreparedPolicy) else prepare_policy(policy, env_config)
    module = prepared.make_module(seed)
    env, _ = make_eval_env(prepared, batch_size, seed)
    times = []
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.reset()
        for i in range(warmup + decisions):
            start = time.perf_counter()
            td = act(prepared.label, module, td, prepared.env_config)
            elapsed = time.perf_counter() - start
            if i >= warmup:
                times.append(elapsed)
            td = step_mdp(env.step(td))
            if bool(td.get("done", torch.zeros(1, dtype=torch.bool)).any()):
                td = env.reset()
    per_call = float(np.median(times)) * 1e3
    return {
        "batch_size": batch_size,
        "decisions": decisions,
        "ms_per_call": per_call,
        "ms_per_env": per_call / batch_size,
    }


__all__ = [
    "RECORD_KEYS",
    "EvaluationResult",
    "act",
    "check_action",
    "evaluate",
    "make_eval_env",
    "measure_latency",
    "record_episode",
    "run_chunk",
    "with_transform",
    "step_records",
]
