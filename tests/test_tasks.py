"""The trainer knows no task: ``bearingrl.training.tasks`` says what each one builds and reads,
a new task plugs in without touching the loop, and the reward options travel as one object."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from train_utils import gym_config, radio_config, run_iterations

from bearingrl.envs.make import RewardOptions
from bearingrl.training import tasks
from bearingrl.training.trainer import OffPolicyTrainer

TRAINING = Path(tasks.__file__).parent


@pytest.mark.parametrize("module", ["trainer.py", "factory.py", "policy_io.py"])
def test_the_loop_and_its_factories_never_ask_which_task_it_is(module):
    code = "\n".join(line for line in (TRAINING / module).read_text().splitlines() if not line.lstrip().startswith("#"))
    assert not re.search(r"is_radiolocation|RADIOLOCATION|== \"radiolocation\"|\"info\", \"tracking_error\"", code)


def test_each_task_name_has_its_task():
    assert isinstance(tasks.task_of(radio_config("dqn", Path("."))), tasks.RadiolocationTask)
    assert isinstance(tasks.task_of(gym_config("dqn", Path("."))), tasks.GymnasiumTask)


def test_a_new_task_plugs_in_without_touching_the_trainer(tmp_path, monkeypatch):
    class Counted(tasks.GymnasiumTask):
        """CartPole with a batch metric and a run-name part of its own."""

        def batch_metrics(self, next_data):
            return {"train/steps_seen": float(next_data.numel())}

        def short_name(self, cfg):
            return "counted"

    monkeypatch.setitem(tasks.TASKS, "CartPole-v1", Counted())
    cfg = gym_config("dqn", tmp_path, name="null")  # the default run name
    trainer = OffPolicyTrainer(cfg)
    try:
        (metrics,) = run_iterations(trainer, 1)
    finally:
        trainer.close()
    assert metrics["train/steps_seen"] == cfg.collector.frames_per_batch
    assert "_counted_" in trainer.name  # the default run name asks the task
    assert "train/tracking_error_m" not in metrics  # the radiolocation task's metrics are its own


def test_the_radiolocation_task_adds_its_metrics_and_the_gymnasium_one_does_not(tmp_path):
    radio = OffPolicyTrainer(radio_config("dqn", tmp_path / "r"))
    gym = OffPolicyTrainer(gym_config("dqn", tmp_path / "g"))
    try:
        (r,) = run_iterations(radio, 1)
        (g,) = run_iterations(gym, 1)
    finally:
        radio.close()
        gym.close()
    assert {"train/tracking_error_m", "train/near_collision_rate", "train/reward_raw"} <= set(r)
    assert not any(k.startswith(("train/tracking", "train/term_", "train/near")) for k in g)


def test_the_reward_options_are_one_checked_object():
    cfg = radio_config("dqn", Path("."), "task.reward=weighted", "task.reward_params={l1: 5.0}", "task.reward_loc=4.7")
    options = cfg.task.reward_options
    assert options == RewardOptions("weighted", {"l1": 5.0}, 4.7, 1.0)
    with pytest.raises(ValueError, match="reward_scale"):
        RewardOptions(scale=0.0)
    with pytest.raises(ValueError, match="reward"):
        RewardOptions(name="no_such_shaping")
