"""A run whose total_frames cuts its exploration schedule short says so before it starts."""

from __future__ import annotations

import pytest

from bearingrl.cli import main
from bearingrl.training.config import load_train_config, schedule_warnings, shipped_config_names


@pytest.mark.parametrize("name", shipped_config_names())
def test_no_shipped_config_cuts_its_own_schedules(name):
    algo = name.split("/")[-1].split("_")[0]
    assert schedule_warnings(load_train_config(algo, name, [])) == []


def test_a_short_dqn_run_warns_that_epsilon_is_still_high(capsys):
    assert main(["train", "dqn", "collector.total_frames=20480", "--check"]) == 0
    err = capsys.readouterr().err
    assert "warning: algo.eps_annealing_frames=50000 is more than collector.total_frames=20480" in err
    assert "epsilon is still 0.61" in err


def test_random_frames_covering_the_whole_run_are_named():
    cfg = load_train_config("dqn", "dqn", ["collector.total_frames=4096", "collector.init_random_frames=5000"])
    lines = schedule_warnings(cfg)
    assert any("every frame is a random action" in line for line in lines)
