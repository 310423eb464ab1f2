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


def _start_again(tmp_path, run_dir) -> None:
    """``run_dir`` is an abandoned start, ``--resume`` says so, and a run of its name starts again."""
    assert is_abandoned_start(run_dir)
    with pytest.raises(FileNotFoundError, match="start it again under its name"):
        ckpt.resolve_checkpoint(run_dir)
    again = OffPolicyTrainer(radio_config("dqn", tmp_path, name="job"))
    try:
        run_iterations(again, 1)
        again.save_checkpoint()
    finally:
        again.close()


def test_a_start_without_a_checkpoint_is_started_again_under_its_name(tmp_path, capsys):
    run_dir = _abandoned(tmp_path)
    _start_again(tmp_path, run_dir)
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


# --------------------------------------------------------------------------- through the CLI

OOM = "[enforce fail at alloc_cpu.cpp:117] data. DefaultCPUAllocator: can't allocate memory: you tried to allocate 8 GB"


def _train(tmp_path, *extra: str) -> int:
    from train_utils import RADIO

    from bearingrl import cli

    return cli.main(["train", "dqn", *RADIO, "algo.compile=false", f"run_dir={tmp_path}", "name=job", *extra])


def _fail_buffer_write(monkeypatch, at_call: int, error: BaseException) -> None:
    """The replay buffer's ``at_call``-th write raises ``error`` (what the allocator does when
    the buffer's storage cannot be had)."""
    from bearingrl.training import trainer as trainer_module

    real = trainer_module.make_replay_buffer

    def failing(cfg):
        buffer = real(cfg)
        extend, calls = buffer.extend, []

        def extend_or_fail(data):
            calls.append(1)
            if len(calls) == at_call:
                raise error
            return extend(data)

        buffer.extend = extend_or_fail
        return buffer

    monkeypatch.setattr(trainer_module, "make_replay_buffer", failing)


def _one_line(capsys) -> str:
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("bearingrl train:")]
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize("error", [RuntimeError(OOM), MemoryError()], ids=["torch allocator", "MemoryError"])
def test_an_allocation_failure_at_the_first_buffer_write_is_one_line_and_the_run_starts_again(
    tmp_path, monkeypatch, capsys, error
):
    _fail_buffer_write(monkeypatch, 1, error)
    assert _train(tmp_path, "collector.total_frames=64") == 1
    line = _one_line(capsys)
    assert "out of memory" in line and "buffer.size" in line
    assert "nothing to resume: start it again with the same command" in line
    assert is_abandoned_start(tmp_path / "job")
    monkeypatch.undo()
    assert _train(tmp_path, "collector.total_frames=64") == 0  # the same command, the same name
    saved = [p.name for p in ckpt.list_checkpoints(tmp_path / "job")]
    assert saved == [ckpt.checkpoint_path(tmp_path / "job", 64).name]


def test_an_allocation_failure_after_a_checkpoint_says_resume_and_the_resume_finishes(tmp_path, monkeypatch, capsys):
    _fail_buffer_write(monkeypatch, 3, RuntimeError(OOM))  # batches 1 and 2 are in; checkpoint at 64
    assert _train(tmp_path, "collector.total_frames=128", "checkpoint.interval_frames=64") == 1
    line = _one_line(capsys)
    assert "out of memory" in line and f"--resume {tmp_path / 'job'}" in line
    monkeypatch.undo()
    from bearingrl import cli

    assert cli.main(["train", "dqn", "--resume", str(tmp_path / "job")]) == 0
    assert ckpt.list_checkpoints(tmp_path / "job")[-1].name == ckpt.checkpoint_path(tmp_path / "job", 128).name


def test_an_error_that_is_not_about_memory_is_not_called_one(tmp_path, monkeypatch):
    _fail_buffer_write(monkeypatch, 1, RuntimeError("shape mismatch"))
    with pytest.raises(RuntimeError, match="shape mismatch"):
        _train(tmp_path, "collector.total_frames=64")


def test_ctrl_c_before_the_first_checkpoint_says_start_again_not_resume(tmp_path, monkeypatch, capsys):
    _fail_buffer_write(monkeypatch, 1, KeyboardInterrupt())
    assert _train(tmp_path, "collector.total_frames=64") == 130
    err = capsys.readouterr().err
    assert "start it again with the same command" in err and "--resume" not in err


def _tree(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize(
    "foreign",
    ["checkpoints/model.safetensors", "csv/weights.bin", "notes.txt", "wandb/my_sweep.json"],
)
def test_a_folder_that_only_looks_like_an_abandoned_start_is_refused_and_kept(tmp_path, foreign):
    run_dir = _abandoned(tmp_path)
    (run_dir / foreign).parent.mkdir(parents=True, exist_ok=True)
    (run_dir / foreign).write_bytes(b"another tool's file")
    before = _tree(run_dir)
    assert not is_abandoned_start(run_dir)
    with pytest.raises(RunExistsError, match="did not write"):
        OffPolicyTrainer(radio_config("dqn", tmp_path, name="job"))
    assert _tree(run_dir) == before


def test_a_config_yaml_of_another_tool_is_not_taken_for_a_start(tmp_path):
    folder = tmp_path / "job"
    (folder / "checkpoints").mkdir(parents=True)
    (folder / "config.yaml").write_text("model: resnet50\nlr: 0.1\n")
    assert not is_abandoned_start(folder)
    with pytest.raises(RunExistsError):
        OffPolicyTrainer(radio_config("dqn", tmp_path, name="job"))
    assert (folder / "config.yaml").read_text() == "model: resnet50\nlr: 0.1\n"


def test_desktop_litter_does_not_turn_an_abandoned_start_into_a_dead_end(tmp_path, capsys):
    run_dir = _abandoned(tmp_path)
    (run_dir / ".DS_Store").write_bytes(b"\0\0\0\1Bud1")
    (run_dir / ".config.tmp-4242.yaml").write_text("half a config")  # an atomic write killed -9
    _start_again(tmp_path, run_dir)
    assert not (run_dir / ".DS_Store").exists() and len(ckpt.list_checkpoints(run_dir)) == 1
