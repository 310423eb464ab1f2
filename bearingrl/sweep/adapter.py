"""The one place where sweeps touch the training and evaluation code.

Everything else in ``bearingrl.sweep`` goes through these functions, so a change in how runs
are built, resumed or laid out on disk is made here: ``train_and_evaluate`` trains a trial
(or continues it from its last checkpoint) and scores its final policy on the fixed evaluation
set with the harness of ``bearingrl compare``; ``trial_config`` builds and validates a trial's
config exactly as ``bearingrl train`` does; ``read_curve`` reads a logged metric back.
"""

from __future__ import annotations

import csv
import math
import shutil
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

# Files the sweep itself keeps in a trial's folder (they survive a restart from scratch).
SWEEP_FILES = ("evaluation.json", "attempts.jsonl", "errors.log")


@dataclass
class TrialOutcome:
    """What one trial produced: the evaluation (an ``EvaluationResult``), the trainer's summary
    and the frames it had when this attempt started (0 = from scratch)."""

    evaluation: Any
    summary: dict[str, Any]
    started_from_frames: int


def trial_config(algorithm: str, config: str | None, overrides: list[str]):
    """A validated ``TrainConfig`` (``ValueError`` naming the field otherwise)."""
    from bearingrl.training.config import load_train_config

    return load_train_config(algorithm, config, overrides)


def config_dict(cfg) -> dict[str, Any]:
    from bearingrl.training.config import config_to_dict

    return config_to_dict(cfg)


def make_eval_set(
    name: str,
    env: dict[str, Any],
    episodes: int | None = None,
    seed: int | None = None,
    chunk_size: int | None = None,
    burn_in_steps: int | None = None,
):
    """The fixed evaluation set, changed as ``bearingrl compare --episodes/--seed/--set`` would
    (``None`` keeps the set's own value)."""
    from bearingrl.evaluation.eval_set import load_eval_set

    return load_eval_set(name, env).with_overrides(
        episodes=episodes, seed=seed, chunk_size=chunk_size, burn_in_steps=burn_in_steps
    )


def checkpoint_frames(path: Path) -> int:
    """The frame count of a trainer checkpoint file."""
    from bearingrl.training.checkpoint import checkpoint_frames as frames_of

    return int(frames_of(path))


def _has_checkpoint(run_dir: Path) -> bool:
    from bearingrl.training.checkpoint import list_checkpoints

    return bool(list_checkpoints(run_dir))


def _clear_leftovers(run_dir: Path) -> None:
    """Remove what an attempt that died before its first checkpoint left (nothing to resume;
    its CSV rows would otherwise be logged twice)."""
    if not run_dir.is_dir():
        return
    for child in run_dir.iterdir():
        if child.name in SWEEP_FILES:
            continue
        if child.is_dir() and not child.is_symlink():
            shutil.rmtree(child)
        else:
            child.unlink()


def cannot_average(cfg, average: int) -> str | None:
    """Why a run of ``cfg`` will not keep ``average`` checkpoints to average (``None``: it will)."""
    if average == 1:
        return None
    c = cfg.checkpoint
    if c.interval_frames <= 0 or cfg.collector.total_frames < average * c.interval_frames:
        saved = f"checkpoint.interval_frames={c.interval_frames} over {cfg.collector.total_frames} frames saves fewer"
        return f"needs {average} checkpoints; {saved}"
    if c.keep < average:
        return f"needs {average} checkpoints; the run keeps checkpoint.keep={c.keep}"
    return None


