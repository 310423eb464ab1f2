"""Run logging through torchrl's loggers: CSV and wandb (offline by default), one call site.

Metric names are ``group/name`` (``train/``, ``eval/``, ``loss/``, ``time/``); every value is
logged at ``step = frames collected``. torchrl's ``WandbLogger`` gives each group its own step
key (``eval/step`` ...), and ``PANELS`` below adds summaries so the run page opens with the
useful charts (listed in ``docs/dashboards.md``).
"""

from __future__ import annotations

import math
import os
import sys
import warnings
from pathlib import Path
from typing import Any

from bearingrl.files import atomic_write_text
from bearingrl.stats.metrics import METRICS

# (metric, summary) pairs; the order is the order of the panels in docs/dashboards.md. The
# evaluation's metrics are summarised by the direction ``stats.metrics.METRICS`` gives them.
PANELS: tuple[tuple[str, str], ...] = (
    ("eval/return_raw", METRICS["return_eq10"].summary),  # the eq. 10 return
    ("eval/return", "max"),
    ("eval/tracking_error_all_m", METRICS["tracking_error_all_m"].summary),
    ("eval/tracking_error_burn_in_m", METRICS["tracking_error_burn_in_m"].summary),
    ("eval/near_collision_step_fraction", METRICS["near_collision_step_fraction"].summary),
    ("eval/entropy_norm_final", "max"),
    ("train/episode_return_raw", "max"),
    ("train/episode_return", "max"),
    ("train/episode_tracking_error_m", "min"),
    ("train/episode_near_collision_rate", "min"),
    ("train/entropy_norm", "last"),
    ("train/exploration", "last"),
    ("loss/loss_value", "last"),
    ("loss/loss_actor", "last"),
    ("time/fps", "last"),  # one batch's rate; the run's rate is time/fps_overall
    ("time/fps_overall", "last"),  # all frames over all wall time so far
)


def _row_step(line: str) -> int | None:
    """The step of a ``step,value`` CSV row, or ``None`` for a row that is not one."""
    step, sep, value = line.partition(",")
    try:
        number = float(step)
        float(value)
    except ValueError:
        return None
    return int(number) if sep and math.isfinite(number) else None


def trim_csv_scalars(csv_dir: Path, last_step: int) -> int:
    """Drop the rows logged after ``last_step`` from every ``<csv_dir>/scalars/**/*.csv``
    (``step,value`` lines). A run resumed from the checkpoint at ``last_step`` frames logs those
    steps again; without this, a run killed between two checkpoints would leave each of them
    twice. A row that is not ``step,value`` (half-written by a kill) is dropped with a warning
    naming its file. Each file is rewritten atomically (``bearingrl.files.atomic_write_text``).
    Returns the number of rows dropped."""
    dropped = 0
    for path in sorted((Path(csv_dir) / "scalars").rglob("*.csv")):
        if path.name.startswith("."):  # a temporary file left by a crash, not a metric
            continue
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except UnicodeDecodeError:
            lines = path.read_bytes().decode("utf-8", errors="replace").splitlines()
        kept, unreadable = [], 0
        for line in lines:
            step = _row_step(line)
            if step is None:
                unreadable += bool(line.strip())
            elif step <= last_step:
                kept.append(line)
        if unreadable:  # a line half-written by a kill, or an edit: dropped, never a reason to refuse
            warnings.warn(f"{path}: dropped {unreadable} unreadable row(s) while resuming", stacklevel=2)
        if len(kept) == len(lines):
            continue
        dropped += len(lines) - len(kept)
        atomic_write_text(path, "".join(line + "\n" for line in kept))
    return dropped


class RunLogger:
    """CSV (``<run_dir>/csv/scalars/<group>/<name>.csv``) and/or wandb (``<run_dir>/wandb``).

    The full resolved config goes to wandb at ``init`` (offline runs keep only the initial
    config) and, flattened (``flat``), to the CSV logger's hparams text. ``resume_step``: the
    run continues from the checkpoint at that many frames, so CSV rows logged after it (by the
    run that was stopped) are dropped first (``trim_csv_scalars``).
    """

    def __init__(
        self,
        run_dir: Path,
        name: str,
        config: dict[str, Any],
        flat: dict[str, Any] | None = None,
        csv: bool = True,
        wandb_mode: str = "offline",
        project: str = "bearingrl",
        group: str | None = None,
        wandb_id: str | None = None,
        resume_step: int | None = None,
    ):
        self.loggers = []
        self.wandb = None
        if csv:
            from torchrl.record.loggers import CSVLogger

            if resume_step is not None:
                trim_csv_scalars(Path(run_dir) / "csv", resume_step)

            self.csv = CSVLogger(exp_name="csv", log_dir=str(run_dir))
            self.csv.log_hparams(flat if flat is not None else config)
            self.loggers.append(self.csv)
        if wandb_mode == "online":
            problem = wandb_online_problem()
            if problem is not None:  # fail fast, not after a long wait: log offline, sync later
                print(
                    f"warning: wandb online: {problem}; logging offline instead "
                    f"(`wandb sync {run_dir}/wandb/offline-run-*` once the server can be reached)",
                    file=sys.stderr,
                )
                wandb_mode = "offline"
        if wandb_mode != "disabled":
            from torchrl.record.loggers import WandbLogger

            # wandb's own 30 lines (banner, history sparklines, summary) only when asked for:
            # WANDB_SILENT=false brings them back; one line of ours says where the run is
            os.environ.setdefault("WANDB_SILENT", "true")
            self.wandb = WandbLogger(
                exp_name=name,
                offline=wandb_mode == "offline",
                save_dir=str(run_dir),
                project=project,
                group=group,
                id=wandb_id,
                config=config,
                log_env_packages=False,
            )
            self._define_panels()
            self.loggers.append(self.wandb)
            if wandb_mode == "offline" and os.environ.get("WANDB_SILENT", "").lower() in ("true", "1"):
                print(f"wandb: offline run in {run_dir}/wandb (`wandb sync {run_dir}/wandb/offline-run-*` to upload)",
                      file=sys.stderr)  # fmt: skip

    @property
    def wandb_id(self) -> str | None:
        return None if self.wandb is None else self.wandb.experiment.id

    def _define_panels(self) -> None:
        run = self.wandb.experiment
        for metric, summary in PANELS:
            group = metric.split("/")[0]
            run.define_metric(f"{group}/step")
            run.define_metric(metric, step_metric=f"{group}/step", summary=summary)

    def log(self, metrics: dict[str, float], step: int) -> None:
        for logger in self.loggers:
            logger.log_metrics(metrics, step=step)

    def close(self) -> None:
        if self.wandb is not None:
            self.wandb.experiment.finish()
            self.wandb = None


