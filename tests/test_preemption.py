"""Preemption: SIGTERM (what SLURM and Kubernetes send before they kill) saves a checkpoint of
the finished frames and exits with a resume hint."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from train_utils import RADIO

from bearingrl.training import checkpoint as ckpt
from bearingrl.training.trainer import OffPolicyTrainer

ROOT = Path(__file__).resolve().parent.parent


def test_sigterm_saves_a_checkpoint_and_exits_with_a_resume_hint(tmp_path):
    command = [sys.executable, "-m", "bearingrl.cli", "train", "dqn", *RADIO, "algo.compile=false"]
    command += [f"run_dir={tmp_path}", "name=job"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "disabled"}
    proc = subprocess.Popen(command, cwd=ROOT, env=env, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        csv_dir = tmp_path / "job" / "csv"
        while time.monotonic() < deadline and not (csv_dir.is_dir() and any(csv_dir.iterdir())):
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.2)
        time.sleep(1.0)  # some iterations in
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    assert "stopped by SIGTERM" in err and f"--resume {tmp_path / 'job'}" in err
    saved = ckpt.resolve_checkpoint(tmp_path / "job")
    frames = ckpt.load_checkpoint(tmp_path / "job")["counters"]["frames"]
    assert frames > 0
    resumed = OffPolicyTrainer(resume=saved)
    try:
        assert resumed.frames == frames and resumed.resumed_exactly
    finally:
        resumed.close()
