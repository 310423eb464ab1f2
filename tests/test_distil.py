"""Distilling a planner into a network (bearingrl.distil, ``bearingrl distil``)."""

from __future__ import annotations

import math
import re

import pytest
import torch

from bearingrl.cli import main as bearingrl_main
from bearingrl.distil import DistilConfig, Distiller, read_log, safe_labels
from bearingrl.training.config import load_train_config
from bearingrl.training.policy_io import load_policy

TINY = ["env.n_particles=200", "env.horizon=24", "env.domain_size_m=120.0"]


def tiny_config(extra: list[str] | None = None):
    return load_train_config("sac", "sac_entropy_shield_front_back", [*TINY, *(extra or [])])


def settings(**kw) -> DistilConfig:
    base = {"teacher": "greedy", "rounds": 2, "num_envs": 8, "epochs": 40, "batch_size": 64, "lr": 3e-3}
    return DistilConfig(**{**base, **kw})


def test_a_safe_teacher_action_is_the_label_and_an_unsafe_one_becomes_the_best_safe_one():
    action = torch.tensor([0, 1, 2, 2])
    q = torch.tensor(
        [
            [0.9, 0.5, 0.1],
            [0.2, 0.9, 0.8],  # 1 is unsafe: the best safe is 2
            [0.7, -math.inf, 0.9],  # 2 is unsafe, 1 unvisited: 0
            [-math.inf, -math.inf, 0.9],  # 2 unsafe, no safe visited action: the fallback
        ]
    )
    mask = torch.tensor([[True, True, True], [True, False, True], [True, True, False], [True, True, False]])
    fallback = torch.tensor([1, 0, 1, 1])
    assert safe_labels(action, q, mask, fallback).tolist() == [0, 2, 0, 1]
    assert safe_labels(action, q, None, fallback).tolist() == action.tolist()
    none = torch.full((4, 1), -math.inf)  # a teacher without Q values (greedy)
    assert safe_labels(action, none, mask, fallback).tolist() == [0, 0, 1, 1]


def test_the_teacher_drives_first_then_the_student_with_a_shrinking_share_of_teacher_steps():
    s = DistilConfig(rounds=5, teacher_rounds=2, beta=0.5)
    assert [s.follow_probability(r) for r in range(5)] == [1.0, 1.0, 0.5, 0.25, 0.125]
    assert DistilConfig(rounds=3, teacher_rounds=0, beta=0.0).follow_probability(0) == 0.0


@pytest.mark.parametrize(
    ("field", "value", "allowed"),
    [
        ("rounds", 0, "in [1, 1000]"),
        ("teacher_rounds", 9, "in [0, 6]"),
        ("beta", 1.5, "in [0, 1]"),
        ("lr", 0.0, "> 0"),
        ("batch_size", True, "an integer"),
        ("teacher", "", "a policy spec"),
    ],
)
def test_bad_settings_name_the_field_and_its_range(field, value, allowed):
    with pytest.raises(ValueError, match=rf"DistilConfig\.{field} must be .*{re.escape(allowed)}"):
        DistilConfig(**{field: value})


def test_the_student_learns_the_teachers_choices_and_keeps_to_the_safe_actions(tmp_path):
    d = Distiller(tiny_config(), settings(rounds=2), tmp_path / "run")
    policy_file = d.run(log=lambda line: None)
    rows = read_log(tmp_path / "run")
    assert [int(r["round"]) for r in rows] == [1, 2]
    assert [r["driver"] for r in rows] == ["teacher", "student"]
    assert int(rows[-1]["labels_total"]) == 2 * 8 * 24
    first_agreement = float(rows[0]["agreement"])  # the untrained student, on the teacher's episodes
    assert float(rows[-1]["fit_accuracy"]) > first_agreement + 0.2
    data = d.state["data"]
    assert data["action_mask"].gather(-1, data["label"][:, None]).all()  # every label is a safe action
    loaded = load_policy(policy_file)  # an exported policy: compare and evaluate read it
    assert loaded.config.algorithm == "sac" and loaded.frames == 2 * 8 * 24
    for key, value in d.student.state_dict().items():
        assert torch.equal(loaded.policy.state_dict()[key], value)


def test_a_killed_run_resumes_at_its_last_round_with_the_same_numbers(tmp_path, monkeypatch):
    whole = Distiller(tiny_config(), settings(rounds=3, epochs=5), tmp_path / "whole")
    whole.run(log=lambda line: None)

    part = Distiller(tiny_config(), settings(rounds=3, epochs=5), tmp_path / "part")
    collect = Distiller.collect

    def killed_in_round_2(self, r):
        if r == 1:
            raise KeyboardInterrupt
        return collect(self, r)

    monkeypatch.setattr(Distiller, "collect", killed_in_round_2)
    with pytest.raises(KeyboardInterrupt):
        part.run(log=lambda line: None)
    monkeypatch.setattr(Distiller, "collect", collect)
    assert len(read_log(tmp_path / "part")) == 1  # the finished round is kept
    with pytest.raises(ValueError, match="--resume"):
        Distiller(tiny_config(), settings(rounds=3, epochs=5), tmp_path / "part")
    with pytest.raises(ValueError, match="other settings.*epochs"):
        Distiller(tiny_config(), settings(rounds=3, epochs=6), tmp_path / "part", resume=True)
    resumed = Distiller(tiny_config(), settings(rounds=3, epochs=5), tmp_path / "part", resume=True)
    resumed.run(log=lambda line: None)
    for key, value in whole.student.state_dict().items():
        assert torch.equal(resumed.student.state_dict()[key], value), key
    assert torch.equal(resumed.state["data"]["label"], whole.state["data"]["label"])


