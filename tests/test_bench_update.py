"""``bearingrl bench update``: the SAC row (its one way) and the refused names."""

from __future__ import annotations

from bearingrl.cli import main as bearingrl_main


def test_sac_is_timed_its_one_way(tmp_path, capsys):
    out = tmp_path / "update.md"
    args = ["bench", "update", "--algos", "sac", "--reps", "1", "--inner", "2", "--warmup", "1", "--out", str(out)]
    assert bearingrl_main(args) == 0
    rows = [line for line in out.read_text().splitlines() if line.startswith("| sac |")]
    assert [row.split("|")[2].strip() for row in rows] == ["torchrl"]  # no direct or compiled SAC update
    assert float(rows[0].split("|")[3].split()[0]) > 0


def test_an_unknown_learner_is_refused_with_the_allowed_names(capsys):
    assert bearingrl_main(["bench", "update", "--algos", "ppo"]) == 2
    assert "['dqn', 'td3', 'sac']" in capsys.readouterr().out