def train_and_evaluate(
    cfg,
    eval_set,
    on_eval: Callable[[dict[str, float]], bool] | None = None,
    average: int = 1,
    on_checkpoint: Callable[[Path], None] | None = None,
) -> TrialOutcome:
    """Train ``cfg`` into ``cfg.run_dir/cfg.name`` (resuming from its last checkpoint when there
    is one), then evaluate the final policy on ``eval_set``: the last checkpoint's, or with
    ``average = K > 1`` the mean of the weights of the last K (written to the trial's folder as
    ``policy_avg<K>.pt``, as ``bearingrl export --average K`` writes it).

    ``on_eval`` is called with each in-training evaluation's metrics (``frames`` included);
    returning True stops training early; ``on_checkpoint`` with each checkpoint's path once it
    is on disk. Exceptions propagate (the tuner retries the trial).
    """
    import torch

    from bearingrl.evaluation.compare import evaluate_on_set
    from bearingrl.training.trainer import OffPolicyTrainer

    run_dir = Path(cfg.run_dir) / cfg.name
    torch.set_num_threads(cfg.threads)
    if _has_checkpoint(run_dir):
        trainer = OffPolicyTrainer(resume=run_dir, stop_on_eval=on_eval, on_checkpoint=on_checkpoint)
    else:
        _clear_leftovers(run_dir)
        trainer = OffPolicyTrainer(cfg, stop_on_eval=on_eval, on_checkpoint=on_checkpoint)
    started = trainer.frames
    try:
        summary = trainer.run()
    finally:
        trainer.close()
    policy = str(run_dir)
    if average > 1:
        from bearingrl.training.policy_io import export_policy

        policy = str(export_policy(run_dir, run_dir / f"policy_avg{average}.pt", force=True, average=average))
    evaluation = evaluate_on_set(policy, eval_set, latency_batches=(), record_episode=False)
    return TrialOutcome(evaluation, summary, started)


def write_evaluation(evaluation, path: Path) -> Path:
    """The evaluation as ``bearingrl compare`` writes ``policies/<policy>.json``."""
    from bearingrl.evaluation.report import write_result_json

    return write_result_json(evaluation, path)


def summary_metrics(evaluation) -> dict[str, float]:
    """``{"tracking_error_burn_in_m": mean over episodes, ...}`` of an ``EvaluationResult``."""
    return {k: float(v.value) for k, v in evaluation.summary.items()}


def read_curve(run_dir: Path, metric: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(frames, values) of a logged metric such as ``"eval/tracking_error_burn_in_m"``,
    from the run's CSV log; None when the run has not logged it."""
    path = Path(run_dir) / "csv" / "scalars" / f"{metric}.csv"
    if not path.is_file():
        return None
    rows = [r for r in csv.reader(path.read_text().splitlines()) if len(r) >= 2]
    if not rows:
        return None
    steps = np.array([float(r[0]) for r in rows])
    values = np.array([float(r[1]) for r in rows])
    return steps, values


def table_columns() -> Iterable[tuple[str, str, str, float, str]]:
    """The metric columns of the ``bearingrl compare`` table (key, CSV stem, header, scale, format)."""
    from bearingrl.evaluation.report import COLUMNS

    return COLUMNS


def mean_ci(values, low: float = -math.inf, high: float = math.inf):
    """Mean and Student-t 95% interval clipped to ``[low, high]`` (the estimator of the
    comparison tables)."""
    from bearingrl.stats.metrics import mean_ci as _mean_ci

    return _mean_ci(values, low=low, high=high)


def estimate_from_json(entry: dict[str, Any]):
    """An ``Estimate`` from its ``evaluation.json`` form ``{"value", "ci_low", "ci_high", "n"}``."""
    from bearingrl.stats.metrics import Estimate

    return Estimate(float(entry["value"]), float(entry["ci_low"]), float(entry["ci_high"]), int(entry["n"]))


def per_step_mean_ci(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and Student-t 95% interval over the rows of ``[N, T]`` per column (the mean
    itself as both bounds with one row)."""
    from bearingrl.stats.metrics import per_step_mean_ci as _per_step_mean_ci

    return _per_step_mean_ci(values)


def fmt(x: float) -> str:
    from bearingrl.evaluation.report import fmt as _fmt

    return _fmt(x)
