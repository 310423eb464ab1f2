"""Bad input (issue 2): invalid config fields and malformed actions raise ``ValueError``
with a message naming the problem; fuzzed configs never raise anything else and never put
a NaN into the belief."""

import math

import pytest
import torch
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from tensordict import TensorDict

from bearingrl import EnvConfig, RadiolocationEnv
from bearingrl.config import from_dict, load_config, parse_overrides

NAN, INF = math.nan, math.inf

INVALID_FIELDS = [
    ("domain_size_m", [0.0, -5.0, NAN, INF, "200", True, None]),
    ("dt_s", [0.0, -1.0, NAN, 1000.0]),
    ("horizon", [0, -3, 1.5, True, "100"]),
    ("seeker_speed_mps", [0.0, -1.0, INF]),
    ("max_turn_deg", [0.0, -10.0, 181.0, NAN]),
    ("target_speed_mps", [-1.0, NAN]),
    ("seeker_start", [[1.0, 2.0], [100.0, 100.0, NAN], [-1.0, 100.0, 0.0], [100.0, 201.0, 0.0], "centre", 3.0]),
    ("target_start", [[1.0, 2.0, 3.0], [250.0, 100.0, 0.0, 0.0], [100.0, 100.0, INF, 0.0]]),
    ("n_emitters", [0, 5, -1, 1.5, True, "2", None]),
    ("sensor", ["sonar", "", 1, None]),
    ("sensor_params", [{"noise_db": 3.0}, [1.0], "x"]),  # the bearing sensor takes none
    ("sigma_deg", [0.0, -5.0, 91.0, NAN]),
    ("filter_sigma_deg", [0.0, -1.0, 100.0]),
    ("p_correct", [0.5, 1.0, 0.2, 1.5, NAN]),
    ("filter_p_correct", [0.5, 1.0, -0.1, NAN, "0.9"]),
    ("n_particles", [0, -1, 2.5, True, 10**9]),
    ("target_speed_max_mps", [1.0, -1.0, NAN]),  # 1.0 < target_speed_mps = 1.7
    ("pos_noise_m", [-0.1, NAN, 1e9]),
    ("vel_noise_mps", [-0.1, INF]),
    ("ess_fraction", [0.0, -0.5, 1.5, NAN]),
    ("inject_fraction", [-0.1, 1.0, NAN]),
    ("bins", [1, 0, 1001, 2.0]),
    ("obs_bins", [1, 0, 51, 257]),  # 51 > bins = 50
    ("safe_distance_m", [0.0, -1.0, 200.0, 500.0, NAN]),
    ("lambda_entropy", [NAN, INF, "1"]),
    ("lambda_tracking", [NAN, None]),
    ("lambda_collision", [-INF]),
    ("action_space", ["box", "", None]),
    ("n_headings", [0, -1, 2.5, 3601]),
    ("backend", ["numba", ""]),
    ("randomize", [{"sigma": [1.0, 2.0]}, {"sigma_deg": [5.0, 1.0]}, {"sigma_deg": [NAN, 1.0]}, [1.0, 2.0], "x", {}]),
]


@pytest.mark.parametrize(
    ("field", "value"),
    [(f, v) for f, values in INVALID_FIELDS for v in values],
    ids=[f"{f}={v!r}" for f, values in INVALID_FIELDS for v in values],
)
def test_every_invalid_config_field_raises_value_error_naming_the_field(field, value):
    with pytest.raises(ValueError, match=rf"\b{field}\b"):
        EnvConfig(**{field: value})


def test_every_config_field_has_at_least_one_invalid_value_tested():
    import dataclasses

    tested = {f for f, _ in INVALID_FIELDS}
    assert {f.name for f in dataclasses.fields(EnvConfig)} == tested


def test_error_message_states_the_allowed_range():
    with pytest.raises(ValueError, match=r"n_particles must be an integer in \[1, "):
        EnvConfig(n_particles=0)
    with pytest.raises(ValueError, match=r"safe_distance_m must be in \(0, domain_size_m=100"):
        EnvConfig(domain_size_m=100.0, safe_distance_m=150.0)


def test_unknown_config_keys_raise_value_error_listing_the_valid_keys():
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['sigma'\].*sigma_deg"):
        from_dict(EnvConfig, {"sigma": 3.0})
    with pytest.raises(ValueError, match="n_partcles"):
        load_config(EnvConfig, None, ["n_partcles=10"])
    with pytest.raises(ValueError, match="key.sub=value"):
        parse_overrides(["no_equals_sign"])


def test_yaml_overrides_are_validated_too(tmp_path):
    path = tmp_path / "env.yaml"
    path.write_text("sigma_deg: 3\nn_particles: 100\n")
    cfg = load_config(EnvConfig, path, ["horizon=20"])
    assert (cfg.sigma_deg, cfg.n_particles, cfg.horizon) == (3.0, 100, 20)
    with pytest.raises(ValueError, match="sigma_deg"):
        load_config(EnvConfig, path, ["sigma_deg=-1"])


