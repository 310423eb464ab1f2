"""Numbers in every spelling are numbers: YAML 1.2 floats in configs, overrides, sweeps and specs."""

from __future__ import annotations

import pytest
import yaml

from bearingrl.config import parse_overrides
from bearingrl.evaluation.policy_spec import parse_policy_spec
from bearingrl.training.config import train_config_from_dict
from bearingrl.yamlio import load_yaml


@pytest.mark.parametrize(
    "text, value",
    [("3e-5", 3e-5), ("-2.5E-05", -2.5e-5), ("1e+3", 1000.0), ("2e10", 2e10), ("3.0e-5", 3e-5), (".5", 0.5)],
)
def test_exponent_floats_without_a_dot_are_floats(text, value):
    assert load_yaml(text) == value and isinstance(load_yaml(text), float)


def test_other_scalars_keep_their_yaml_meaning():
    assert load_yaml("12") == 12 and load_yaml("e5") == "e5" and load_yaml("3e") == "3e"
    assert load_yaml("true") is True and load_yaml("1.2.3") == "1.2.3"


def test_a_small_learning_rate_override_is_a_number():
    overrides = parse_overrides(["algo.lr=3e-5", "algo.tau=5e-3"])
    assert overrides == {"algo": {"lr": 3e-5, "tau": 5e-3}}
    cfg = train_config_from_dict("dqn", overrides)
    assert cfg.algo.lr == 3e-5


def test_a_value_written_by_safe_dump_reads_back_as_the_same_number():
    for value in (3e-5, 1e-7, 2.5e-12, 1e20):
        assert load_yaml(yaml.safe_dump({"v": value}))["v"] == value


def test_planner_spec_parameters_read_exponents():
    assert parse_policy_spec("greedy:lambdas=[1e0,1e-1,1e0]").params["lambdas"] == [1.0, 0.1, 1.0]
