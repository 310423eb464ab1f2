"""The one off-policy training loop shared by DQN, DDPG, TD3 and SAC.

Per collected batch: anneal the exploration, extend the replay buffer, run
``frames x utd_ratio`` gradient updates (each algorithm decides what one update is, target
updates included: TD3 delays its actor there), sync the collector's policy, evaluate
deterministically on a separately seeded env every ``eval.interval_frames``, log, checkpoint
every ``checkpoint.interval_frames``, stop at ``collector.total_frames`` or when
``stop_on_eval`` says so.

``OffPolicyTrainer(cfg)`` builds the run (envs, algorithm, buffer, collector) under the run's
seed and thread count without touching the process's random streams or the disk;
``start()`` (called by ``run`` and ``save_checkpoint``) creates the run directory and its
loggers and seeds the process, so training draws exactly what it drew when both were one step.
"""

from __future__ import annotations

import re
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from datetime import datetime
from pathlib import Path
from typing import Any

import torch
import yaml
from tensordict import TensorDictBase

from bearingrl.config import save_config
from bearingrl.files import FolderLock, atomic_torch_save, atomic_write_text, physical_memory_bytes, sha256_file
from bearingrl.training import checkpoint as ckpt
from bearingrl.training.config import TrainConfig, config_to_dict, flat_config, resumed_config
from bearingrl.training.episodes import finished_episodes
from bearingrl.training.evaluate import evaluate_policy
from bearingrl.training.factory import make_algorithm, make_collector, make_env, make_replay_buffer
from bearingrl.training.loggers import ProgressBar, RunLogger
from bearingrl.training.provenance import collect_provenance
from bearingrl.training.rng import capture_rng, isolated_rng, restore_rng, seed_everything
from bearingrl.training.schedule import Every
from bearingrl.training.tasks import Task, task_of
from bearingrl.training.timing import PhaseClock


@dataclass
class Counters:
    """Progress of a run; saved in every checkpoint (with the schedules' next frame counts)."""

    frames: int = 0
    iterations: int = 0
    update_credit: float = 0.0  # fractional updates carried to the next batch
    wall_s: float = 0.0  # training time before this process (resumed runs)
    eval_s: float = 0.0  # of which spent evaluating
    last_eval: dict[str, float] = field(default_factory=dict)
    evals: list[list[float]] = field(default_factory=list)  # [frames, return, return_raw or return]


def default_run_name(cfg: TrainConfig) -> str:
    task = task_of(cfg).short_name(cfg)
    return f"{cfg.algorithm}_{task}_s{cfg.seed}_{datetime.now():%Y%m%d-%H%M%S}"


class RunExistsError(ValueError):
    """A new run was given the name of an existing run directory."""


# What a start leaves before its first checkpoint: a new run of the same name may clear these,
# and only when every file among them is one a start writes (``start_leftovers``).
START_FILES = ("config.yaml", "provenance.yaml", "csv", "wandb", ckpt.CHECKPOINT_DIR, FolderLock.NAME)
# files a desktop or an interrupted atomic write leaves anywhere: never a reason to refuse
_LITTER = re.compile(r"^(\.DS_Store|Thumbs\.db|desktop\.ini|\..+\.tmp-\d+.*)$")


def _start_content_ok(folder: Path, inner: Path) -> bool:
    """Whether ``inner`` (under one of a start's folders) is what a start writes there: CSV logs
    (and the hyper-parameters text) under ``csv/``, a checkpoint being saved under
    ``checkpoints/``, wandb's offline run (and its links within ``wandb/``) under ``wandb/``."""
    name = inner.relative_to(folder).as_posix()
    if _LITTER.match(inner.name) and not inner.is_dir():
        return True
    if folder.name == "wandb":
        if not re.match(r"^(offline-run-|run-|latest-run|debug)", name.split("/")[0]):
            return False
        return not inner.is_symlink() or inner.resolve().is_relative_to(folder.resolve())
    if inner.is_symlink():
        return False
    if folder.name == "csv":
        return inner.is_dir() or inner.suffix in (".csv", ".txt")  # scalars, and the hyper-parameters text
    return bool(re.match(r"^ckpt_\d+(\.buffer)?\.pt$", name))  # checkpoints/: a save never finished