def wandb_online_problem(timeout_s: float = 3.0) -> str | None:
    """Why an online wandb run cannot start here, or None: no API key (``WANDB_API_KEY`` or a
    ``wandb login`` entry in ~/.netrc; checked without the network), or the server (``WANDB_BASE_URL``,
    default api.wandb.ai) not reachable within ``timeout_s`` seconds."""
    import netrc
    import socket
    from urllib.parse import urlparse

    base = os.environ.get("WANDB_BASE_URL", "https://api.wandb.ai")
    host = urlparse(base).hostname or "api.wandb.ai"
    key = os.environ.get("WANDB_API_KEY")
    if not key:
        try:
            key = (netrc.netrc().authenticators(host) or (None, None, None))[2]
        except (OSError, netrc.NetrcParseError):
            key = None
    if not key:
        return "no API key (set WANDB_API_KEY or run `wandb login`)"
    port = urlparse(base).port or (443 if base.startswith("https") else 80)
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return None
    except OSError as err:
        return f"cannot reach {host}:{port} within {timeout_s:g} s ({err.strerror or err})"


TORCHRL_LOGGER = "torchrl"  # the name torchrl logs under (torchrl._utils.logger)


class ProgressBar:
    """A tqdm bar over the run's frames (its rate is the throughput) with the last training
    episodes' tracking error and the last evaluation's tracking error after burn-in (the
    returns, for a task without one); a line every 30 s when stderr is not a terminal; a no-op
    when ``enabled`` is false.

    While the bar is open torchrl's logger passes warnings and errors only: its INFO lines
    (the replay storage announcing its shape at the first write, ...) would break into the bar.
    ``close`` restores the level; with the bar off torchrl logs as it is configured."""

    def __init__(self, enabled: bool, total: int, initial: int, desc: str):
        self.bar = None
        self._torchrl_level: int | None = None
        if enabled:
            import logging

            from tqdm import tqdm

            tty = sys.stderr.isatty()
            self.bar = tqdm(
                total=total,
                initial=initial,
                unit="frame",
                unit_scale=True,
                dynamic_ncols=True,
                mininterval=0.5 if tty else 30.0,
                desc=desc,
            )
            torchrl_logger = logging.getLogger(TORCHRL_LOGGER)
            self._torchrl_level = torchrl_logger.level
            if torchrl_logger.getEffectiveLevel() < logging.WARNING:
                torchrl_logger.setLevel(logging.WARNING)

    def update(self, frames: int, metrics: dict[str, float], last_eval: dict[str, float]) -> None:
        """Advance by ``frames`` and show this iteration's ``metrics`` and the last evaluation."""
        if self.bar is None:
            return
        post = {}  # the bar's own rate is the throughput; the postfix says how well it tracks
        error = metrics.get("train/episode_tracking_error_m")
        ret = metrics.get("train/episode_return_raw", metrics.get("train/episode_return"))
        if error is not None:
            post["train error"] = f"{error:.2f} m"
        elif ret is not None:  # a task without a tracking error (a gymnasium id)
            post["return"] = f"{ret:.1f}"
        if last_eval:
            eval_error = last_eval.get("eval/tracking_error_burn_in_m")
            if eval_error is not None:
                post["eval error"] = f"{eval_error:.2f} m"
            else:
                post["eval return"] = f"{last_eval.get('eval/return_raw', last_eval['eval/return']):.1f}"
        self.bar.set_postfix(post, refresh=False)
        self.bar.update(frames)

    def close(self) -> None:
        if self.bar is not None:
            import logging

            self.bar.close()
            self.bar = None
            logging.getLogger(TORCHRL_LOGGER).setLevel(self._torchrl_level)
