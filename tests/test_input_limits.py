"""Sizes are checked against memory before any work: a compare too large for the machine is one
line naming --episodes, and no output folder is made."""

from __future__ import annotations

import pytest

from bearingrl.cli import main


def test_too_many_episodes_is_one_line_before_the_output_folder(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["compare", "--episodes", "100000000", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--episodes" in err and "GiB of per-step records" in err and "Traceback" not in err
    assert not out.exists()


def test_a_suite_too_large_is_refused_the_same_way(tmp_path, capsys):
    assert main(["compare", "--eval-set", "suite-v2", "--episodes", "100000000", "--out", str(tmp_path / "o")]) == 2
    assert "GiB of per-step records" in capsys.readouterr().err


def test_bench_checks_its_counts_and_out_before_any_timing(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:  # argparse's own usage error
        main(["bench", "greedy", "--reps", "0"])
    assert stop.value.code == 2
    assert "--reps: the value must be an integer >= 1, got '0'" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["bench", "planners", "--out", str(blocker / "table.md")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


@pytest.mark.parametrize(
    "text, expected",
    [
        ("name: x\nenv: 5\n", "env must be a mapping of EnvConfig fields, got 5"),
        ("name: x\nconfidence_threshold: null\n", "EvalSet.confidence_threshold must be in (0, 1], got None"),
        ("name: [x\n", "not valid YAML at line 2"),
        (b"\x00\x01\xff", "not"),
    ],
    ids=["env-not-a-mapping", "threshold-null", "broken-yaml", "binary"],
)
def test_a_malformed_eval_set_is_one_line_naming_the_file(text, expected, tmp_path, capsys):
    path = tmp_path / "set.yaml"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    assert main(["compare", "--eval-set", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_an_override_that_is_not_yaml_is_one_line(capsys):
    assert main(["train", "dqn", "env.sigma_deg=[1", "--check"]) == 2
    err = capsys.readouterr().err
    assert "override 'env.sigma_deg=[1': the value '[1' is not valid YAML" in err and "Traceback" not in err


def test_a_replay_buffer_larger_than_memory_is_refused_by_check(capsys):
    assert main(["train", "dqn", "buffer.size=2000000000", "--check"]) == 2
    err = capsys.readouterr().err
    assert "buffer.size=2000000000 transitions of about" in err and "GiB" in err and "Traceback" not in err


def test_a_full_disk_during_a_checkpoint_is_one_line_and_the_run_stays_resumable(tmp_path, monkeypatch, capsys):
    import torch

    from bearingrl.files import atomic_torch_save

    def full_disk(obj, f, *args, **kwargs):  # what torch's zip writer raises when the disk fills up
        open(f, "wb").write(b"partial")
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 217088 vs 216976")

    monkeypatch.setattr(torch, "save", full_disk)
    with pytest.raises(OSError, match="no space left on the device to write"):
        atomic_torch_save({"x": 1}, tmp_path / "ckpt.pt")
    assert list(tmp_path.iterdir()) == []  # no temporary file left behind
    from train_utils import RADIO

    args = ["train", "dqn", *RADIO, "algo.compile=false", f"run_dir={tmp_path}", "name=full"]
    args.append("checkpoint.interval_frames=32")
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "no space left on the device" in err and "Traceback" not in err
    # the disk filled during the first checkpoint: nothing to resume, the way on is a new start
    assert "nothing to resume: start it again with the same command" in err and "--resume" not in err


def test_a_binary_sweep_file_is_one_line(tmp_path, capsys):
    path = tmp_path / "sweep.yaml"
    path.write_bytes(b"\x00\x01\xff")
    assert main(["sweep", "--config", str(path), "--check"]) == 2
    err = capsys.readouterr().err
    assert "not a text file" in err and "Traceback" not in err