def start_leftovers(run_dir: Path) -> list[Path] | None:
    """What a start that never checkpointed left in ``run_dir`` (every path to remove), or
    ``None`` when the folder holds anything a start does not write: a checkpoint, a
    ``config.yaml`` that is not a bearingrl training config, or another tool's file."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir() or run_dir.is_symlink() or ckpt.list_checkpoints(run_dir):
        return None
    config = run_dir / "config.yaml"
    if not config.is_file() or config.is_symlink():
        return None
    try:
        data = yaml.safe_load(config.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return None
    if not isinstance(data, dict) or not {"algorithm", "task", "collector"} <= set(data):
        return None
    leftovers = []
    for entry in run_dir.iterdir():
        if entry.name == FolderLock.NAME:
            continue
        if _LITTER.match(entry.name) and not entry.is_dir():
            leftovers.append(entry)
            continue
        if entry.name not in START_FILES or entry.is_symlink():
            return None
        if entry.name in ("csv", "wandb", ckpt.CHECKPOINT_DIR):
            if not entry.is_dir() or not all(_start_content_ok(entry, inner) for inner in _walk(entry)):
                return None
        elif not entry.is_file():
            return None
        leftovers.append(entry)
    return leftovers


def _walk(folder: Path) -> Iterator[Path]:
    """Everything under ``folder``, without descending into symlinked folders."""
    for inner in folder.iterdir():
        yield inner
        if inner.is_dir() and not inner.is_symlink():
            yield from _walk(inner)


def is_abandoned_start(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds only what a run writes before its first checkpoint (its config,
    logs and temporary files, and desktop litter such as ``.DS_Store``): a start that was
    stopped early, neither resumable nor a result (``start_leftovers``)."""
    return start_leftovers(run_dir) is not None


def clear_abandoned_start(run_dir: Path) -> bool:
    """Remove what an abandoned start left (``start_leftovers``; the caller holds the lock);
    True when there was one. Nothing else in the folder is touched."""
    import shutil

    leftovers = start_leftovers(run_dir)
    if leftovers is None:
        return False
    for p in leftovers:
        shutil.rmtree(p) if p.is_dir() else p.unlink()
    return True


def check_new_run_dir(run_dir: Path) -> None:
    """``RunExistsError`` if ``run_dir`` exists and is not an empty folder or an abandoned start
    (``is_abandoned_start``): a new run never writes into another run's directory (continue
    that one with ``--resume``)."""
    run_dir = Path(run_dir)
    if is_abandoned_start(run_dir):
        return
    if run_dir.exists() and (not run_dir.is_dir() or any(p.name != FolderLock.NAME for p in run_dir.iterdir())):
        if run_dir.is_dir() and not ckpt.list_checkpoints(run_dir):
            raise RunExistsError(
                f"{run_dir} already exists and holds files a bearingrl run did not write (nothing there is "
                "changed); give this run another name (name=...) or move those files away"
            )
        raise RunExistsError(
            f"run directory {run_dir} already exists; continue that run with --resume {run_dir}, "
            "or give this one another name (name=...)"
        )


