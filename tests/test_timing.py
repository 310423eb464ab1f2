"""The loop's phase clock and the run's overall rate (what ``bearingrl bench train`` reports)."""

from __future__ import annotations

import argparse
import time

import pytest
from train_utils import radio_config

from bearingrl.bench.train import _variant, render_table
from bearingrl.training.timing import PHASES, PhaseClock
from bearingrl.training.trainer import OffPolicyTrainer


def test_phase_clock_accumulates_seconds_and_calls_per_phase():
    clock = PhaseClock()
    for _ in range(3):
        with clock("sample"):
            time.sleep(0.002)
    clock.add("update", 0.5, calls=2)
    assert clock.calls == {"sample": 3, "update": 2}
    assert clock.seconds["sample"] >= 0.006 and clock.seconds["update"] == 0.5
    assert clock.total_s() == pytest.approx(clock.seconds["sample"] + 0.5)


def test_phase_clock_counts_a_phase_that_raises():
    clock = PhaseClock()
    with pytest.raises(RuntimeError), clock("collect"):
        raise RuntimeError("boom")
    assert clock.calls["collect"] == 1


def test_a_run_times_every_phase_within_its_wall_time_and_reports_its_overall_rate(tmp_path):
    cfg = radio_config("dqn", tmp_path, "collector.total_frames=160", "checkpoint.interval_frames=64")
    trainer = OffPolicyTrainer(cfg)
    wall0 = time.perf_counter()
    try:
        summary = trainer.run()
    finally:
        trainer.close()
    wall = time.perf_counter() - wall0
    phases = summary["phase_s"]
    assert set(PHASES) <= set(phases), set(PHASES) - set(phases)
    assert all(s > 0 for s in phases.values())
    assert sum(phases.values()) <= wall
    assert trainer.clock.calls["collect"] == 160 // 32 + 1  # five batches, then the end of the iterator
    assert trainer.clock.calls["update"] == trainer.algo.num_updates
    assert summary["fps"] == pytest.approx(summary["frames"] / summary["wall_s"], rel=1e-2)
    last = trainer.last_metrics
    assert last["time/fps_overall"] == pytest.approx(160 / last["time/elapsed_s"], rel=1e-2)


def test_bench_train_variants_parse_and_bad_ones_name_the_problem():
    assert _variant("fast:update.utd_ratio=0.25,buffer.batch_size=512") == (
        "fast",
        ["update.utd_ratio=0.25", "buffer.batch_size=512"],
    )
    for bad in ("no_colon", ":a=1", "x:novalue"):
        with pytest.raises(argparse.ArgumentTypeError, match="variant"):
            _variant(bad)


def test_bench_train_table_has_a_row_per_variant_and_the_median_of_repeats():
    run = {"frames": 1000, "updates": 500, "wall_s": 10.0, "cpu_s": 9.0, "phases": {"collect": 2.0, "update": 6.0}}
    slow = dict(run, wall_s=20.0, phases={"collect": 4.0, "update": 12.0})
    table = render_table({"config": [run, slow, run], "fast": [run]}, "header")
    lines = table.splitlines()
    assert lines[0] == "header" and len(lines) == 6
    config_row = lines[4].split(" | ")
    assert config_row[1] == "100 (50-100)"  # frames/s: median of 100, 50, 100 with the range
    assert "collect s" in lines[2] and "update s" in lines[2] and "checkpoint s" not in lines[2]
    assert lines[5].startswith("| fast | 100 | 50 |")
