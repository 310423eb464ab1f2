"""Training configs: the shipped YAML files load, and bad configs fail before anything is built."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from bearingrl.algorithms import ALGORITHMS
from bearingrl.cli import main as bearingrl_main
from bearingrl.training import factory
from bearingrl.training.config import (
    TrainConfig,
    config_from_saved,
    config_to_dict,
    load_train_config,
    shipped_config_names,
    train_config_from_dict,
)

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "bearingrl" / "configs"
SHIPPED = [
    ("dqn", "dqn.yaml"),
    ("ddpg", "ddpg.yaml"),
    ("td3", "td3.yaml"),
    ("sac", "sac.yaml"),
    ("dqn", "sanity/dqn_cartpole.yaml"),
    ("ddpg", "sanity/ddpg_pendulum.yaml"),
    ("td3", "sanity/td3_pendulum.yaml"),
]


@pytest.mark.parametrize("algo, path", SHIPPED, ids=[p for _, p in SHIPPED])
def test_shipped_configs_load_and_round_trip(algo, path):
    cfg = load_train_config(algo, CONFIGS / path)
    assert cfg.algorithm == algo and cfg.threads == 1
    assert config_from_saved(config_to_dict(cfg)) == cfg


def _shipped_yaml(name: str) -> dict:
    return yaml.safe_load((CONFIGS / f"{name}.yaml").read_text())


@pytest.mark.parametrize("algo", sorted(ALGORITHMS))
def test_without_a_config_the_shipped_settings_apply(algo):
    cfg = load_train_config(algo, None, ["env.n_particles=500"])
    assert cfg == load_train_config(algo, CONFIGS / f"{algo}.yaml", ["env.n_particles=500"])
    shipped = _shipped_yaml(algo)
    assert cfg.task.reward_loc == shipped["task"]["reward_loc"] != 0  # the settings that learn
    assert cfg.model.grid_encoder == shipped["model"]["grid_encoder"]
    assert cfg.env.backend == shipped["env"]["backend"] and cfg.env.n_particles == 500


@pytest.mark.parametrize("algo, space", [("dqn", "discrete"), ("ddpg", "continuous"), ("td3", "continuous")])
def test_on_the_dataclass_defaults_the_action_space_follows_the_algorithm(algo, space):
    cfg = train_config_from_dict(algo, {"env": {"n_particles": 500}})
    assert cfg.env.action_space == space and cfg.env.n_particles == 500
    assert cfg.threads == 1 and cfg.logger.wandb_mode == "offline" and cfg.buffer.prioritized is False


def test_a_config_is_found_by_shipped_name_or_by_path_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert "sanity/dqn_cartpole" in shipped_config_names() and "td3" in shipped_config_names()
    by_path = load_train_config("dqn", CONFIGS / "sanity" / "dqn_cartpole.yaml")
    assert load_train_config("dqn", "sanity/dqn_cartpole") == by_path
    assert load_train_config("dqn", "sanity/dqn_cartpole.yaml") == by_path
    (tmp_path / "mine.yaml").write_text("seed: 7\n")
    assert load_train_config("dqn", "mine.yaml").seed == 7  # a file wins; the rest are dataclass defaults
    with pytest.raises(FileNotFoundError, match=r"'nope' is neither a file nor a shipped config; shipped: \[.*'dqn'"):
        load_train_config("dqn", "nope")


def test_bearingrl_train_check_in_an_empty_folder_prints_the_shipped_settings(tmp_path):
    """What a pip-installed user gets: no repository, no --config, the packaged dqn.yaml."""
    run = subprocess.run(
        [sys.executable, "-m", "bearingrl.cli", "train", "dqn", "--check"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert run.returncode == 0, run.stderr
    printed, shipped = yaml.safe_load(run.stdout), _shipped_yaml("dqn")
    keys = [("task", "reward_loc"), ("task", "reward_scale"), ("model", "grid_encoder"), ("env", "backend")]
    for section, key in keys:
        assert printed[section][key] == shipped[section][key], (section, key)
    assert printed["algo"]["gamma"] == shipped["algo"]["gamma"]
    assert list(tmp_path.iterdir()) == []  # --check writes nothing


@pytest.mark.parametrize(
    "override, message",
    [
        ("bogus=1", r"unknown key\(s\) \['bogus'\] in dqn config; valid keys: \['algorithm', 'seed'"),
        ("algo.epsilon=0.1", r"unknown key\(s\) \['epsilon'\] in dqn config.algo; valid keys: .*'eps_init'"),
        ("env.n_particle=10", r"in dqn config.env; valid keys: .*'n_particles'"),
        (
            "task.features.stack=2",
            r"valid keys: \['mean_cov', 'egocentric', 'frame_stack', 'filter_params', 'particle_set', 'sensor_type', "
            r"'greedy_scores', 'greedy_scores_per_emitter'\]",
        ),
    ],
)
def test_an_unknown_key_fails_with_the_valid_keys(override, message):
    with pytest.raises(ValueError, match=message):
        load_train_config("dqn", CONFIGS / "dqn.yaml", [override])


@pytest.mark.parametrize(
    "override, field",
    [
        ("algo.gamma=1.5", "DQNConfig.gamma"),
        ("buffer.batch_size=0", "BufferConfig.batch_size"),
        ("update.utd_ratio=-1", "UpdateConfig.utd_ratio"),
        ("env.n_particles=0", "EnvConfig.n_particles"),
        ("model.grid_encoder=transformer", "ModelConfig.grid_encoder"),
        ("task.reward_scale=0", "TaskConfig.reward_scale"),
        ("task.reward_loc=.inf", "TaskConfig.reward_loc"),
        ("task.features.frame_stack=0", "FeaturesConfig.frame_stack"),
        ("logger.wandb_mode=cloud", "LoggerConfig.wandb_mode"),
        ("buffer.batch_size=200000", "BufferConfig.batch_size"),
        ("env.action_space=continuous", "env.action_space"),
        ("collector.frames_per_batch=1000", "CollectorConfig.frames_per_batch must be a multiple of task.num_envs=16"),
    ],
)
def test_an_invalid_value_names_the_field(override, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        load_train_config("dqn", CONFIGS / "dqn.yaml", [override])


def test_no_grid_encoder_without_belief_features_is_refused():
    with pytest.raises(ValueError, match=r"model\.grid_encoder='none' .* needs task\.features\.mean_cov=true"):
        load_train_config("dqn", CONFIGS / "dqn.yaml", ["model.grid_encoder=none", "task.features.mean_cov=false"])


def test_a_config_for_another_algorithm_is_refused():
    with pytest.raises(ValueError, match="for algorithm 'td3', not 'ddpg'"):
        load_train_config("ddpg", CONFIGS / "td3.yaml")


def test_an_invalid_config_fails_before_any_training_starts(tmp_path, monkeypatch, capsys):
    def no_training(*args, **kwargs):
        raise AssertionError("the trainer must not be built for an invalid config")

    monkeypatch.setattr("bearingrl.training.trainer.OffPolicyTrainer.__init__", no_training)
    code = bearingrl_main(
        ["train", "td3", "--config", str(CONFIGS / "td3.yaml"), "algo.policy_delay=0", f"run_dir={tmp_path}"]
    )
    assert code == 2
    assert "TD3Config.policy_delay must be an integer >= 1, got 0" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # no run directory, no logs


def test_prioritized_replay_without_the_compiled_extension_explains_itself(monkeypatch):
    monkeypatch.setattr("bearingrl._compat.has_prioritized_replay", lambda: False)
    cfg = load_train_config("dqn", None, ["buffer.prioritized=true"])
    with pytest.raises(RuntimeError, match="compiled extension"):
        factory.make_replay_buffer(cfg)


@pytest.mark.parametrize("algo", sorted(ALGORITHMS))
def test_the_algo_section_and_the_action_space_come_from_the_registered_algorithm(algo):
    learner = ALGORITHMS[algo]
    cfg = load_train_config(algo, None, ["algo.gamma=0.9"])
    assert type(cfg.algo) is learner.config_class and cfg.algo.gamma == 0.9
    assert cfg.env.action_space == learner.action_space
    built = TrainConfig(algorithm=algo)
    assert type(built.algo) is learner.config_class and built.algo == learner.config_class()


def test_the_cli_names_every_registered_learner():
    from bearingrl.cli.train import ALGORITHMS as CLI_NAMES

    assert sorted(CLI_NAMES) == sorted(ALGORITHMS)


def test_an_unregistered_algorithm_or_a_mismatched_algo_section_is_refused():
    with pytest.raises(
        ValueError, match=r"unknown algorithm 'ppo'; choose one of \['csac', 'ddpg', 'dqn', 'sac', 'td3'\]"
    ):
        load_train_config("ppo")
    with pytest.raises(
        ValueError, match=r"TrainConfig\.algorithm must be one of \['csac', 'ddpg', 'dqn', 'sac', 'td3'\]"
    ):
        TrainConfig(algorithm="ppo")
    with pytest.raises(ValueError, match=r"TrainConfig\.algo must be a DQNConfig"):
        TrainConfig(algorithm="dqn", algo=ALGORITHMS["td3"].config_class())
    with pytest.raises(ValueError, match=r"dqn config\.algo must be a mapping, got 3"):
        load_train_config("dqn", None, ["algo=3"])


def test_every_shipped_config_is_package_data():
    """A pip-installed copy has every config ``shipped_config_names`` lists (pyproject's globs)."""
    import tomllib
    from pathlib import PurePosixPath

    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    patterns = setuptools["package-data"]["bearingrl"]
    for name in shipped_config_names():
        rel = PurePosixPath(f"configs/{name}.yaml")
        assert any(rel.match(p) and len(rel.parts) == len(PurePosixPath(p).parts) for p in patterns), rel