def test_a_student_can_start_from_a_policy_of_its_network_and_no_other(tmp_path):
    first = Distiller(tiny_config(), settings(rounds=1, epochs=3), tmp_path / "a")
    first.run(log=lambda line: None)
    second = Distiller(tiny_config(), settings(rounds=1, init=str(tmp_path / "a" / "policy.pt")), tmp_path / "b")
    for key, value in first.student.state_dict().items():
        assert torch.equal(second.student.state_dict()[key], value)
    shipped = Distiller(
        tiny_config(), settings(rounds=1, init="pretrained:sac_entropy_shield_front_back_avg5"), tmp_path / "d"
    )
    assert not torch.equal(shipped.student.state_dict()[key], second.student.state_dict()[key])
    wider = tiny_config(["model.hidden=[64]"])
    with pytest.raises(ValueError, match="DistilConfig.init: .* not a policy of the student's network"):
        Distiller(wider, settings(rounds=1, init=str(tmp_path / "a" / "policy.pt")), tmp_path / "c")


def test_the_student_must_be_sac_and_the_teacher_a_belief_planner(tmp_path):
    dqn = load_train_config("dqn", "dqn_entropy_shield_front_back", TINY)
    with pytest.raises(ValueError, match="discrete SAC"):
        Distiller(dqn, settings(), tmp_path / "x")
    for teacher in ("orbit:r=22", "random", "nonsense:a=1"):
        with pytest.raises(ValueError, match="DistilConfig.teacher"):
            Distiller(tiny_config(), settings(teacher=teacher), tmp_path / "x")
    assert not (tmp_path / "x").exists()  # nothing written


def test_the_command_refuses_bad_flags_before_any_work(tmp_path, capsys):
    for argv, flag in [
        (["--rounds", "0"], "--rounds"),
        (["--beta", "2"], "--beta"),
        (["--teacher-rounds", "9"], "--teacher-rounds"),
        (["--config", "no_such_config"], "--config"),
    ]:
        with pytest.raises(SystemExit) if flag == "--rounds" else _no_raise():
            code = bearingrl_main(["distil", "--name", "x", "--run-dir", str(tmp_path / "runs"), *argv])
            assert code == 2
        assert flag in capsys.readouterr().err
    assert not (tmp_path / "runs" / "x").exists()


class _no_raise:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_the_command_runs_writes_its_files_and_refuses_to_overwrite_without_resume(tmp_path, capsys):
    base = ["distil", "--config", "sac_entropy_shield_front_back", *TINY, "--teacher", "greedy"]
    args = [*base, "--rounds", "1", "--num-envs", "4", "--epochs", "2", "--name", "x", "--run-dir", str(tmp_path)]
    assert bearingrl_main(args) == 0
    out = capsys.readouterr().out
    assert "round 1/1 (teacher drives" in out and f"wrote {tmp_path / 'x' / 'policy.pt'}" in out
    assert {p.name for p in (tmp_path / "x").iterdir()} >= {"policy.pt", "rounds.csv", "distil_state.pt"}
    before = (tmp_path / "x" / "policy.pt").read_bytes()
    assert bearingrl_main(args) == 2  # the folder holds a run: not overwritten
    assert "--resume" in capsys.readouterr().err
    assert bearingrl_main([*args, "--resume"]) == 0  # nothing left to do
    assert "finished all 1 rounds" in capsys.readouterr().out
    assert (tmp_path / "x" / "policy.pt").read_bytes() == before


BASE = ["distil", "--config", "sac_entropy_shield_front_back", *TINY, "--teacher", "greedy", "--rounds", "1"]


@pytest.mark.parametrize("name", ["../escape", "/abs/path", "..", "a/b"])
def test_a_name_that_leaves_the_run_folder_is_refused(tmp_path, capsys, name):
    assert bearingrl_main([*BASE, "--name", name, "--run-dir", str(tmp_path / "runs")]) == 2
    assert "--name" in capsys.readouterr().err
    assert not (tmp_path / "escape").exists() and not (tmp_path / "runs").exists()


def test_a_folder_holding_another_tools_files_is_refused_and_kept(tmp_path, capsys):
    folder = tmp_path / "x"
    folder.mkdir()
    (folder / "policy.pt").write_bytes(b"someone's model")
    assert bearingrl_main([*BASE, "--name", "x", "--run-dir", str(tmp_path)]) == 2
    assert "did not write" in capsys.readouterr().err
    assert (folder / "policy.pt").read_bytes() == b"someone's model"


def test_a_second_distillation_into_a_busy_folder_is_one_line(tmp_path, capsys):
    from bearingrl.files import FolderLock

    (tmp_path / "x").mkdir()
    with FolderLock(tmp_path / "x"):  # another distillation is running there
        assert (
            bearingrl_main([*BASE, "--num-envs", "2", "--epochs", "1", "--name", "x", "--run-dir", str(tmp_path)]) == 2
        )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "x" in err[0] and str(__import__("os").getpid()) in err[0]
    assert not (tmp_path / "x" / "policy.pt").exists()


def test_a_damaged_state_and_a_missing_init_are_one_line_each(tmp_path, capsys):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "distil_state.pt").write_bytes(b"")
    assert bearingrl_main([*BASE, "--name", "x", "--run-dir", str(tmp_path), "--resume"]) == 2
    assert "damaged" in capsys.readouterr().err
    missing = str(tmp_path / "nowhere.pt")
    assert bearingrl_main([*BASE, "--name", "y", "--run-dir", str(tmp_path), "--init", missing]) in (2,)
    assert "DistilConfig.init" in capsys.readouterr().err
