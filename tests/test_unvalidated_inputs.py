"""Inputs no check vetted: the simulator stays in bounds and finite.

A non-finite continuous action under ``validate_actions=False`` is the null action on every
backend (the fused kernel used to read out of bounds and crash the process); continuous actions
of any finite magnitude are normalised without overflow; every ``EnvConfig`` float field at
either end of its allowed range keeps observations and rewards finite in float32."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
import textwrap

import pytest
import torch

from bearingrl import EnvConfig, RadiolocationEnv
from bearingrl.config import LAMBDA_MAX
from bearingrl.training.config import TaskConfig

# --------------------------------------------------------------------------- non-finite actions

# Run in a child process: before the fix the fused kernel crashed the interpreter (SIGSEGV),
# which would take the whole test session down instead of failing one test.
_NON_FINITE_SCRIPT = textwrap.dedent(
    """
    import math, torch
    from bearingrl import EnvConfig, RadiolocationEnv
    from bearingrl.kernels.step import FusedStep
    from bearingrl.sim import make_simulator

    nan, inf = math.nan, math.inf
    bad = torch.tensor([[nan, nan], [inf, inf], [-inf, 0.5], [0.3, nan], [0.6, -0.8]])
    null = torch.tensor([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.6, -0.8]])
    for backend in ("eager", "fused"):
        cfg = EnvConfig(backend=backend, action_space="continuous", n_particles=64)
        a = RadiolocationEnv(cfg, batch_size=[5], seed=3, validate_actions=False)
        b = RadiolocationEnv(cfg, batch_size=[5], seed=3)
        ta, tb = a.reset(), b.reset()
        for _ in range(3):
            ta = a.step(ta.set("action", bad))["next"]
            tb = b.step(tb.set("action", null))["next"]
            for key in ("belief", "seeker", "reward"):
                assert torch.isfinite(ta[key]).all(), (backend, key)
                assert torch.equal(ta[key], tb[key]), (backend, key)
        print("null-action", backend)

    # The kernel itself, fed a NaN state: NaN numbers are allowed, an out-of-bounds access is not.
    cfg = EnvConfig(n_particles=64)
    sim = make_simulator(cfg)
    state = sim.initial_state(3, torch.Generator().manual_seed(0), "cpu")
    state.particles[:, 1] = nan
    state.particles[0, 2, :5] = inf
    step = FusedStep(sim.params, sim.sensor)
    new, z, summary = step(state, torch.full((3, 2), nan), torch.Generator().manual_seed(1))
    assert new.particles.shape == state.particles.shape
    assert torch.isfinite(new.seeker).all()
    print("nan-state survived")
    """
)


def test_non_finite_continuous_actions_are_the_null_action_on_every_backend_without_validation():
    proc = subprocess.run([sys.executable, "-c", _NON_FINITE_SCRIPT], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr[-3000:]}"
    for line in ("null-action eager", "null-action fused", "nan-state survived"):
        assert line in proc.stdout


def test_validated_env_still_rejects_non_finite_continuous_actions():
    env = RadiolocationEnv(EnvConfig(action_space="continuous", n_particles=16), batch_size=[2])
    td = env.reset()
    with pytest.raises(ValueError, match="finite"):
        env.step(td.set("action", torch.tensor([[math.nan, 0.0], [0.0, 0.0]])))


# --------------------------------------------------------------------------- huge actions


def _continuous_env(batch: int, speed: float = 5.0) -> RadiolocationEnv:
    cfg = EnvConfig(action_space="continuous", n_particles=16, seeker_speed_mps=speed)
    return RadiolocationEnv(cfg, batch_size=[batch])


@pytest.mark.parametrize(
    ("action", "expected"),
    [
        ([1e38, 1e38], [5.0 / math.sqrt(2.0), 5.0 / math.sqrt(2.0)]),
        ([-3.0e38, 0.0], [-5.0, 0.0]),
        ([0.0, 3.4e38], [0.0, 5.0]),
        ([1e20, 0.0], [5.0, 0.0]),
        ([3e19, -4e19], [3.0, -4.0]),
        ([3.0, 4.0], [3.0, 4.0]),
    ],
)
def test_continuous_actions_of_any_finite_magnitude_fly_at_full_speed(action, expected):
    velocity = _continuous_env(1).action_to_velocity(torch.tensor([action]))
    torch.testing.assert_close(velocity, torch.tensor([expected]), rtol=1e-6, atol=1e-6)


def test_actions_inside_the_unit_square_map_to_the_same_bits_as_the_plain_formula():
    action = torch.rand(4096, 2, generator=torch.Generator().manual_seed(0)) * 2 - 1
    plain = action * (5.0 / torch.linalg.vector_norm(action, dim=-1, keepdim=True).clamp(min=1.0))
    assert torch.equal(_continuous_env(4096).action_to_velocity(action), plain)


# --------------------------------------------------------------------------- config ranges


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("lambda_entropy", 1e300),
        ("lambda_tracking", -1e7),
        ("lambda_collision", 2e6),
        ("sigma_deg", 1e-30),
        ("filter_sigma_deg", 1e-20),
        ("domain_size_m", 1e-30),
        ("dt_s", 1e-300),
        ("seeker_speed_mps", 1e-300),
        ("max_turn_deg", 1e-300),
        ("target_start", [100.0, 100.0, 1e300, 0.0]),
        ("seeker_start", [100.0, 100.0, 1e300]),
    ],
)
def test_float_fields_that_would_overflow_or_vanish_in_float32_are_rejected(field, value):
    with pytest.raises(ValueError, match=rf"EnvConfig\.{field} must be"):
        EnvConfig(**{field: value})


@pytest.mark.parametrize(("field", "value"), [("reward_loc", 1e300), ("reward_scale", 1e300), ("reward_scale", 1e-30)])
def test_reward_affine_terms_that_would_overflow_are_rejected(field, value):
    with pytest.raises(ValueError, match=rf"TaskConfig\.{field} must be"):
        TaskConfig(**{field: value})


# Both ends of every float field's range (the others at their defaults), and all ends at once.
_LOW = dict(
    domain_size_m=1.0,
    dt_s=1e-3,
    seeker_speed_mps=1e-3,
    max_turn_deg=1e-3,
    target_speed_mps=0.0,
    sigma_deg=1e-3,
    filter_sigma_deg=1e-3,
    pos_noise_m=0.0,
    vel_noise_mps=0.0,
    ess_fraction=1e-300,
    inject_fraction=0.0,
    safe_distance_m=1e-300,
    lambda_entropy=-LAMBDA_MAX,
    lambda_tracking=-LAMBDA_MAX,
    lambda_collision=-LAMBDA_MAX,
    p_correct=0.5 + 1e-12,
    filter_p_correct=0.5 + 1e-12,
)
_HIGH = dict(
    domain_size_m=1e6,
    dt_s=100.0,
    seeker_speed_mps=1e4,
    max_turn_deg=180.0,
    target_speed_mps=1e4,
    target_speed_max_mps=1e4,
    sigma_deg=90.0,
    filter_sigma_deg=90.0,
    pos_noise_m=1e6,
    vel_noise_mps=1e4,
    ess_fraction=1.0,
    inject_fraction=0.999999,
    safe_distance_m=1e6 * (1 - 1e-9),
    lambda_entropy=LAMBDA_MAX,
    lambda_tracking=LAMBDA_MAX,
    lambda_collision=LAMBDA_MAX,
    p_correct=1 - 1e-12,
    filter_p_correct=1 - 1e-12,
)
_CASES = [(f"{name}={ends[name]:g}", {name: ends[name]}) for ends in (_LOW, _HIGH) for name in ends]
_CASES += [
    ("all-low", _LOW),
    ("all-high", _HIGH),
    ("starts-low", dict(seeker_start=[0.0, 0.0, -1e6], target_start=[0.0, 0.0, -1e4, -1e4])),
    ("starts-high", dict(seeker_start=[200.0, 200.0, 1e6], target_start=[200.0, 200.0, 1e4, 1e4])),
]


def test_the_extreme_cases_cover_every_float_field():
    floats = {f.name for f in dataclasses.fields(EnvConfig) if f.type in ("float", "float | None")}
    assert floats == set(_HIGH)
    assert floats - {"target_speed_max_mps"} == set(_LOW)  # its low end is target_speed_mps


def _fields_ok(kwargs: dict) -> dict:
    """Fields a single extreme makes inconsistent with the defaults are moved along with it."""
    kwargs = dict(kwargs)
    size = kwargs.get("domain_size_m", 200.0)
    kwargs.setdefault("safe_distance_m", min(15.0, size / 2))
    kwargs["pos_noise_m"] = min(kwargs.get("pos_noise_m", 1.0), size)
    kwargs["safe_distance_m"] = min(kwargs["safe_distance_m"], size * (1 - 1e-9))
    if kwargs.get("target_speed_mps", 1.7) > kwargs.get("target_speed_max_mps", math.inf):
        kwargs["target_speed_max_mps"] = kwargs["target_speed_mps"]
    return kwargs


@pytest.mark.parametrize("backend", ["eager", "fused"])
@pytest.mark.parametrize("sensor", ["bearing", "front_back"])
def test_every_float_field_at_the_ends_of_its_range_keeps_rewards_and_observations_finite(backend, sensor):
    """Each case runs four steps of two envs (one with random continuous actions, 16 particles):
    every observation, reward term and reward is finite."""
    gen = torch.Generator().manual_seed(0)
    for name, kwargs in _CASES:
        cfg = EnvConfig(
            **_fields_ok(kwargs),
            n_particles=16,
            bins=4,
            obs_bins=2,
            sensor=sensor,
            action_space="continuous",
            backend=backend,
        )
        env = RadiolocationEnv(cfg, batch_size=[2], seed=1, emit_state=True)
        td = env.reset()
        for _ in range(4):
            td = env.step(td.set("action", torch.rand(2, 2, generator=gen) * 4 - 2))["next"]
            for key in _CHECKED_KEYS:
                assert bool(torch.isfinite(td[key]).all()), (name, key)


_CHECKED_KEYS = (
    "belief",
    "seeker",
    "reward",
    ("reward_terms", "entropy"),
    ("reward_terms", "tracking"),
    ("reward_terms", "collision"),
    ("info", "tracking_error"),
    ("state", "particles"),
    ("state", "weights"),
)
