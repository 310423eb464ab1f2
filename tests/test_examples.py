"""Every script in examples/ runs, in a tiny setting, from a folder away from the source tree,
and prints what its docstring says it prints. Each one's ``main(argv)`` runs in the test's
process (an interpreter of its own would import torch again: seconds each); the one that starts
worker processes (``parallel_env.py``) runs as a script."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TINY = {
    "torchrl_dqn.py": (["--frames", "2048", "--episodes", "4"], ["this DQN: tracking error", "greedy: tracking error"]),
    "own_policy.py": (["--episodes", "4"], ["circle the mean: tracking error", "greedy: tracking", "random: tracking"]),
    "antenna_pattern.py": (
        ["--episodes", "2", "--horizon", "8", "--particles", "100"],
        ["narrow_beam.csv: 72 rows, peak 9.0 dBi", "my antenna, greedy: tracking error", "endfire2, random"],
    ),
    "sb3.py dqn": (["--algo", "dqn", "--frames", "2000", "--episodes", "4"], ["SB3 DQN: tracking error"]),
    "sb3.py ppo": (
        ["--algo", "ppo", "--frames", "4096", "--episodes", "4"],
        ["SB3 PPO: tracking error", "greedy: tracking error", "random:", "SB3 PPO - greedy, paired"],
    ),
    "continuous_sac.py": (
        ["--frames", "2048", "--episodes", "4"],
        [
            "continuous SAC: tracking error",
            "shield replaced",
            "greedy: tracking error",
            "continuous SAC - greedy, paired",
        ],
    ),
}


OWN_TEST = {"parallel_env.py"}  # run by a test of its own below


def test_every_example_is_run_here():
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == sorted({run.split()[0] for run in TINY} | OWN_TEST)


@pytest.mark.parametrize("script", sorted(TINY))
def test_the_example_runs_in_a_tiny_setting(script, tmp_path, monkeypatch, capsys):
    import importlib.util

    args, expected = TINY[script]
    path = EXAMPLES / script.split()[0]
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("WANDB_MODE", "disabled")
    spec = importlib.util.spec_from_file_location(f"example_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main(list(args)) in (0, None)
    out = capsys.readouterr().out
    for line in expected:
        assert line in out, out


def test_the_serial_and_the_parallel_env_give_the_same_numbers(tmp_path):
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / "parallel_env.py"), "--workers", "2", "--envs", "2", "--steps", "5"],
        cwd=tmp_path,
        env=dict(os.environ, OMP_NUM_THREADS="1"),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    for name in ("SerialEnv", "ParallelEnv"):
        assert f"{name}: batch [2, 2], belief_features [11]" in done.stdout, done.stdout
    errors = [line.split("last step ")[1].split(" m")[0] for line in done.stdout.splitlines() if "last step" in line]
    assert len(errors) == 2 and errors[0] == errors[1]  # the same seeds and planner: the same episodes
