"""The shared benchmark timing helper (``bearingrl.bench.timing``): statistics of hand-made
samples, the noisy-cell flag, the round-robin order, and that every benchmark's table shows the
spread next to its medians. No timed assertions: the machine is shared."""

import math
import re

import pytest

from bearingrl.bench.timing import NOISY_SPREAD, Timing, measure, spread_note, time_calls
from bearingrl.cli import main as cli_main

CELL = r"[0-9.]+ \([0-9.]+-[0-9.]+\)\*?"  # "median (min-max)" with the optional noise flag


def test_timing_reports_median_range_and_spread_of_its_samples():
    t = Timing(wall_s=(0.003, 0.001, 0.002, 0.010), cpu_s=(0.001, 0.001, 0.001, 0.001))
    assert t.median == pytest.approx(0.0025)
    assert t.cpu_median == pytest.approx(0.001)
    assert t.spread() == pytest.approx((0.010 - 0.001) / 0.0025)
    assert t.spread(cpu=True) == 0.0
    assert t.noisy() and not t.noisy(cpu=True)
    assert t.cell() == "2.500 (1.000-10.000)*"
    assert t.cell(cpu=True) == "1.000 (1.000-1.000)"
    assert t.cell(scale=1e6, digits=0) == "2500 (1000-10000)*"


def test_the_flag_is_set_only_beyond_the_threshold():
    # median 1.0, range 0.5 = the threshold exactly: not flagged; a little wider: flagged.
    at = Timing(wall_s=(0.75, 1.0, 1.25), cpu_s=(1.0, 1.0, 1.0))
    beyond = Timing(wall_s=(0.75, 1.0, 1.26), cpu_s=(1.0, 1.0, 1.0))
    assert at.spread() == pytest.approx(NOISY_SPREAD) and not at.noisy()
    assert beyond.noisy() and not beyond.noisy(threshold=0.6)
    assert "*" in beyond.cell() and "*" not in beyond.cell(threshold=0.6)
    assert Timing((0.0, 1.0), (0.0, 0.0)).spread() == 2.0  # median 0.5, range 1
    assert math.isinf(Timing((0.0, 0.0, 1.0), (0.0, 0.0, 0.0)).spread())
    assert "0.5" in spread_note() and "*" in spread_note()


def test_timing_rejects_empty_or_unequal_samples():
    with pytest.raises(ValueError, match="Timing.wall_s"):
        Timing((), ())
    with pytest.raises(ValueError, match="Timing.wall_s"):
        Timing((1.0, 2.0), (1.0,))


def test_measure_runs_round_robin_with_warmup_and_inner_calls():
    calls = []
    contenders = {"a": lambda: calls.append("a"), "b": lambda: calls.append("b")}
    timings = measure(contenders, reps=3, inner={"a": 2, "b": 1}, warmup=1, on_repetition=calls.append)
    assert calls == ["a", "b"] + ["a", "a", "b", 1, "a", "a", "b", 2, "a", "a", "b", 3]
    assert set(timings) == {"a", "b"}
    assert all(len(t.wall_s) == 3 and len(t.cpu_s) == 3 for t in timings.values())
    assert all(w >= 0 for t in timings.values() for w in t.wall_s)


def test_time_calls_passes_the_setup_value_and_counts_calls():
    seen = []
    time_calls(seen.append, inner=4, setup=lambda: len(seen))
    assert seen == [0, 1, 2, 3]
    counter = []
    time_calls(lambda: counter.append(1), inner=5)
    assert len(counter) == 5
    time_calls(lambda: counter.append(1), min_time=0.0)  # no inner: at least one call
    assert len(counter) == 6


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(inner=0), "inner"),
        (dict(inner=1.5), "inner"),
        (dict(min_time=-1.0), "min_time"),
        (dict(min_time=math.nan), "min_time"),
    ],
)
def test_time_calls_rejects_bad_settings(kwargs, field):
    with pytest.raises(ValueError, match=field):
        time_calls(lambda: None, **kwargs)


@pytest.mark.parametrize("kwargs, field", [(dict(reps=0), "reps"), (dict(reps=2, warmup=-1), "warmup")])
def test_measure_rejects_bad_settings(kwargs, field):
    with pytest.raises(ValueError, match=field):
        measure({"a": lambda: None}, **kwargs)


def _rows(text: str, first: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.startswith(first)]


