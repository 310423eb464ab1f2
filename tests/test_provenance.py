"""A run records what made it: its resolved name and folder, versions, git commit, machine."""

from __future__ import annotations

import subprocess

import torch
import yaml
from train_utils import radio_config

from bearingrl import __version__
from bearingrl.training.provenance import PACKAGE_ROOT, collect_provenance, git_state
from bearingrl.training.trainer import OffPolicyTrainer


def test_a_run_saves_its_resolved_name_and_folder_and_what_made_it(tmp_path):
    cfg = radio_config("dqn", tmp_path / "runs", "collector.total_frames=32", "eval.interval_frames=0")
    cfg.name = None  # the default, timestamped name
    trainer = OffPolicyTrainer(cfg)
    try:
        trainer.run()
    finally:
        trainer.close()
    saved = yaml.safe_load((trainer.run_dir / "config.yaml").read_text())
    assert saved["name"] == trainer.run_dir.name and saved["name"]
    assert saved["run_dir"] == str(tmp_path / "runs")
    info = yaml.safe_load((trainer.run_dir / "provenance.yaml").read_text())
    assert info["bearingrl"] == __version__
    assert torch.__version__.startswith(info["libraries"]["torch"])
    assert info["machine"]["cpu_count"] >= 1 and info["python"].startswith("3.")
    assert info["git_commit"] == git_state()["git_commit"]


def test_git_state_is_the_checkouts_commit_and_dirtiness():
    state = git_state()
    if not (PACKAGE_ROOT / ".git").exists():
        assert state == {"git_commit": None, "git_dirty": None}
        return
    head = subprocess.run(["git", "-C", str(PACKAGE_ROOT), "rev-parse", "HEAD"], capture_output=True, text=True)
    assert state["git_commit"] == head.stdout.strip() and len(state["git_commit"]) == 40
    assert isinstance(state["git_dirty"], bool)
    info = collect_provenance()
    assert yaml.safe_load(yaml.safe_dump(info)) == info  # plain values only
