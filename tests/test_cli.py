"""The ``bearingrl`` command line: every sub-command and benchmark has a working ``--help``,
help is quick (no torch import), shared options parse one way, experiment scripts run."""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from bearingrl import cli
from bearingrl.cli.bench import BENCHMARKS
from bearingrl.cli.common import positive_ints

ROOT = Path(__file__).resolve().parents[1]


def _help(argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as exit_info:
        cli.main([*argv, "--help"])
    assert exit_info.value.code == 0
    return capsys.readouterr().out


@pytest.mark.parametrize("command", sorted(cli.COMMANDS))
def test_every_command_has_help(command, capsys):
    out = _help([command], capsys)
    assert out.startswith("usage: bearingrl " + command)
    assert "``" not in out  # docstring markup is stripped for display


@pytest.mark.parametrize("benchmark", sorted(BENCHMARKS))
def test_every_benchmark_has_help(benchmark, capsys):
    out = _help(["bench", benchmark], capsys)
    assert out.startswith("usage: bearingrl bench " + benchmark)
    assert BENCHMARKS[benchmark][1] in " ".join(out.split())


@pytest.mark.parametrize("benchmark", sorted(BENCHMARKS))
def test_every_benchmark_option_shows_its_default(benchmark):
    parser = argparse.ArgumentParser()
    importlib.import_module(BENCHMARKS[benchmark][0]).add_arguments(parser)
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction | argparse._StoreTrueAction):
            continue
        assert "(default" in action.help, f"bench {benchmark} {action.option_strings}: {action.help!r}"


@pytest.mark.parametrize("benchmark", sorted(BENCHMARKS))
def test_every_benchmark_runs_through_the_cli_only(benchmark, capsys):
    """``bearingrl bench NAME`` is the one way to run a benchmark: no module keeps a parser of its own."""
    module = importlib.import_module(BENCHMARKS[benchmark][0])
    assert callable(module.run) and callable(module.add_arguments) and not hasattr(module, "main")
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["bench", benchmark, "--help"])
    assert exit_info.value.code == 0 and benchmark in capsys.readouterr().out


def test_top_level_without_a_command_prints_help_and_fails(capsys):
    assert cli.main([]) == 2
    out = capsys.readouterr().out
    assert all(name in out for name in cli.COMMANDS) and "``" not in out


def test_version(capsys):
    from bearingrl import __version__

    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == __version__


