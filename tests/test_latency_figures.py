"""The decision latencies the README and the zoo cards state are those of the shipped benchmark
files (``bearingrl/data/bench/``, each written by the ``bearingrl bench planners``
command in its first line), as the result tables are those of the result files."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from bearingrl.yamlio import load_yaml

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "bearingrl" / "data" / "bench"
ZOO = load_yaml((ROOT / "bearingrl" / "data" / "policies" / "zoo.yaml").read_text())
README = (ROOT / "README.md").read_text()


def medians(name: str) -> dict[str, float]:
    """``{policy spec: median ms per decision at B = 1}`` of a shipped benchmark file."""
    rows = {}
    for line in (BENCH / name).read_text().splitlines():
        found = re.match(r"^\| `([^`]+)` \| ([0-9.]+) \(", line)
        if found:
            rows[found.group(1)] = float(found.group(2))
    return rows


def readme_row(policy: str) -> str:
    """The README's "Which policy for what" row of ``policy``."""
    section = README.split("## Which policy for what", 1)[1].split("\n## ", 1)[0]
    (row,) = [line for line in section.splitlines() if f"| `{policy}` |" in line]
    return row


def as_stated(ms: float) -> str:
    """How a latency is written: milliseconds with one decimal under 100 ms, else seconds with two."""
    return f"{ms:.1f} ms" if ms < 100 else f"{ms / 1000:.2f} s"


BEARING, FRONT_BACK = "latency-bearing.md", "latency-front-back.md"
FB_SAC = "pretrained:sac_entropy_shield_front_back_avg5"
GUIDED = f"mcts:iterations=20:depth=9:backend=fused+prior:{FB_SAC}"
EAGER_GUIDED = f"mcts:iterations=20:depth=9+prior:{FB_SAC}"


@pytest.mark.parametrize(
    ("where", "text", "file", "policy"),
    [
        ("README greedy", lambda: readme_row("greedy"), BEARING, "greedy"),
        ("README SAC", lambda: readme_row("pretrained:sac_entropy_shield_avg5"), BEARING,
         "pretrained:sac_entropy_shield_avg5"),
        ("README tree", lambda: readme_row(GUIDED), FRONT_BACK, GUIDED),
        ("README eager tree", lambda: readme_row(GUIDED), FRONT_BACK, EAGER_GUIDED),
        ("README front/back SAC", lambda: readme_row(GUIDED), FRONT_BACK, FB_SAC),
        ("zoo SAC", lambda: ZOO["sac_entropy_shield_avg5"]["use_for"], BEARING, "pretrained:sac_entropy_shield_avg5"),
        ("zoo front/back SAC", lambda: ZOO["sac_entropy_shield_front_back_avg5"]["use_for"], FRONT_BACK, FB_SAC),
        ("zoo tree", lambda: ZOO["sac_entropy_shield_front_back_avg5"]["use_for"], FRONT_BACK, GUIDED),
    ],
)  # fmt: skip
def test_a_stated_latency_is_the_benchmark_files(where, text, file, policy):
    stated = as_stated(medians(file)[policy])
    assert stated in text(), f"{where}: {stated} ({file}, `{policy}`) is not in {text()!r}"


def test_each_benchmark_file_names_its_command_machine_and_backend():
    for name in (BEARING, FRONT_BACK):
        head = (BENCH / name).read_text().splitlines()[:4]
        assert head[0].startswith("bearingrl bench planners "), name
        assert any(line.startswith("machine: ") for line in head) and any("backend" in line for line in head), name
