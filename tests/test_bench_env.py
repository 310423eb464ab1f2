"""Smoke test of the simulator throughput benchmark (``bearingrl bench env``): it runs on a
tiny grid and prints the expected table rows (no timing asserts: the machine is shared)."""

import re

import pytest

from bearingrl.bench.env_throughput import PATHS, format_markdown, machine_info, run_benchmark
from bearingrl.cli import main as cli_main


def _table_rows(text: str) -> list[list[str]]:
    lines = [ln for ln in text.splitlines() if ln.startswith("| ") and not ln.startswith("| threads")]
    return [[c.strip() for c in ln.strip("|").split("|")] for ln in lines]


def test_benchmark_function_yields_one_row_per_path_and_cell():
    rows = run_benchmark(batches=[1, 3], particles=[40], threads=[1], reps=1, warmup=1, min_rep_s=0.0)
    assert [(r.batch, r.particles, r.path) for r in rows] == [(b, 40, p) for b in (1, 3) for p in PATHS]
    for r in rows:
        assert (
            r.step_s > 0 and r.env_steps_per_s > 0 and r.particle_updates_per_s == pytest.approx(r.env_steps_per_s * 40)
        )
        assert r.speedup is not None and r.speedup > 0
    text = format_markdown(rows, dict(reps=1, warmup=1, min_rep_s=0.0), machine_info())
    table = _table_rows(text)
    assert len(table) == 6
    assert [row[3] for row in table] == list(PATHS) * 2
    assert all(row[0] == "1" and row[2] == "40" for row in table)
    assert "Machine:" in text and "torch" in text


def test_unknown_paths_are_rejected():
    with pytest.raises(ValueError, match="unknown path"):
        run_benchmark([1], [10], paths=["warp_drive"])


def test_bench_env_command_writes_the_table(tmp_path, capsys):
    out = tmp_path / "bench.md"
    code = cli_main(
        [
            "bench",
            "env",
            "--quick",
            "--batch",
            "2",
            "--particles",
            "30",
            "--reps",
            "1",
            "--min-time",
            "0",
            "--paths",
            "bare_sim,naive_loop",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    text = out.read_text()
    table = _table_rows(text)
    assert [row[3] for row in table] == ["bare_sim", "naive_loop"]
    cell = r"[0-9.]+ \([0-9.]+-[0-9.]+\)\*?"  # median (min-max), * when noisy
    assert re.search(rf"\| 1 \| 2 \| 30 \| bare_sim \| {cell} \| {cell} \|", text)
    assert text in capsys.readouterr().out


def test_bench_without_a_name_explains_the_choices(capsys):
    assert cli_main(["bench"]) == 2
    assert "env" in capsys.readouterr().out