@pytest.mark.parametrize("argv", [["--help"], ["bench", "--help"], ["evaluate", "--help"]])
def test_help_imports_no_torch(argv):
    """Sub-command modules (and torch behind them) load only when their command is parsed.
    (``compare --help`` is left out on purpose: it lists the planners' parameters, read from
    their constructors.)"""
    code = (
        "import sys\nfrom bearingrl.cli import main\n"
        f"try:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
        "print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip().splitlines()[-1] == "False"


def test_positive_ints_parses_batches_and_rejects_the_rest():
    assert positive_ints("1, 64") == [1, 64]
    assert positive_ints("") == []
    for bad in ("x", "1,0", "-4"):
        with pytest.raises(argparse.ArgumentTypeError, match="positive integers"):
            positive_ints(bad)


@pytest.mark.parametrize("command", ["compare", "evaluate"])
def test_bad_latency_batches_are_a_usage_error_naming_the_option(command, capsys):
    argv = [command, "--latency-batches", "1,x"] + (["--policy", "random"] if command == "evaluate" else [])
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    assert exit_info.value.code == 2
    assert "argument --latency-batches: expected comma-separated positive integers" in capsys.readouterr().err


def test_the_same_set_option_in_every_command_that_has_one():
    """``--set`` is declared once: the same destination and help wherever it appears."""
    helps = set()
    for name in ("compare", "evaluate", "render"):
        parser = argparse.ArgumentParser()
        importlib.import_module(cli.COMMANDS[name][0]).add_arguments(parser)
        (action,) = [a for a in parser._actions if "--set" in a.option_strings]
        assert action.dest == "env_overrides" and action.default == []
        helps.add(action.help)
    assert len(helps) == 1


@pytest.mark.parametrize("algorithm", ["dqn", "ddpg", "td3", "sac"])
def test_experiment_scripts_run_their_shipped_recipe(algorithm, capsys, tmp_path):
    """Each ``experiments/<algorithm>.py`` is ``bearingrl recipe`` for its algorithm's recipes:
    ``--dry-run`` prints the recipe's training, validation and test commands and trains nothing."""
    from bearingrl.recipe import load_recipe

    path = ROOT / "experiments" / f"{algorithm}.py"
    spec = importlib.util.spec_from_file_location(f"experiment_{algorithm}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    for name in module.RECIPES:
        recipe = load_recipe(name)
        assert module.main(["--recipe", name, "--dry-run", "--out", str(tmp_path / name)]) == 0
        out = capsys.readouterr().out
        trains = [line for line in out.splitlines() if line.startswith("train seed")]
        assert len(trains) == len(recipe.seeds)
        assert all(f"bearingrl train {recipe.algorithm} --config {recipe.config}" in line for line in trains)
        assert f"--eval-set {recipe.validation}" in out and f"--eval-set {recipe.test}" in out
        assert not (tmp_path / name / "seeds").exists()
    assert module.main(["--recipe", "no_such_recipe"]) == 2


def test_sanity_benchmark_reads_the_shipped_configs_of_its_tasks():
    from bearingrl.bench.sanity import CONFIG_DIR, TASKS
    from bearingrl.training.config import load_train_config

    for algorithm, (filename, env_name, *_) in TASKS.items():
        cfg = load_train_config(algorithm, CONFIG_DIR / filename)
        assert cfg.algorithm == algorithm and cfg.task.name == env_name


def test_train_ends_with_where_the_run_is_and_next_commands_that_parse():
    from bearingrl.cli import build_parser
    from bearingrl.cli.train import next_steps

    text = next_steps("runs/dqn_x", "dqn")
    commands = [line.split("#")[0].split()[1:] for line in text.splitlines()[1:]]
    assert "runs/dqn_x" in text.splitlines()[0]
    assert [c[0] for c in commands] == ["export", "compare", "evaluate", "train"]  # compare reads the export
    for argv in commands:
        argv = [a.replace("=N", "=1000") for a in argv]
        assert build_parser().parse_args(argv).command == argv[0]
    assert [line.split()[1] for line in next_steps("runs/x", "dqn", radiolocation=False).splitlines()[1:]] == ["train"]


def test_the_training_bar_keeps_torchrl_info_lines_out_while_it_is_open():
    import logging

    from bearingrl.training.loggers import ProgressBar

    torchrl_logger = logging.getLogger("torchrl")
    before = torchrl_logger.level
    torchrl_logger.setLevel(logging.INFO)
    try:
        bar = ProgressBar(True, total=10, initial=0, desc="test")
        assert not torchrl_logger.isEnabledFor(logging.INFO) and torchrl_logger.isEnabledFor(logging.WARNING)
        bar.close()
        assert torchrl_logger.level == logging.INFO
        ProgressBar(False, total=10, initial=0, desc="off").close()
        assert torchrl_logger.isEnabledFor(logging.INFO)
    finally:
        torchrl_logger.setLevel(before)


def test_the_training_bar_reports_tracking_errors_and_one_throughput(capsys):
    from bearingrl.training.loggers import ProgressBar

    bar = ProgressBar(True, total=100, initial=0, desc="run")
    metrics = {"time/fps": 812.0, "train/episode_return_raw": 270.1, "train/episode_tracking_error_m": 4.321}
    bar.update(10, metrics, {"eval/return_raw": 268.0, "eval/tracking_error_burn_in_m": 3.456})
    text = str(bar.bar)
    bar.close()
    assert "train error=4.32 m" in text and "eval error=3.46 m" in text
    assert "fps=" not in text and "return" not in text  # the bar's own rate is the throughput
    gym = ProgressBar(True, total=100, initial=0, desc="gym")
    gym.update(10, {"time/fps": 5.0, "train/episode_return": -120.0}, {"eval/return": -150.0})
    text = str(gym.bar)
    gym.close()
    assert "return=-120.0" in text and "eval return=-150.0" in text


def test_trains_closing_compare_names_the_validation_set_of_the_runs_world():
    from bearingrl.cli.train import next_steps
    from bearingrl.config import EnvConfig
    from bearingrl.evaluation.suite import validation_set_of
    from bearingrl.training.config import load_train_config

    assert validation_set_of(load_train_config("sac", "sac_entropy_shield_two_targets").env) == "v2val_two_targets"
    assert validation_set_of(load_train_config("csac", "csac_entropy_shield_project").env) == "v2val_default"
    assert validation_set_of(load_train_config("sac", "sac_entropy_shield_front_back").env) == "v2val_front_back"
    assert validation_set_of(EnvConfig(backend="fused", sigma_deg=7.0)) is None
    assert "--eval-set v2val_two_targets " in next_steps("runs/x", "sac", eval_set="v2val_two_targets")
    assert "--eval-set SET " in next_steps("runs/x", "sac", eval_set=None)


def test_trains_closing_export_asks_only_for_the_checkpoints_the_run_has():
    from bearingrl.cli.train import next_steps

    assert "--average 2" in next_steps("runs/x", "dqn", checkpoints=2) and "policy_avg2.pt" in next_steps(
        "runs/x", "dqn", checkpoints=2
    )
    assert "--average 5" in next_steps("runs/x", "dqn", checkpoints=9)
