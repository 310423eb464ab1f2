"""``bearingrl bench quality``: time to quality read from a recipe's training logs."""

from __future__ import annotations

from pathlib import Path

import pytest

from bearingrl import cli
from bearingrl.bench.quality import ELAPSED_LOG, ERROR_LOG, FPS_LOG, quality_table, seed_timing, time_to_quality


def _write(path: Path, rows) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{f},{v}\n" for f, v in rows))


def _seed(folder: Path, errors, seconds_per_batch: float, batches: int = 10, batch: int = 1000) -> Path:
    _write(folder / ERROR_LOG, [(batch * (i + 1), e) for i, e in enumerate(errors)])
    _write(folder / ELAPSED_LOG, [(batch * (i + 1), seconds_per_batch * (i + 1)) for i in range(batches)])
    _write(folder / FPS_LOG, [(batch * (i + 1), batch / seconds_per_batch) for i in range(batches)])
    (folder / "config.yaml").write_text("algorithm: td3\n")
    (folder / "provenance.yaml").write_text("machine: {cpu: Test CPU, cpu_count: 2}\n")
    return folder


def test_time_to_quality_is_when_the_trailing_mean_reaches_the_final_value_for_good():
    elapsed = [(1000.0 * (i + 1), 6.0 * (i + 1)) for i in range(10)]
    # a dip early (within 10 % of the end) that does not last does not count
    errors = [(1000.0 * (i + 1), e) for i, e in enumerate([20, 4, 20, 20, 10, 5, 4, 4, 4, 4])]
    assert time_to_quality(errors, elapsed, window=1, tolerance=0.10) == 42.0  # frame 6000: 5 m > 4.4 m; 7000
    assert time_to_quality(errors, elapsed, window=1, tolerance=0.30) == 36.0  # 5 m <= 5.2 m from frame 6000
    assert time_to_quality(errors, elapsed, window=1, tolerance=0.25) == 36.0
    assert time_to_quality(errors, elapsed, window=1, tolerance=0.20) == 42.0
    # the trailing mean of 3 smooths the curve, so quality comes later
    assert time_to_quality(errors, elapsed, window=3, tolerance=0.10) == 48.0  # 6.33, then 4.33 m at 8000
    with pytest.raises(ValueError, match="at least one evaluation"):
        time_to_quality([], elapsed, 3, 0.1)


def test_the_table_has_the_median_and_range_over_seeds_and_the_machine(tmp_path):
    recipe = tmp_path / "my_recipe"
    for seed, seconds in ((0, 6.0), (1, 12.0), (2, 9.0)):
        _seed(recipe / "seeds" / f"s{seed}", [10, 8, 6, 5, 5, 5, 5, 5, 5, 5], seconds)
    timing = seed_timing(recipe / "seeds" / "s1", window=1, tolerance=0.1)
    assert (timing.frames, timing.wall_s, timing.frames_per_s, timing.final_error_m) == (10000, 120.0, 1000 / 12, 5.0)
    row = quality_table([recipe], window=1, tolerance=0.1).splitlines()[-1]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[:4] == ["my_recipe", "td3", "3", "10,000"]
    assert cells[4] == "1.5 [1.0, 2.0]"  # 90, 60 and 120 s
    assert cells[6] == "0.6 [0.4, 0.8]"  # batch 4 of each: 36, 24 and 48 s
    assert cells[7] == "5.00 [5.00, 5.00]" and cells[8] == "Test CPU, 2 cores"


def test_the_command_writes_the_table_and_names_a_folder_that_is_not_a_run(tmp_path, capsys):
    run = _seed(tmp_path / "one_run", [10, 5], 6.0)
    out = tmp_path / "q.md"
    assert cli.main(["bench", "quality", str(run), "--out", str(out)]) == 0
    assert "| one_run | td3 | 1 |" in out.read_text() and "| one_run |" in capsys.readouterr().out
    (tmp_path / "empty").mkdir()
    assert cli.main(["bench", "quality", str(tmp_path / "empty")]) == 1
    assert "neither a recipe folder" in capsys.readouterr().out
    assert cli.main(["bench", "quality", str(run), "--tolerance", "2"]) == 2
    assert "--tolerance: must be in [0, 1]" in capsys.readouterr().err