def test_bench_env_table_shows_spreads(tmp_path):
    out = tmp_path / "env.md"
    code = cli_main(
        [
            "bench",
            "env",
            "--batch",
            "2",
            "--particles",
            "30",
            "--threads",
            "1",
            "--reps",
            "2",
            "--warmup",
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
    rows = _rows(text, "| 1 | 2 | 30 |")
    assert len(rows) == 2
    assert all(re.search(rf"\| {CELL} \| {CELL} \|", r) for r in rows)
    assert spread_note() in text


def test_bench_backends_table_shows_spreads(tmp_path, capsys):
    out = tmp_path / "backends.md"
    assert (
        cli_main(
            [
                "bench",
                "backends",
                "--batch",
                "2",
                "--particles",
                "30",
                "--backends",
                "eager",
                "--reps",
                "2",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    text = out.read_text()
    assert text.startswith("bearingrl bench backends --batch 2 --particles 30 --backends eager --reps 2 --out ")
    (row,) = _rows(text, "| 2 | 30 | 1 | eager |")
    assert re.search(rf"\| {CELL} \| {CELL} \| .* \| {CELL} \| [-+0-9]+% \|$", row)
    assert spread_note() in text


def test_bench_greedy_and_planners_tables_show_spreads(tmp_path):
    greedy, planners = tmp_path / "greedy.md", tmp_path / "planners.md"
    assert cli_main(["bench", "greedy", "--quick", "--particles", "40", "--min-time", "0", "--out", str(greedy)]) == 0
    (row,) = _rows(greedy.read_text(), "| 1 | 40 | 1 |")
    assert re.search(rf"\| {CELL} \| {CELL} \| {CELL} \| [0-9.]+ \|$", row)
    assert "bearing sensor" in greedy.read_text()
    antenna = tmp_path / "antenna.md"
    argv = ["bench", "greedy", "--quick", "--particles", "40", "--min-time", "0", "--fused", "--sensor", "dir_omni"]
    assert cli_main([*argv, "--out", str(antenna)]) == 0
    assert "dir_omni sensor" in antenna.read_text() and _rows(antenna.read_text(), "| 1 | 40 | 1 |")
    assert (
        cli_main(
            ["bench", "planners", "--policies", "greedy:K=1", "--batch", "1,2", "--reps", "2", "--out", str(planners)]
        )
        == 0
    )
    text = planners.read_text()
    (row,) = _rows(text, "| `greedy:K=1` |")
    assert re.search(rf"^\| `greedy:K=1` \| {CELL} \| {CELL} \| {CELL} \| {CELL} \|$", row)
    assert spread_note() in greedy.read_text() and spread_note() in text


def test_measure_gives_each_contender_its_own_setup():
    seen = {"a": [], "b": []}
    contenders = {"a": seen["a"].append, "b": seen["b"].append}
    measure(contenders, reps=2, inner=2, warmup=1, setup={"a": lambda: "x", "b": lambda: len(seen["b"])})
    assert seen["a"] == ["x"] * 5
    assert seen["b"] == [0, 1, 2, 3, 4]


def test_a_policy_of_the_continuous_action_is_timed_in_its_own_world():
    from bearingrl.bench.planner_latency import time_planner
    from bearingrl.config import EnvConfig

    world = EnvConfig(action_space="continuous", n_particles=100)
    timing = time_planner("random", 2, reps=2, warmup=1, env_config=world)  # the warm-up steps take velocities
    assert len(timing.wall_s) == 2 and all(t > 0 for t in timing.wall_s)


def test_bench_backends_times_several_emitters_per_particle_update_against_one(tmp_path, capsys):
    args = ["bench", "backends", "--batch", "2", "--particles", "30", "--backends", "eager,fused"]
    assert cli_main([*args, "--emitters", "1,2", "--reps", "2", "--out", str(tmp_path / "b.md")]) == 0
    text = (tmp_path / "b.md").read_text()
    assert len(_rows(text, "| 2 | 30 | 1 | fused |")) == len(_rows(text, "| 2 | 30 | 2 | fused |")) == 1
    assert re.search(
        r"B=2 N=30 K=2: [0-9.]+ M p-u/s, [0-9.]+x K=1's time per particle update \(target <= 2\.5x\)", text
    )


def test_bench_backends_refuses_an_emitter_count_outside_one_to_four(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli_main(["bench", "backends", "--emitters", "1,5"])
    assert exit_info.value.code == 2
    assert "--emitters: must be comma-separated integers in [1, 4]" in capsys.readouterr().err
