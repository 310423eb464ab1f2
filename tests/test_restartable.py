"""A run stopped before its first checkpoint can be started again under its name; one that
has a checkpoint is resumed, never overwritten."""

from __future__ import annotations

import pytest
from train_utils import radio_config, run_iterations

from bearingrl.files import FolderBusyError, FolderLock
from bearingrl.training import checkpoint as ckpt
from bearingrl.training.trainer import OffPolicyTrainer, RunExistsError, is_abandoned_start


def _abandoned(tmp_path):
    trainer = OffPolicyTrainer(radio_config("dqn", tmp_path, name="job"))
    trainer.start()  # config, provenance, CSV written; killed before any checkpoint
    (tmp_path / "job" / ckpt.CHECKPOINT_DIR).mkdir(exist_ok=True)
    (tmp_path / "job" / ckpt.CHECKPOINT_DIR / ".ckpt_0000000032.tmp-1.pt").write_bytes(b"")  # a killed save
    trainer.close()
    return tmp_path / "job"


def test_a_start_without_a_checkpoint_is_started_again_under_its_name(tmp_path, capsys):
    run_dir = _abandoned(tmp_path)
    assert is_abandoned_start(run_dir)
    with pytest.raises(FileNotFoundError, match="start it again under its name"):
        ckpt.resolve_checkpoint(run_dir)
    again = OffPolicyTrainer(radio_config("dqn", tmp_path, name="job"))
    try:
        run_iterations(again, 1)
        again.save_checkpoint()
    finally:
        again.close()
    assert "never saved a checkpoint: starting it afresh" in capsys.readouterr().err
    assert not any(p.name.startswith(".ckpt") for p in (run_dir / ckpt.CHECKPOINT_DIR).iterdir())
    assert len(ckpt.list_checkpoints(run_dir)) == 1


def test_a_run_with_a_checkpoint_is_never_restarted(tmp_path):
    trainer = OffPolicyTrainer(radio_config("dqn", tmp_path, name="job"))
    run_iterations(trainer, 1)
    trainer.save_checkpoint()
    trainer.close()
    with pytest.raises(RunExistsError, match="--resume"):
        OffPolicyTrainer(radio_config("dqn", tmp_path, name="job")).start()


def test_an_abandoned_start_held_by_a_live_process_is_not_cleared(tmp_path):
    run_dir = _abandoned(tmp_path)
    with FolderLock(run_dir):  # another process is starting this run right now
        trainer = OffPolicyTrainer(radio_config("dqn", tmp_path, name="job"))
        try:
            with pytest.raises(FolderBusyError):
                trainer.start()
        finally:
            trainer.close()
    assert (run_dir / "config.yaml").is_file()