def test_env_rejects_bad_constructor_arguments():
    with pytest.raises(TypeError, match="EnvConfig"):
        RadiolocationEnv(config={"n_particles": 10})
    with pytest.raises(ValueError, match="batch_size"):
        RadiolocationEnv(EnvConfig(n_particles=10), batch_size=[2, 3])
    with pytest.raises(ValueError, match="batch_size"):
        RadiolocationEnv(EnvConfig(n_particles=10), batch_size=[0])


def test_config_mutated_into_an_invalid_state_is_caught_when_the_env_is_built():
    cfg = EnvConfig(n_particles=10)
    cfg.sigma_deg = -1.0
    with pytest.raises(ValueError, match="sigma_deg"):
        RadiolocationEnv(cfg)


# ----------------------------------------------------------------------------- actions


def _env(action_space: str, batch=(3,)) -> RadiolocationEnv:
    env = RadiolocationEnv(EnvConfig(n_particles=32, action_space=action_space), batch_size=batch, seed=0)
    env.reset()
    return env


def _step(env, action):
    return env.step(TensorDict({"action": action}, batch_size=env.batch_size))


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (torch.zeros(3, 2, dtype=torch.int64), "shape"),
        (torch.zeros(3), "integer"),  # float dtype
        (torch.full((3,), NAN), "integer"),  # NaN can only come as a float
        (torch.zeros(3, dtype=torch.bool), "integer"),
        (torch.tensor([0, 25, 1]), r"\[0, 24\]"),
        (torch.tensor([-1, 0, 1]), r"\[0, 24\]"),
    ],
    ids=["shape_B_2", "float", "nan", "bool", "too_big", "negative"],
)
def test_malformed_discrete_actions_raise_value_error(action, message):
    env = _env("discrete")
    with pytest.raises(ValueError, match=message):
        _step(env, action)


def test_discrete_action_with_a_trailing_singleton_dim_is_accepted():
    env = _env("discrete")
    out = _step(env, torch.tensor([[0], [24], [3]]))
    assert out["next", "reward"].shape == (3, 1)


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (torch.zeros(3), "shape"),
        (torch.zeros(3, 3), "shape"),
        (torch.zeros(3, 2, 1), "shape"),
        (torch.tensor([[0.0, NAN], [0.0, 0.0], [1.0, 0.0]]), "finite"),
        (torch.tensor([[0.0, 0.0], [INF, 0.0], [1.0, 0.0]]), "finite"),
    ],
    ids=["shape_B", "shape_B_3", "shape_B_2_1", "nan", "inf"],
)
def test_malformed_continuous_actions_raise_value_error(action, message):
    env = _env("continuous")
    with pytest.raises(ValueError, match=message):
        _step(env, action)


@pytest.mark.parametrize("action_space", ["discrete", "continuous"])
@pytest.mark.parametrize("leading", [(), (4,), (2,)])
def test_actions_with_the_wrong_batch_dims_are_rejected(action_space, leading):
    """A tensordict whose batch size is not the env's is refused by TorchRL itself
    (RuntimeError "Expected a tensordict with shape==env.batch_size"), before the env's own
    checks; either way the step does not happen."""
    env = _env(action_space)
    trailing = (2,) if action_space == "continuous" else ()
    action = torch.zeros((*leading, *trailing), dtype=torch.int64 if action_space == "discrete" else torch.float32)
    before = env.sim_state.particles.clone()
    with pytest.raises((RuntimeError, ValueError), match="shape|batch"):
        env.step(TensorDict({"action": action}, batch_size=leading))
    assert torch.equal(env.sim_state.particles, before)


def test_unbatched_env_rejects_batched_actions():
    env = _env("discrete", batch=())
    with pytest.raises(ValueError, match="shape"):
        _step(env, torch.zeros(2, dtype=torch.int64))
    out = _step(env, torch.tensor(3))
    assert out["next", "reward"].shape == (1,)


def test_continuous_actions_beyond_the_unit_disc_are_scaled_not_rejected():
    env = _env("continuous")
    velocity = env.action_to_velocity(torch.tensor([[3.0, 4.0], [1.0, 1.0], [-0.6, 0.0]]))
    torch.testing.assert_close(velocity.norm(dim=-1), torch.tensor([5.0, 5.0, 3.0]))


def test_a_failed_step_leaves_the_env_usable():
    env = _env("discrete")
    before = env.sim_state.particles.clone()
    with pytest.raises(ValueError):
        _step(env, torch.tensor([0, 99, 0]))
    assert torch.equal(env.sim_state.particles, before)
    _step(env, torch.tensor([0, 1, 2]))


# ----------------------------------------------------------------------------- fuzzing