def transition_bytes(env, keys: list) -> int:
    """Bytes of one stored transition: the ``keys`` the buffer keeps (``("next", k)`` read
    from the spec of ``k``), per env of the batch, from ``env``'s specs."""
    batch = max(1, int(torch.Size(env.batch_size).numel()))
    specs = env.full_observation_spec.clone()
    specs.update(env.full_action_spec)
    specs.update(env.full_reward_spec)
    specs.update(env.full_done_spec)
    total = 0
    for key in keys:
        key = key if isinstance(key, tuple) else (key,)
        if key[0] == "next":
            key = key[1:]
        try:
            leaf = specs[key if len(key) > 1 else key[0]]
        except KeyError:
            continue
        numel = max(1, int(torch.Size(leaf.shape).numel()) // batch)
        total += numel * torch.empty((), dtype=leaf.dtype).element_size()
    return total


def check_buffer_fits(cfg: TrainConfig, env, keys: list) -> None:
    """``ValueError`` naming ``buffer.size`` when the replay buffer would not fit in this
    machine's memory (checked when the run is built, before its first write allocates it)."""
    memory = physical_memory_bytes()
    if memory is None:
        return
    per = transition_bytes(env, keys)
    need = cfg.buffer.size * per
    if need > 0.8 * memory:
        raise ValueError(
            f"buffer.size={cfg.buffer.size} transitions of about {per:,} bytes each need about "
            f"{need / 2**30:.1f} GiB; this machine has {memory / 2**30:.1f} GiB: lower buffer.size"
        )


def free_run_name(run_dir: Path, name: str) -> str:
    """``name``, or ``name-2``, ``name-3``, ... if a run of that name exists (default names only:
    two runs started in the same second)."""
    candidate, k = name, 1
    while (Path(run_dir) / candidate).exists():
        k += 1
        candidate = f"{name}-{k}"
    return candidate


@contextmanager
def _run_settings(cfg: TrainConfig) -> Iterator[None]:
    """The block runs seeded with ``cfg.seed`` on ``cfg.threads`` torch threads; afterwards the
    process's random streams and thread count are as they were."""
    threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        with isolated_rng():
            seed_everything(cfg.seed)
            yield
    finally:
        torch.set_num_threads(threads)


class OffPolicyTrainer:
    """Builds a run from a ``TrainConfig`` (or resumes one from a checkpoint) and trains it.

    Args:
        cfg: the validated config; ignored when ``resume`` is given (the checkpoint's is used,
            with ``overrides`` applied on top).
        resume: a checkpoint file or a run directory to continue.
        overrides: ``key=value`` changes to a resumed config (e.g. more ``collector.total_frames``).
        wandb_mode: overrides ``cfg.logger.wandb_mode``.
        stop_on_eval: called with each evaluation's metrics; returning True ends training.
        on_checkpoint: called with each checkpoint's path once it is on disk (a sweep trial
            copies its run folder to the tuner's storage there).
    """

    def __init__(
        self,
        cfg: TrainConfig | None = None,
        resume: str | Path | None = None,
        overrides: list[str] | None = None,
        wandb_mode: str | None = None,
        stop_on_eval: Callable[[dict[str, float]], bool] | None = None,
        on_checkpoint: Callable[[Path], None] | None = None,
    ):
        saved = None
        if resume is not None:
            saved = ckpt.load_checkpoint(resume)
            cfg = resumed_config(saved["config"], overrides)
            if Path(saved["path"]).resolve().parent.name != ckpt.CHECKPOINT_DIR:
                raise ValueError(
                    f"--resume {resume}: a checkpoint resumes only from its run's checkpoints/ folder "
                    f"(RUN/checkpoints/ckpt_N.pt, or the run folder RUN), so that nothing outside a run is written"
                )
            self.run_dir = ckpt.run_dir_of(Path(saved["path"]))
            self.name = saved.get("run_name", self.run_dir.name)
        elif cfg is None:
            raise ValueError("OffPolicyTrainer needs a config or a checkpoint to resume")
        else:
            self.name = cfg.name or free_run_name(Path(cfg.run_dir), default_run_name(cfg))
            self.run_dir = Path(cfg.run_dir) / self.name
            check_new_run_dir(self.run_dir)
        # the saved config names the run as it is: its resolved name and folder, never null
        self.cfg = cfg = replace(cfg, name=self.name, run_dir=str(self.run_dir.parent))
        self.stop_on_eval = stop_on_eval
        self.on_checkpoint = on_checkpoint
        self.stop_requested = False  # set by request_stop (a signal handler): checkpoint, then stop
        self.preempted = False
        self.wandb_mode = wandb_mode or cfg.logger.wandb_mode
        self.counters = Counters()
        self.evaluate_every = Every(cfg.eval.interval_frames, next_at=cfg.eval.interval_frames)
        self.checkpoint_every = Every(cfg.checkpoint.interval_frames, next_at=cfg.checkpoint.interval_frames)
        self.resumed_exactly = False
        self.last_metrics: dict[str, float] = {}
        self.clock = PhaseClock()  # wall seconds per phase of the loop (bench train)
        self.logger: RunLogger | None = None
        self._lock: FolderLock | None = None  # the run directory's one-writer lock, from start()
        self._saved = saved
        self._iterator = None
        self._saved_at: int | None = None
        self._started_at: float | None = None
        with _run_settings(cfg):
            self._build()
            if saved is not None:
                self._restore(saved)
            # training continues from here: the checkpoint's streams, or those after the build
            self._rng_at_start = saved["rng"] if saved is not None else capture_rng()

    def _build(self) -> None:
        cfg = self.cfg
        self.env = make_env(cfg, seed=cfg.seed)
        self.task = task = task_of(cfg)
        eval_envs = task.eval_num_envs(cfg)
        self.eval_seed = cfg.seed + cfg.eval.seed_offset
        self.eval_env = make_env(cfg, seed=self.eval_seed, num_envs=eval_envs)
        self.algo = make_algorithm(cfg, self.env)
        self.buffer = make_replay_buffer(cfg)
        self.collector = make_collector(cfg, self.env, self.algo.collection_policy)
        # the task's constraint on the updates (the near-collision Lagrangian; None when off)
        self.constraint = task.make_constraint(cfg)
        self._buffer_keys = self._transition_keys()
        check_buffer_fits(cfg, self.env, self._buffer_keys)  # before the first write allocates it

    def start(self) -> None:
        """Create the run directory (``config.yaml``, CSV and wandb loggers), set the torch
        thread count and seed the process's random streams. Idempotent."""
        if self._started_at is not None:
            return
        cfg, saved = self.cfg, self._saved
        torch.set_num_threads(cfg.threads)
        seed_everything(cfg.seed)  # every device's generator, as when the run was built
        restore_rng(self._rng_at_start)
        if saved is None:  # a new run claims its directory: it never writes into another run's
            self.run_dir.parent.mkdir(parents=True, exist_ok=True)
            try:
                self.run_dir.mkdir()
            except FileExistsError:
                check_new_run_dir(self.run_dir)  # raises unless it is empty or never checkpointed
            self._lock = FolderLock(self.run_dir, "run directory").acquire()
            if clear_abandoned_start(self.run_dir):
                print(
                    f"run directory {self.run_dir} held a start that never saved a checkpoint: starting it afresh",
                    file=sys.stderr,
                )
        else:  # one writer at a time: a second --resume of a running run is refused here
            self._lock = FolderLock(self.run_dir, "run directory").acquire()
            ckpt.remove_stale_temporaries(self.run_dir)
        save_config(cfg, self.run_dir / "config.yaml")
        provenance = collect_provenance()
        atomic_write_text(self.run_dir / "provenance.yaml", yaml.safe_dump(provenance, sort_keys=False))
        self.logger = RunLogger(
            self.run_dir,
            self.name,
            {**config_to_dict(cfg), "provenance": provenance},
            flat=flat_config(cfg),
            csv=cfg.logger.csv,
            wandb_mode=self.wandb_mode,
            project=cfg.logger.project,
            group=cfg.logger.group,
            wandb_id=None if saved is None else saved.get("wandb_id"),
            resume_step=None if saved is None else self.counters.frames,
        )
        self._started_at = time.perf_counter()

    # ------------------------------------------------------------------ loop

    @property
    def frames(self) -> int:
        return self.counters.frames

    def run(self, max_iterations: int | None = None) -> dict[str, Any]:
        """Train until ``collector.total_frames`` (or ``max_iterations`` more batches, or an
        early stop); evaluates and checkpoints at the end. Returns a summary."""
        self.start()
        bar = ProgressBar(
            self.cfg.logger.progress_bar,
            self.cfg.collector.total_frames,
            self.frames,
            f"{self.cfg.algorithm} {self.name}",
        )
        stopped = False
        try:
            for iteration, (data, started) in enumerate(self._batches(), start=1):
                metrics = {"time/collect_s": time.perf_counter() - started, **self.train_on_batch(data)}
                if self.evaluate_every.due(self.frames):
                    metrics.update(self.evaluate())
                    stopped = self._should_stop()
                self._log(metrics, data.numel(), started)
                bar.update(data.numel(), metrics, self.counters.last_eval)
                if self.checkpoint_every.due(self.frames):
                    self.save_checkpoint()
                if self.stop_requested:  # preemption: keep every finished frame, then stop
                    if self._saved_at != self.frames:
                        self.save_checkpoint()
                    self.preempted = True
                    break
                if stopped or iteration == max_iterations:
                    break
            if not self.preempted and (stopped or self.frames >= self.cfg.collector.total_frames):
                self._finish()
        finally:
            bar.close()
        return self.summary(stopped)

    def request_stop(self) -> None:
        """Ask ``run`` to stop after the batch in progress, with a checkpoint of it (what a
        SIGTERM handler calls: SLURM and Kubernetes send it before they kill)."""
        self.stop_requested = True

    def _batches(self) -> Iterator[tuple[TensorDictBase, float]]:
        """The collector's batches, each with the time its collection started."""
        if self._iterator is None:
            self._iterator = iter(self.collector)
        while True:
            started = time.perf_counter()
            with self.clock("collect"):
                data = next(self._iterator, None)
            if data is None:
                return
            yield data, started

    def train_on_batch(self, data: TensorDictBase) -> dict[str, float]:
        """Everything done with one collected batch except evaluation, logging and checkpoints:
        count its frames, anneal the exploration, extend the buffer, update, sync the collector.
        Starts the run first if it has not started (``start``), so the updates draw from the
        run's seeded random streams, not the caller's."""
        self.start()
        n = data.numel()
        self.counters.frames += n
        self.counters.iterations += 1
        self.algo.exploration_step(n)
        if self.constraint is not None:  # the dual step on this batch's near-collision rate
            self.constraint.observe(data)
        with self.clock("buffer_extend"):
            self.buffer.extend(data.select(*self._buffer_keys, strict=False).reshape(-1))
        started = time.perf_counter()
        losses = self._update(n)
        with self.clock("policy_sync"):
            self.collector.update_policy_weights_()
        metrics = {f"loss/{k}": sum(v) / len(v) for k, v in losses.items()}
        metrics["time/update_s"] = time.perf_counter() - started
        metrics["train/updates"] = float(self.algo.num_updates)
        metrics["train/exploration"] = self.algo.exploration_level
        metrics["train/buffer_size"] = float(len(self.buffer))
        if self.constraint is not None:
            metrics["train/constraint_multiplier"] = self.constraint.multiplier
        metrics.update(batch_metrics(data, self.task))
        return metrics

    def _update(self, new_frames: int) -> dict[str, list[float]]:
        """``new_frames x utd_ratio`` gradient updates (fractions carry over) once learning has
        started and the buffer holds a batch; each algorithm's ``update`` steps its targets."""
        cfg = self.cfg
        starts = cfg.collector.learning_starts
        starts = cfg.collector.init_random_frames if starts is None else starts
        losses: dict[str, list[float]] = {}
        if self.frames < starts or len(self.buffer) < cfg.buffer.batch_size:
            return losses
        self.counters.update_credit += new_frames * cfg.update.utd_ratio
        n_updates = int(self.counters.update_credit)
        self.counters.update_credit -= n_updates
        for _ in range(n_updates):
            with self.clock("sample"):
                batch = self.buffer.sample().to(cfg.device)
            if self.constraint is not None:  # priced at the current multiplier
                batch = self.constraint.penalize(batch)
            with self.clock("update"):
                metrics = self.algo.update(batch)
            for k, v in metrics.items():
                losses.setdefault(k, []).append(v)
            if cfg.buffer.prioritized:
                self.buffer.update_tensordict_priority(batch)
        return losses

    def evaluate(self) -> dict[str, float]:
        """Run the deterministic policy on the evaluation env (the same episodes every time)."""
        t0 = time.perf_counter()
        e = self.cfg.eval
        max_steps = self.task.eval_max_steps(self.cfg)
        metrics = evaluate_policy(
            self.algo.policy, self.eval_env, self.eval_seed, e.episodes, max_steps, e.burn_in_steps
        )
        metrics["time/eval_s"] = time.perf_counter() - t0
        self.clock.add("evaluate", metrics["time/eval_s"])
        self.counters.eval_s += metrics["time/eval_s"]
        raw = metrics.get("eval/return_raw", metrics["eval/return"])
        self.counters.evals.append([float(self.frames), metrics["eval/return"], raw])
        self.counters.last_eval = {"frames": self.frames, **metrics}
        return metrics

    def _should_stop(self) -> bool:
        return self.stop_on_eval is not None and bool(self.stop_on_eval(self.counters.last_eval))

    def _log(self, metrics: dict[str, float], frames: int, started: float) -> None:
        """Add the iteration's timings and log ``metrics`` at the current frame count."""
        iteration_s = time.perf_counter() - started
        metrics["time/iteration_s"] = iteration_s
        metrics["time/fps"] = frames / max(iteration_s, 1e-9)
        metrics["time/elapsed_s"] = self.elapsed_s
        # the run's rate so far (all frames over all wall time): the number to quote for a run
        metrics["time/fps_overall"] = self.frames / max(metrics["time/elapsed_s"], 1e-9)
        with self.clock("log"):
            self.logger.log(metrics, step=self.frames)
        self.last_metrics = metrics

    def _finish(self) -> None:
        """At the end of training: a last evaluation and checkpoint, unless this frame count has them."""
        if self.counters.last_eval.get("frames") != self.frames:
            self.logger.log(self.evaluate(), step=self.frames)
        if self._saved_at != self.frames:
            self.save_checkpoint()

    # ------------------------------------------------------------------ checkpoints

    def save_checkpoint(self) -> Path:
        """Write ``ckpt_<frames>.pt`` (and its buffer file) atomically; prune old ones."""
        self.start()
        with self.clock("checkpoint"):
            path = self._write_checkpoint()
        if self.on_checkpoint is not None:
            self.on_checkpoint(path)
        return path

    def _write_checkpoint(self) -> Path:
        path = ckpt.checkpoint_path(self.run_dir, self.frames)
        buffer_file = None
        if self.cfg.buffer.in_checkpoint:
            buffer_file = ckpt.buffer_path(path)
            ckpt.save_buffer(self.buffer, buffer_file)
        counters = asdict(self.counters)
        counters["wall_s"] = self.elapsed_s
        counters["next_eval"] = self.evaluate_every.next_at
        counters["next_checkpoint"] = self.checkpoint_every.next_at
        payload = {
            "format": ckpt.FORMAT_VERSION,
            "algorithm": self.cfg.algorithm,
            "run_name": self.name,
            "config": config_to_dict(self.cfg),
            "policy": self.algo.policy.state_dict(),
            "algorithm_state": self.algo.state_dict(),
            "counters": counters,
            "rng": capture_rng(),
            "collector": self.collector.state_dict(),
            "env_runtime": ckpt.capture_env_snapshot(self.env, self.collector),  # the key of format-1 files
            "buffer_file": None if buffer_file is None else buffer_file.name,
            "buffer_bytes": None if buffer_file is None else buffer_file.stat().st_size,
            "buffer_sha256": None if buffer_file is None else sha256_file(buffer_file),
            "wandb_id": self.logger.wandb_id,
            "constraint": None if self.constraint is None else self.constraint.state_dict(),
        }
        atomic_torch_save(payload, path)
        ckpt.prune_checkpoints(self.run_dir, self.cfg.checkpoint.keep)
        self._saved_at = self.frames
        return path

    def _restore(self, saved: dict[str, Any]) -> None:
        """Put the run's state back from a checkpoint (the process's random streams are put
        back by ``start``)."""
        self.algo.load_state_dict(saved["algorithm_state"])
        counters = dict(saved["counters"])
        self.evaluate_every.next_at = counters.pop("next_eval")
        self.checkpoint_every.next_at = counters.pop("next_checkpoint")
        self.counters = Counters(**counters)
        self.collector.load_state_dict(saved["collector"])
        if self.constraint is not None and saved.get("constraint") is not None:
            self.constraint.load_state_dict(saved["constraint"])
        if saved.get("buffer_file"):
            ckpt.load_buffer(self.buffer, Path(saved["path"]).with_name(saved["buffer_file"]))
        self.resumed_exactly = ckpt.restore_env_snapshot(self.env, self.collector, saved.get("env_runtime"))
        if not self.resumed_exactly:  # gymnasium: new episodes, from a seed not used before
            self.env.set_seed(self.cfg.seed + self.counters.frames)
            self.collector.reset()

    # ------------------------------------------------------------------ helpers

    @property
    def elapsed_s(self) -> float:
        """Training wall time, this process's (since ``start``) and the resumed run's before it."""
        running = 0.0 if self._started_at is None else time.perf_counter() - self._started_at
        return self.counters.wall_s + running

    def _transition_keys(self) -> list:
        """What the losses read: observations and action at t, observations, reward and done at t+1
        (the safe-action mask too, at t and t+1, when the learner keeps to one; the near-collision
        cost at t+1 under ``task.constraint``)."""
        obs = list(self.algo.layout.in_keys)
        if self.algo.action_mask_key is not None:
            obs.append(self.algo.action_mask_key)
        nxt = [("next", k) for k in [*obs, "reward", "done", "terminated", "truncated"]]
        if self.constraint is not None:
            nxt.append(("next", *self.constraint.cost_key))
        return [*obs, "action", *nxt]

    def summary(self, stopped: bool = False) -> dict[str, Any]:
        return {
            "run_dir": str(self.run_dir),
            "frames": self.frames,
            "wall_s": self.elapsed_s,
            "fps": self.frames / max(self.elapsed_s, 1e-9),
            "eval_s": self.counters.eval_s,
            "phase_s": dict(self.clock.seconds),  # this process's wall seconds per loop phase
            "stopped_early": stopped,
            "preempted": self.preempted,
            "last_eval": dict(self.counters.last_eval),
            "evals": [list(e) for e in self.counters.evals],
        }

    def close(self) -> None:
        if self.logger is not None:
            self.logger.close()
        if self._lock is not None:
            self._lock.release()
        self.collector.shutdown()
        for env in (self.env, self.eval_env):
            if not env.is_closed:
                env.close()


def batch_metrics(data: TensorDictBase, task: Task | None = None) -> dict[str, float]:
    """Per-step means over a collected batch (the reward, then the task's own metrics) and the
    totals of the episodes that ended in it."""
    out: dict[str, float] = {"train/reward": float(data.get(("next", "reward")).mean())}
    if task is not None:
        out.update(task.batch_metrics(data.get("next")))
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
