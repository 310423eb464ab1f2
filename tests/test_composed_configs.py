"""Composed configs: ``base:`` lists, where each value came from, and the shipped files as deltas
that resolve byte for byte to the configs they replaced (tests/data holds those)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
import yaml

from bearingrl.cli import main as bearingrl_main
from bearingrl.compose import annotated_yaml
from bearingrl.training.config import (
    CONFIG_DIR,
    config_to_dict,
    load_train_config,
    load_train_config_sources,
    shipped_config_names,
)
from bearingrl.yamlio import load_yaml

DATA = Path(__file__).parent / "data"


def algorithm_of(name: str) -> str:
    path = CONFIG_DIR / f"{name}.yaml"
    while True:
        data = load_yaml(path.read_text())
        if "algorithm" in data:
            return data["algorithm"]
        path = CONFIG_DIR / f"{data['base']}.yaml"


def resolved_text(name: str) -> str:
    return yaml.safe_dump(config_to_dict(load_train_config(algorithm_of(name), name)), sort_keys=False)


@pytest.mark.parametrize("name", shipped_config_names())
def test_every_shipped_config_resolves_byte_for_byte_to_the_full_file_it_replaced(name):
    expected = (DATA / "resolved_configs" / f"{name.replace('/', '__')}.yaml").read_text()
    assert resolved_text(name) == expected


def test_every_shipped_sweep_trial_resolves_to_the_config_it_had():
    from bearingrl.sweep import adapter
    from bearingrl.sweep.runner import trial_overrides
    from bearingrl.sweep.spec import SHIPPED_DIR, load_sweep, with_seeds

    expected = load_yaml((DATA / "resolved_sweeps.yaml").read_text())
    specs = [load_sweep(path.stem) for path in sorted(SHIPPED_DIR.glob("*.yaml"))]
    # the five-seed sweeps are no longer files of their own: --seeds 0-4 --name ...
    for name in ("dqn_entropy_shield_avg5_seeds", "dqn_entropy_shield_sensor_noise_seeds"):
        specs.append(with_seeds(load_sweep(name), [0, 1, 2, 3, 4], f"{name}5"))
    got = {}
    for spec in specs:
        for trial in spec.trials():
            overrides = trial_overrides(spec, trial, Path("runs/sweeps") / spec.name / "trials")
            cfg = adapter.config_dict(adapter.trial_config(spec.algorithm, spec.config, overrides))
            # the hashes were taken before the shield's distance was renamed (safe_distance_m ->
            # distance_m, in place): the same config under the name it had then
            cfg["task"]["shield"] = {
                ("safe_distance_m" if k == "distance_m" else k): v for k, v in cfg["task"]["shield"].items()
            }
            text = yaml.safe_dump(cfg, sort_keys=False).encode()
            got.setdefault(spec.name, {})[trial.name] = hashlib.sha256(text).hexdigest()
    for name, trials in expected.items():  # every sweep (and trial) of before is still there, unchanged
        assert got.get(name) == trials, name


def test_the_shipped_variants_are_deltas_of_a_shipped_base():
    names = shipped_config_names()
    for name in names:
        data = load_yaml((CONFIG_DIR / f"{name}.yaml").read_text())
        if name.startswith("dqn_entropy_shield"):
            assert data["base"] in names
            assert len(yaml.safe_dump(data).splitlines()) < 20, name  # the difference, not a copy


@pytest.mark.parametrize(
    ("sac", "dqn"),
    [
        ("sac", "dqn"),
        ("sac_entropy_shield", "dqn_entropy_shield"),
        ("sac_entropy_shield_sensor_noise", "dqn_entropy_shield_sensor_noise"),
        ("sac_entropy_shield_front_back", "dqn_entropy_shield_front_back"),
    ],
)
def test_a_sac_config_is_its_dqn_twin_but_for_the_learner(sac, dqn):
    """Equal budgets: the same world, task, features, network shapes, frames, buffer and update
    ratio as the DQN it is compared with; only ``algorithm``, ``algo`` and the run name differ."""
    a = config_to_dict(load_train_config("sac", sac))
    b = config_to_dict(load_train_config("dqn", dqn))
    differ = {k for k in a.keys() | b.keys() if a.get(k) != b.get(k)}
    assert differ == {"algorithm", "algo"}, differ


def write(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_a_base_chain_merges_in_order_and_names_each_values_source(tmp_path):
    write(tmp_path / "a.yaml", {"base": "dqn", "seed": 3, "env": {"sigma_deg": 7.0}})
    write(tmp_path / "b.yaml", {"base": ["a"], "seed": 4, "task": {"reward_params": {"l1": 2.0}}})
    cfg, known = load_train_config_sources("dqn", tmp_path / "b.yaml", ["env.horizon=50"])
    assert (cfg.seed, cfg.env.sigma_deg, cfg.env.horizon, cfg.task.reward_params) == (4, 7.0, 50, {"l1": 2.0})
    assert cfg.collector.total_frames == load_train_config("dqn").collector.total_frames  # from dqn
    assert known["seed"] == f"file {tmp_path / 'b.yaml'}"
    assert known["env.sigma_deg"] == f"base {tmp_path / 'a.yaml'}"
    assert known["collector.total_frames"] == "base dqn"
    assert known["env.horizon"] == "command line"
    assert known["task.reward_params.l1"] == f"file {tmp_path / 'b.yaml'}"


def test_check_prints_the_resolved_config_with_each_values_source(tmp_path, capsys):
    delta = write(tmp_path / "d.yaml", {"base": "dqn", "seed": 9})
    assert bearingrl_main(["train", "dqn", "env.horizon=60", "--config", str(delta), "--check"]) == 0
    out = capsys.readouterr().out
    lines = {line.split(":")[0].strip(): line for line in out.splitlines() if "#" in line}
    assert lines["seed"].endswith(f"# file {delta}")
    assert lines["horizon"].endswith("# command line")
    assert lines["total_frames"].endswith("# base dqn")
    assert any(line.endswith("# default") for line in lines.values())
    cfg = load_train_config("dqn", delta, ["env.horizon=60"])
    assert load_yaml(out) == config_to_dict(cfg)  # the annotated text reads back to the resolved config


@pytest.mark.parametrize("name", shipped_config_names())
def test_check_of_every_shipped_config_prints_the_values_it_printed_before(name, capsys):
    assert bearingrl_main(["train", algorithm_of(name), "--config", name, "--check"]) == 0
    expected = load_yaml((DATA / "resolved_configs" / f"{name.replace('/', '__')}.yaml").read_text())
    assert load_yaml(capsys.readouterr().out) == expected


@pytest.mark.parametrize(
    ("data", "named"),
    [
        ({"base": "no_such_config"}, "base 'no_such_config'"),
        ({"base": 5}, "base must be a config name or a list of names"),
        ({"base": "dqn", "env": {"sigma_dg": 5.0}}, "valid keys"),
        ({"base": "dqn", "env": {"sigma_deg": -1.0}}, "sigma_deg"),
    ],
)
def test_a_bad_delta_gets_the_message_a_full_file_gets(tmp_path, data, named):
    with pytest.raises((ValueError, FileNotFoundError), match=named):
        load_train_config("dqn", write(tmp_path / "bad.yaml", data))


def test_bases_that_form_a_cycle_are_named(tmp_path):
    write(tmp_path / "x.yaml", {"base": "y", "seed": 1})
    write(tmp_path / "y.yaml", {"base": "x", "seed": 2})
    with pytest.raises(ValueError, match="cycle"):
        load_train_config("dqn", tmp_path / "x.yaml")


def test_a_base_named_twice_on_every_level_is_read_once_per_file(tmp_path, monkeypatch):
    """30 files, each naming the one below it twice: one read per file (not 2^30), and the
    values as if each base were named once."""
    from bearingrl import compose

    write(tmp_path / "f0.yaml", {"seed": 7})
    for i in range(1, 30):
        write(tmp_path / f"f{i}.yaml", {"base": [f"f{i - 1}", f"f{i - 1}"]})
    reads = []
    original = compose.read_yaml_mapping
    monkeypatch.setattr(compose, "read_yaml_mapping", lambda path: (reads.append(path), original(path))[1])
    layers = compose.file_layers(tmp_path / "f29.yaml")
    assert len(reads) == 30 and len(layers) == 30
    assert compose.resolve(layers)["seed"] == 7


def test_a_chain_of_bases_deeper_than_the_limit_is_one_error(tmp_path):
    from bearingrl.compose import MAX_BASE_DEPTH

    write(tmp_path / "f0.yaml", {"seed": 1})
    for i in range(1, MAX_BASE_DEPTH + 5):
        write(tmp_path / f"f{i}.yaml", {"base": f"f{i - 1}"})
    with pytest.raises(ValueError, match=f"more than {MAX_BASE_DEPTH} files deep"):
        load_train_config("dqn", tmp_path / f"f{MAX_BASE_DEPTH + 4}.yaml")


def test_annotated_yaml_reads_back_for_every_kind_of_value():
    data = {"a": {"b": 3.0e-5, "c": [16, 16], "d": None, "e": "dqn", "f": {}, "g": True}, "h": 1}
    text = annotated_yaml(data, {"a.b": "file x"})
    assert load_yaml(text) == data
    assert yaml.safe_load(text) == data  # YAML 1.1 readers too: 3.0e-05, not 3e-05
    assert "b: 3.0e-05  # file x" in text and "h: 1  # default" in text


def test_train_without_a_config_says_it_is_the_plain_one_and_names_the_recommended_recipe(capsys):
    from bearingrl.cli.train import RECOMMENDED
    from bearingrl.recipe import load_recipe

    assert bearingrl_main(["train", "td3", "--check"]) == 0
    err = capsys.readouterr().err
    learner, config = RECOMMENDED
    assert "plain td3.yaml" in err and f"bearingrl train {learner} --config {config}" in err
    recipe = load_recipe(config)  # the named recipe exists and trains that config with that learner
    assert (recipe.algorithm, recipe.config) == (learner, config)
    assert bearingrl_main(["train", "td3", "--config", "td3", "--check"]) == 0  # asked for by name: no note
    assert "note: no --config" not in capsys.readouterr().err