_wild = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-10, 10),
    st.sampled_from([0.0, -1.0, NAN, INF, -INF, 1e12, 1e-12, 0.5]),
    st.text(max_size=3),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=5),
)


_start = st.lists(st.floats(-50, 300), min_size=3, max_size=4)
VALID_ISH = {  # mostly valid values; interplay (e.g. safe_distance_m vs domain_size_m) can still be invalid
    "domain_size_m": st.floats(1.0, 1e6),
    "dt_s": st.floats(1e-3, 100.0),
    "horizon": st.integers(1, 1000),
    "seeker_speed_mps": st.floats(0.01, 1e4),
    "max_turn_deg": st.one_of(st.none(), st.floats(0.1, 180.0)),
    "target_speed_mps": st.floats(0.0, 1e4),
    "seeker_start": st.one_of(st.none(), _start),
    "target_start": st.one_of(st.none(), _start),
    "sensor": st.sampled_from(["bearing", "front_back"]),
    "sigma_deg": st.floats(0.01, 90.0),
    "filter_sigma_deg": st.one_of(st.none(), st.floats(0.01, 90.0)),
    "p_correct": st.floats(0.5, 1.0, exclude_min=True, exclude_max=True),
    "filter_p_correct": st.one_of(st.none(), st.floats(0.5, 1.0, exclude_min=True, exclude_max=True)),
    "n_particles": st.integers(1, 300),
    "target_speed_max_mps": st.one_of(st.none(), st.floats(0.0, 1e4)),
    "pos_noise_m": st.floats(0.0, 100.0),
    "vel_noise_mps": st.floats(0.0, 100.0),
    "ess_fraction": st.one_of(st.none(), st.floats(0.01, 1.0)),
    "inject_fraction": st.floats(0.0, 0.99),
    "bins": st.integers(2, 200),
    "obs_bins": st.integers(2, 64),
    "safe_distance_m": st.floats(0.01, 500.0),
    "lambda_entropy": st.floats(-10, 10),
    "lambda_tracking": st.floats(-10, 10),
    "lambda_collision": st.floats(-10, 10),
    "action_space": st.sampled_from(["discrete", "continuous"]),
    "n_headings": st.integers(1, 64),
    "backend": st.just("eager"),
    "randomize": st.one_of(
        st.none(), st.just({"sigma_deg": [2.0, 20.0], "target_speed_mps": [0.5, 3.0], "filter_sigma_ratio": [0.5, 2.0]})
    ),
}
FIELDS = sorted(VALID_ISH)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(
    kwargs=st.fixed_dictionaries({}, optional=VALID_ISH),
    corrupt=st.dictionaries(st.sampled_from(FIELDS), _wild, max_size=2),
    seed=st.integers(0, 2**31 - 1),
)
def test_fuzzed_configs_raise_only_value_error_and_never_put_nan_in_the_belief(kwargs, corrupt, seed):
    """Plausible configs with up to two fields replaced by wild values: constructing either
    succeeds or raises ValueError; a config that is accepted runs three steps (B = 2) with
    finite, normalised beliefs, particles inside the domain and every reward term in [0, 1]."""
    try:
        cfg = EnvConfig(**{**kwargs, **corrupt})
    except ValueError:
        event("rejected")
        return
    event("accepted")
    env = RadiolocationEnv(cfg, batch_size=[2], seed=seed, emit_state=True)
    gen = torch.Generator().manual_seed(seed)
    td = env.reset()
    for _ in range(3):
        if cfg.action_space == "discrete":
            action = torch.randint(0, cfg.n_actions, (2,), generator=gen)
        else:
            action = torch.rand(2, 2, generator=gen) * 4 - 2
        td = env.step(td.set("action", action))["next"]
        for key in ("belief", "seeker", "reward", ("state", "particles"), ("state", "weights")):
            assert bool(torch.isfinite(td[key]).all()), key
        # loose bound: float32 rounding of the bin masses; the exact spec bound has its own test
        assert bool(((td["belief"] >= 0) & (td["belief"] <= 1 + 1e-3)).all())
        torch.testing.assert_close(td["belief"].sum((-1, -2)), torch.ones(2), atol=1e-3, rtol=0)
        for k in ("entropy", "tracking", "collision"):
            term = td["reward_terms", k]
            assert bool(((term >= 0) & (term <= 1)).all()), k
        p = td["state", "particles"]
        assert bool(((p[..., :2] >= 0) & (p[..., :2] <= cfg.domain_size_m)).all())


@settings(max_examples=40, deadline=None, derandomize=True)
@given(data=st.dictionaries(st.sampled_from(FIELDS + ["bogus", "sigma"]), _wild, max_size=4))
def test_from_dict_with_wild_values_raises_only_value_error(data):
    try:
        from_dict(EnvConfig, data)
    except ValueError:
        pass
