"""The one off-policy training loop shared by DQN, DDPG and TD3.

Per collected batch: anneal the exploration, extend the replay buffer, run
``frames x utd_ratio`` gradient updates (each algorithm decides what one update is: TD3
delays its actor there), sync the collector's policy, log, evaluate deterministically on a
separately seeded env every ``eval.interval_frames``, checkpoint every
``checkpoint.interval_frames``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase

from bearingrl.config import save_config
from bearingrl.files import atomic_torch_save
from bearingrl.training import checkpoint as ckpt
from bearingrl.training.config import TrainConfig, config_to_dict, flat_config, resumed_config
from bearingrl.training.episodes import finished_episodes
from bearingrl.training.evaluate import evaluate_policy
from bearingrl.training.factory import make_algorithm, make_collector, make_env, make_replay_buffer, seed_everything
from bearingrl.training.loggers import RunLogger


@dataclass
class Counters:
    frames: int = 0
    iterations: int = 0
    update_credit: float = 0.0  # fractional updates carried to the next batch
    next_eval: int = 0
    next_checkpoint: int = 0
    wall_s: float = 0.0  # training time before this process (resumed runs)
    eval_s: float = 0.0  # of which spent evaluating
    last_eval: dict[str, float] = field(default_factory=dict)
    evals: list[list[float]] = field(default_factory=list)  # [frames, return, return_raw or return]


def default_run_name(cfg: TrainConfig) -> str:
    task = "radio" if cfg.task.is_radiolocation else cfg.task.name.split("-")[0].lower()
    return f"{cfg.algorithm}_{task}_s{cfg.seed}_{datetime.now():%Y%m%d-%H%M%S}"


class OffPolicyTrainer:
    """Builds a run from a ``TrainConfig`` (or resumes one from a checkpoint) and trains it.

    Args:
        cfg: the validated config; ignored when ``resume`` is given (the checkpoint's is used,
            with ``overrides`` applied on top).
        resume: a checkpoint file or a run directory to continue.
        overrides: ``key=value`` changes to a resumed config (e.g. more ``collector.total_frames``).
        wandb_mode: overrides ``cfg.logger.wandb_mode``.
        stop_on_eval: called with each evaluation's metrics; returning True ends training.
    """

    def __init__(
        self,
        cfg: TrainConfig | None = None,
        resume: str | Path | None = None,
        overrides: list[str] | None = None,
        wandb_mode: str | None = None,
        stop_on_eval: Callable[[dict[str, float]], bool] | None = None,
    ):
        state = None
        if resume is not None:
            state = ckpt.load_checkpoint(resume)
            cfg = resumed_config(state["config"], overrides)
            self.run_dir = ckpt.run_dir_of(Path(state["path"]))
            self.name = state.get("run_name", self.run_dir.name)
        elif cfg is None:
            raise ValueError("OffPolicyTrainer needs a config or a checkpoint to resume")
        else:
            self.name = cfg.name or default_run_name(cfg)
            self.run_dir = Path(cfg.run_dir) / self.name
        self.cfg = cfg
        self.stop_on_eval = stop_on_eval
        torch.set_num_threads(cfg.threads)
        seed_everything(cfg.seed)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        save_config(cfg, self.run_dir / "config.yaml")

        self.env = make_env(cfg, seed=cfg.seed)
        eval_envs = cfg.eval.episodes if cfg.task.is_radiolocation else 1
        self.eval_seed = cfg.seed + cfg.eval.seed_offset
        self.eval_env = make_env(cfg, seed=self.eval_seed, num_envs=eval_envs)
        self.algo = make_algorithm(cfg, self.env)
        self.buffer = make_replay_buffer(cfg)
        self.collector = make_collector(cfg, self.env, self.algo.collection_policy)
        self.counters = Counters(next_eval=cfg.eval.interval_frames, next_checkpoint=cfg.checkpoint.interval_frames)
        self._buffer_keys = self._transition_keys()
        self._iterator = None
        self._saved_at: int | None = None
        self.resumed_exactly = False
        if state is not None:
            self._restore(state)
        mode = wandb_mode or cfg.logger.wandb_mode
        self.logger = RunLogger(
            self.run_dir,
            self.name,
            config_to_dict(cfg),
            flat=flat_config(cfg),
            csv=cfg.logger.csv,
            wandb_mode=mode,
            project=cfg.logger.project,
            group=cfg.logger.group,
            wandb_id=None if state is None else state.get("wandb_id"),
            resume_step=None if state is None else self.counters.frames,
        )
        self._start = time.perf_counter()
        self.last_metrics: dict[str, float] = {}

    # ------------------------------------------------------------------ loop

    @property
    def frames(self) -> int:
        return self.counters.frames

    def run(self, max_iterations: int | None = None) -> dict[str, Any]:
        """Train until ``collector.total_frames`` (or ``max_iterations`` more batches, or an
        early stop); evaluates and checkpoints at the end. Returns a summary."""
        cfg = self.cfg
        bar = self._progress_bar()
        stopped = False
        done_iterations = 0
        try:
            if self._iterator is None:
                self._iterator = iter(self.collector)
            t0 = time.perf_counter()
            for data in self._iterator:
                collect_s = time.perf_counter() - t0
                metrics = self.train_on_batch(data)
                metrics["time/collect_s"] = collect_s
                if cfg.eval.interval_frames and self.frames >= self.counters.next_eval:
                    while self.counters.next_eval <= self.frames:
                        self.counters.next_eval += cfg.eval.interval_frames
                    metrics.update(self.evaluate())
                    stopped = self.stop_on_eval is not None and self.stop_on_eval(self.counters.last_eval)
                iteration_s = time.perf_counter() - t0
                metrics["time/iteration_s"] = iteration_s
                metrics["time/fps"] = data.numel() / max(iteration_s, 1e-9)
                metrics["time/elapsed_s"] = self.elapsed_s
                self.logger.log(metrics, step=self.frames)
                self.last_metrics = metrics
                self._update_bar(bar, data.numel(), metrics)
                if cfg.checkpoint.interval_frames and self.frames >= self.counters.next_checkpoint:
                    while self.counters.next_checkpoint <= self.frames:
                        self.counters.next_checkpoint += cfg.checkpoint.interval_frames
                    self.save_checkpoint()
                done_iterations += 1
                if stopped or (max_iterations is not None and done_iterations >= max_iterations):
                    break
                t0 = time.perf_counter()
            finished = stopped or self.frames >= cfg.collector.total_frames
            if finished:
                if not self.counters.last_eval or self.counters.last_eval.get("frames") != self.frames:
                    self.logger.log(self.evaluate(), step=self.frames)
                if self._saved_at != self.frames:
                    self.save_checkpoint()
        finally:
            if bar is not None:
                bar.close()
        return self.summary(stopped)

    def train_on_batch(self, data: TensorDictBase) -> dict[str, float]:
        """Everything done with one collected batch except evaluation and checkpoints."""
        cfg = self.cfg
        n = data.numel()
        self.counters.frames += n
        self.counters.iterations += 1
        self.algo.exploration_step(n)
        self.buffer.extend(data.select(*self._buffer_keys, strict=False).reshape(-1))
        t0 = time.perf_counter()
        losses: dict[str, list[float]] = {}
        start = (
            cfg.collector.learning_starts
            if cfg.collector.learning_starts is not None
            else cfg.collector.init_random_frames
        )
        if self.frames >= start and len(self.buffer) >= cfg.buffer.batch_size:
            self.counters.update_credit += n * cfg.update.utd_ratio
            n_updates = int(self.counters.update_credit)
            self.counters.update_credit -= n_updates
            for _ in range(n_updates):
                batch = self.buffer.sample().to(cfg.device)
                for k, v in self.algo.update(batch).items():
                    losses.setdefault(k, []).append(v)
                if cfg.buffer.prioritized:
                    self.buffer.update_tensordict_priority(batch)
        self.collector.update_policy_weights_()
        metrics = {f"loss/{k}": sum(v) / len(v) for k, v in losses.items()}
        metrics["time/update_s"] = time.perf_counter() - t0
        metrics["train/updates"] = float(self.algo.num_updates)
        metrics["train/exploration"] = self.algo.exploration_level
        metrics["train/buffer_size"] = float(len(self.buffer))
        metrics.update(batch_metrics(data))
        return metrics

    def evaluate(self) -> dict[str, float]:
        t0 = time.perf_counter()
        e = self.cfg.eval
        max_steps = self.cfg.env.horizon if self.cfg.task.is_radiolocation else e.max_steps
        metrics = evaluate_policy(
            self.algo.policy, self.eval_env, self.eval_seed, e.episodes, max_steps, e.burn_in_steps
        )
        metrics["time/eval_s"] = time.perf_counter() - t0
        self.counters.eval_s += metrics["time/eval_s"]
        raw = metrics.get("eval/return_raw", metrics["eval/return"])
        self.counters.evals.append([float(self.frames), metrics["eval/return"], raw])
        self.counters.last_eval = {"frames": self.frames, **metrics}
        return metrics

    # ------------------------------------------------------------------ checkpoints

    def save_checkpoint(self) -> Path:
        """Write ``ckpt_<frames>.pt`` (and its buffer file) atomically; prune old ones."""
        path = ckpt.checkpoint_path(self.run_dir, self.frames)
        buffer_file = None
        if self.cfg.buffer.in_checkpoint:
            buffer_file = ckpt.buffer_path(path)
            ckpt.save_buffer(self.buffer, buffer_file)
        counters = asdict(self.counters)
        counters["wall_s"] = self.elapsed_s
        payload = {
            "format": ckpt.FORMAT_VERSION,
            "algorithm": self.cfg.algorithm,
            "run_name": self.name,
            "config": config_to_dict(self.cfg),
            "policy": self.algo.policy.state_dict(),
            "algorithm_state": self.algo.state_dict(),
            "counters": counters,
            "rng": ckpt.capture_rng(),
            "collector": self.collector.state_dict(),
            "env_runtime": ckpt.capture_env_runtime(self.env, self.collector),
            "buffer_file": None if buffer_file is None else buffer_file.name,
            "wandb_id": self.logger.wandb_id,
        }
        atomic_torch_save(payload, path)
        ckpt.prune_checkpoints(self.run_dir, self.cfg.checkpoint.keep)
        self._saved_at = self.frames
        return path

    def _restore(self, state: dict[str, Any]) -> None:
        self.algo.load_state_dict(state["algorithm_state"])
        self.counters = Counters(**state["counters"])
        self.collector.load_state_dict(state["collector"])
        if state.get("buffer_file"):
            ckpt.load_buffer(self.buffer, Path(state["path"]).with_name(state["buffer_file"]))
        self.resumed_exactly = ckpt.restore_env_runtime(self.env, self.collector, state.get("env_runtime"))
        if not self.resumed_exactly:  # gymnasium: new episodes, from a seed not used before
            self.env.set_seed(self.cfg.seed + self.counters.frames)
            self.collector.reset()
        ckpt.restore_rng(state["rng"])

    # ------------------------------------------------------------------ helpers

    @property
    def elapsed_s(self) -> float:
        return self.counters.wall_s + time.perf_counter() - self._start

    def _transition_keys(self) -> list:
        """What the losses read: observations and action at t, observations, reward and done at t+1."""
        obs = list(self.algo.layout.in_keys)
        nxt = [("next", k) for k in [*obs, "reward", "done", "terminated", "truncated"]]
        return [*obs, "action", *nxt]

    def _progress_bar(self):
        if not self.cfg.logger.progress_bar:
            return None
        from tqdm import tqdm

        tty = sys.stderr.isatty()
        return tqdm(
            total=self.cfg.collector.total_frames,
            initial=self.frames,
            unit="frame",
            unit_scale=True,
            dynamic_ncols=True,
            mininterval=0.5 if tty else 30.0,
            desc=f"{self.cfg.algorithm} {self.name}",
        )

    def _update_bar(self, bar, n: int, metrics: dict[str, float]) -> None:
        if bar is None:
            return
        post = {"fps": f"{metrics['time/fps']:.0f}"}
        ret = metrics.get("train/episode_return_raw", metrics.get("train/episode_return"))
        if ret is not None:
            post["return"] = f"{ret:.1f}"
        if self.counters.last_eval:
            ev = self.counters.last_eval
            post["eval"] = f"{ev.get('eval/return_raw', ev['eval/return']):.1f}"
        bar.set_postfix(post, refresh=False)
        bar.update(n)

    def summary(self, stopped: bool = False) -> dict[str, Any]:
        return {
            "run_dir": str(self.run_dir),
            "frames": self.frames,
            "wall_s": self.elapsed_s,
            "eval_s": self.counters.eval_s,
            "stopped_early": stopped,
            "last_eval": dict(self.counters.last_eval),
            "evals": [list(e) for e in self.counters.evals],
        }

    def close(self) -> None:
        self.logger.close()
        self.collector.shutdown()
        for env in (self.env, self.eval_env):
            if not env.is_closed:
                env.close()


def batch_metrics(data: TensorDictBase) -> dict[str, float]:
    """Per-step means over a collected batch and the totals of the episodes that ended in it."""
    out: dict[str, float] = {"train/reward": float(data.get(("next", "reward")).mean())}
    nxt = data.get("next")
    keys = nxt.keys(True)
    if "reward_raw" in keys:
        out["train/reward_raw"] = float(nxt.get("reward_raw").mean())
    for term in ("entropy", "tracking", "collision"):
        if ("reward_terms", term) in keys:
            out[f"train/term_{term}"] = float(nxt.get(("reward_terms", term)).mean())
    if ("info", "tracking_error") in keys:
        out["train/tracking_error_m"] = float(nxt.get(("info", "tracking_error")).mean())
        out["train/near_collision_rate"] = float(nxt.get(("info", "near_collision")).float().mean())
        out["train/entropy_norm"] = float(nxt.get(("info", "entropy_norm")).mean())
    episodes = finished_episodes(data)
    if episodes:
        length = episodes.pop("length")
        out["train/episodes"] = float(length.numel())
        out["train/episode_length"] = float(length.mean())
        for name, values in episodes.items():
            if name in ("tracking_error_m", "near_collision"):
                rate = "tracking_error_m" if name == "tracking_error_m" else "near_collision_rate"
                out[f"train/episode_{rate}"] = float((values / length).mean())
            elif name in ("return", "return_raw"):
                out[f"train/episode_{name}"] = float(values.mean())
            else:
                out[f"train/episode_return_{name}"] = float(values.mean())
    return out

