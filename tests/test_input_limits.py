"""Sizes are checked against memory before any work: a compare too large for the machine is one
line naming --episodes, and no output folder is made."""

from __future__ import annotations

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
    assert main(["bench", "greedy", "--reps", "0"]) == 2
    assert "--reps: must be an integer >= 1, got 0" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["bench", "planners", "--out", str(blocker / "table.md")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
