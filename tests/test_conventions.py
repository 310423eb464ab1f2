"""The angle and motion conventions of docs/model.md, sections 1-2: compass bearings east of north,
relative bearing = bearing - heading, wrap to (-pi, pi], and how actions move the seeker."""

import math

import pytest
import torch
from tensordict import TensorDict

from bearingrl import EnvConfig, RadiolocationEnv
from bearingrl.envs import discrete_directions
from bearingrl.sim.filter import FilterParams, predict
from bearingrl.sim.geometry import bearing, direction_to_ne, ne_to_direction, wrap_to_2pi, wrap_to_pi
from bearingrl.sim.sensors import BearingSensor
from bearingrl.sim.world import reflect_in_domain, seeker_step, target_step

DEG = math.pi / 180.0


def _deg(x: torch.Tensor) -> torch.Tensor:
    return x / DEG


# ----------------------------------------------------------------------------- bearings


@pytest.mark.parametrize(
    ("d_n", "d_e", "expected_deg"),
    [(10.0, 0.0, 0.0), (0.0, 10.0, 90.0), (-10.0, 0.0, 180.0), (0.0, -10.0, 270.0), (5.0, 5.0, 45.0)],
)
def test_bearing_of_target_due_north_east_south_west_is_0_90_180_270(d_n, d_e, expected_deg):
    z = torch.tensor(0.0)
    beta = bearing(z + 50.0, z + 60.0, z + 50.0 + d_n, z + 60.0 + d_e)
    assert _deg(wrap_to_2pi(beta)).item() == pytest.approx(expected_deg, abs=1e-4)


def test_direction_and_vector_conventions_are_inverse_and_north_first():
    n, e = direction_to_ne(torch.tensor([0.0, 90.0, 180.0, 270.0]) * DEG)
    torch.testing.assert_close(n, torch.tensor([1.0, 0.0, -1.0, 0.0]), atol=1e-6, rtol=0)
    torch.testing.assert_close(e, torch.tensor([0.0, 1.0, 0.0, -1.0]), atol=1e-6, rtol=0)
    h = torch.linspace(-3.0, 3.0, 13)
    torch.testing.assert_close(ne_to_direction(*direction_to_ne(h)), h, atol=1e-5, rtol=0)


@pytest.mark.parametrize(
    ("heading_deg", "d_n", "d_e", "expected_deg"),
    [
        (0.0, 10.0, 0.0, 0.0),  # dead ahead
        (90.0, 0.0, 10.0, 0.0),  # facing east, target east: dead ahead
        (90.0, 10.0, 0.0, 270.0),  # facing east, target north: on the left
        (90.0, -10.0, 0.0, 90.0),  # facing east, target south: on the right
        (270.0, 0.0, 10.0, 180.0),  # facing west, target east: behind
        (30.0, 10.0, 0.0, 330.0),
    ],
)
def test_relative_bearing_subtracts_the_heading(heading_deg, d_n, d_e, expected_deg):
    sensor = BearingSensor(sigma_rad=5 * DEG)
    seeker = torch.tensor([[100.0, 100.0, heading_deg * DEG]])
    target = torch.tensor([[100.0 + d_n, 100.0 + d_e, 0.0, 0.0]])
    z = sensor.measure(seeker, target, torch.zeros(1))  # zero noise
    diff = wrap_to_pi(z - expected_deg * DEG)
    assert abs(_deg(diff).item()) < 1e-4
    assert 0.0 <= z.item() < 2 * math.pi


# ----------------------------------------------------------------------------- wrapping


@pytest.mark.parametrize(
    ("angle_deg", "expected_deg"),
    [
        (180.0, 180.0),
        (-180.0, 180.0),
        (181.0, -179.0),
        (-181.0, 179.0),
        (540.0, 180.0),
        (-540.0, 180.0),
        (359.0, -1.0),
        (0.0, 0.0),
        (720.5, 0.5),
        (-179.5, -179.5),
    ],
)
def test_wrap_to_pi_is_half_open_at_plus_minus_180(angle_deg, expected_deg):
    out = wrap_to_pi(torch.tensor(angle_deg * DEG, dtype=torch.float64))
    assert _deg(out).item() == pytest.approx(expected_deg, abs=1e-9)


def test_wrap_to_pi_and_2pi_stay_in_range_for_large_and_tiny_inputs():
    x = torch.cat(
        (torch.linspace(-50.0, 50.0, 10001), torch.tensor([-1e-8, 1e-8, -math.pi, math.pi, 3 * math.pi, -3 * math.pi]))
    )
    w = wrap_to_pi(x)
    assert bool(((w > -math.pi) & (w <= math.pi)).all())
    w2 = wrap_to_2pi(x)
    assert bool(((w2 >= 0.0) & (w2 < 2 * math.pi)).all())
    # the wrapped angle is the same direction
    torch.testing.assert_close(torch.cos(w), torch.cos(x), atol=1e-5, rtol=0)
    torch.testing.assert_close(torch.sin(w), torch.sin(x), atol=1e-5, rtol=0)


def test_bearing_likelihood_uses_the_wrapped_difference_across_180():
    """A measurement just past 180 deg is 1 deg from a particle just before it, not 359 deg."""
    sensor = BearingSensor(sigma_rad=5 * DEG)
    seeker = torch.tensor([100.0, 100.0, 0.0])
    # particles at absolute bearings 179.5 and -179.5 (= 180.5) and 90
    ang = torch.tensor([179.5, -179.5, 90.0]) * DEG
    particles = torch.stack(
        (100.0 + 50 * torch.cos(ang), 100.0 + 50 * torch.sin(ang), torch.zeros(3), torch.zeros(3))
    ).unsqueeze(1)  # [4, 1, 3]
    z = torch.tensor([180.0 * DEG])
    ll = sensor.log_likelihood(z, seeker[None], particles)[0]
    expected_close = -0.5 * (0.5 / 5.0) ** 2
    assert ll[0].item() == pytest.approx(expected_close, abs=1e-4)
    assert ll[1].item() == pytest.approx(expected_close, abs=1e-4)
    assert ll[2].item() == pytest.approx(-0.5 * (90.0 / 5.0) ** 2, rel=1e-4)


# ----------------------------------------------------------------------------- actions


def _env(batch, **cfg):
    return RadiolocationEnv(EnvConfig(n_particles=50, **cfg), batch_size=batch, seed=0, emit_state=True)


def _step(env, action):
    env.reset()
    td = TensorDict({"action": action}, batch_size=env.batch_size)
    return env.step(td)["next"]


def test_continuous_action_1_0_moves_north_and_0_1_moves_east():
    env = _env([2], action_space="continuous", seeker_start=[100.0, 100.0, 45.0])
    out = _step(env, torch.tensor([[1.0, 0.0], [0.0, 1.0]]))
    s = out["state", "seeker"]
    torch.testing.assert_close(s[:, :2], torch.tensor([[105.0, 100.0], [100.0, 105.0]]))
    torch.testing.assert_close(s[:, 2], torch.tensor([0.0, 90.0 * DEG]), atol=1e-6, rtol=0)
    # the observation encodes [n/L, e/L, sin h, cos h]
    torch.testing.assert_close(
        out["seeker"], torch.tensor([[0.525, 0.5, 0.0, 1.0], [0.5, 0.525, 1.0, 0.0]]), atol=1e-6, rtol=0
    )


def test_continuous_action_is_speed_times_a_over_max_1_norm():
    env = _env([3], action_space="continuous", seeker_start=[100.0, 100.0, 0.0])
    a = torch.tensor([[0.5, 0.0], [1.0, 1.0], [0.0, -0.2]])
    velocity = env.action_to_velocity(a)
    expected = torch.tensor([[2.5, 0.0], [5.0 / math.sqrt(2), 5.0 / math.sqrt(2)], [0.0, -1.0]])
    torch.testing.assert_close(velocity, expected)
    out = _step(env, a)
    torch.testing.assert_close(out["state", "seeker"][:, :2], 100.0 + expected)


def test_discrete_action_k_heads_k_times_15_degrees_and_moves_seeker_speed():
    cfg = dict(n_headings=24, seeker_start=[100.0, 100.0, 7.0])
    env = _env([25], **cfg)
    out = _step(env, torch.arange(25))
    s = out["state", "seeker"]
    k = torch.arange(24, dtype=torch.float32)
    h = k * 15.0 * DEG
    expected = torch.stack((100.0 + 5.0 * torch.cos(h), 100.0 + 5.0 * torch.sin(h)), -1)
    torch.testing.assert_close(s[:24, :2], expected, atol=1e-4, rtol=0)
    heading_err = wrap_to_pi(s[:24, 2] - h)
    assert heading_err.abs().max().item() < 1e-5
    # the null action (index n_headings) stays put and keeps its heading
    torch.testing.assert_close(s[24], torch.tensor([100.0, 100.0, 7.0 * DEG]))


def test_discrete_directions_table_has_unit_headings_and_a_null_row_last():
    table = discrete_directions(8)
    assert table.shape == (9, 2)
    torch.testing.assert_close(table[:8].norm(dim=-1), torch.ones(8))
    torch.testing.assert_close(table[2], torch.tensor([0.0, 1.0]), atol=1e-7, rtol=0)  # 90 deg = east
    torch.testing.assert_close(table[8], torch.zeros(2))


def test_continuous_zero_action_is_the_null_action():
    env = _env([1], action_space="continuous", seeker_start=[50.0, 60.0, 33.0])
    out = _step(env, torch.zeros(1, 2))
    torch.testing.assert_close(out["state", "seeker"][0], torch.tensor([50.0, 60.0, 33.0 * DEG]))


def test_seeker_stops_at_the_wall():
    seeker = torch.tensor([[198.0, 100.0, 0.0], [2.0, 1.0, 0.0], [100.0, 199.0, 0.0]])
    velocity = torch.tensor([[5.0, 0.0], [-5.0, -5.0], [0.0, 5.0]])
    out = seeker_step(seeker, velocity, dt_s=1.0, domain_size_m=200.0)
    torch.testing.assert_close(out[:, :2], torch.tensor([[200.0, 100.0], [0.0, 0.0], [100.0, 200.0]]))
    # and through the env: pushing north for many steps never leaves the domain
    env = _env([1], seeker_start=[190.0, 100.0, 0.0])
    env.reset()
    td = TensorDict({"action": torch.zeros(1, dtype=torch.int64)}, batch_size=[1])
    for _ in range(5):
        td = env.step(td)["next"].set("action", torch.zeros(1, dtype=torch.int64))
    torch.testing.assert_close(td["state", "seeker"][0, :2], torch.tensor([200.0, 100.0]))


def test_target_reflects_at_the_walls_flipping_the_normal_velocity():
    target = torch.tensor([[199.0, 100.0, 2.0, 0.5], [1.0, 0.5, -3.0, -1.5], [100.0, 100.0, 1.0, 1.0]])
    out = target_step(target, dt_s=1.0, domain_size_m=200.0)
    expected = torch.tensor([[199.0, 100.5, -2.0, 0.5], [2.0, 1.0, 3.0, 1.5], [101.0, 101.0, 1.0, 1.0]])
    torch.testing.assert_close(out, expected)
    pos, vel = reflect_in_domain(torch.tensor([-0.5, 200.25, 10.0]), torch.tensor([-1.0, 1.0, 1.0]), 200.0)
    torch.testing.assert_close(pos, torch.tensor([0.5, 199.75, 10.0]))
    torch.testing.assert_close(vel, torch.tensor([1.0, -1.0, 1.0]))


def test_target_away_from_the_walls_moves_in_a_straight_line():
    """Interior positions that are not exact binary fractions must not count as reflected."""
    target = torch.tensor([[50.3, 20.1, 1.1, -0.7], [123.456, 177.7, -1.3, 0.9]])
    start = target.clone()
    for _ in range(20):
        target = target_step(target, 1.0, 200.0)
    torch.testing.assert_close(target[:, 2:], start[:, 2:])
    torch.testing.assert_close(target[:, :2], start[:, :2] + 20 * start[:, 2:], atol=1e-3, rtol=0)


def test_particles_away_from_the_walls_keep_their_velocity_without_noise():
    params = FilterParams(domain_size_m=200.0, pos_noise_m=0.0, vel_noise_mps=0.0)
    gen = torch.Generator().manual_seed(0)
    particles = torch.cat((20.0 + 160.0 * torch.rand(2, 1, 500, generator=gen), torch.randn(2, 1, 500, generator=gen)))
    out = predict(particles, torch.zeros_like(particles), params)
    torch.testing.assert_close(out[2:], particles[2:])
    torch.testing.assert_close(out[:2], particles[:2] + particles[2:])


def test_target_with_reflection_stays_in_the_domain_and_keeps_its_speed():
    gen = torch.Generator().manual_seed(0)
    u = torch.rand(64, 2, generator=gen) * 200.0
    ang = torch.rand(64, generator=gen) * 2 * math.pi
    target = torch.cat((u, 7.0 * torch.stack((torch.cos(ang), torch.sin(ang)), -1)), -1)
    for _ in range(200):
        target = target_step(target, 1.0, 200.0)
        assert bool(((target[:, :2] >= 0.0) & (target[:, :2] <= 200.0)).all())
    torch.testing.assert_close(target[:, 2:].norm(dim=-1), torch.full((64,), 7.0))


def test_max_turn_deg_limits_the_heading_change_per_step():
    seeker = torch.tensor([[100.0, 100.0, 0.0]] * 3)
    velocity = torch.tensor([[-5.0, 0.0], [0.0, -5.0], [5.0 * math.cos(20 * DEG), 5.0 * math.sin(20 * DEG)]])
    out = seeker_step(seeker, velocity, dt_s=1.0, domain_size_m=200.0, max_turn_rad=30 * DEG)
    # south (180 deg) is clamped to +30 (wrap(pi) = +pi), west (-90) to -30, 20 deg is reachable
    heading = wrap_to_pi(out[:, 2])
    torch.testing.assert_close(_deg(heading), torch.tensor([30.0, -30.0, 20.0]), atol=1e-4, rtol=0)
    # the seeker travels along the new heading at the commanded speed
    step = out[:, :2] - seeker[:, :2]
    torch.testing.assert_close(step.norm(dim=-1), torch.full((3,), 5.0))
    torch.testing.assert_close(ne_to_direction(step[:, 0], step[:, 1]), heading, atol=1e-5, rtol=0)


def test_max_turn_deg_through_the_env_turns_gradually():
    env = _env([1], max_turn_deg=45.0, seeker_start=[100.0, 100.0, 0.0])
    env.reset()
    south = torch.tensor([12])  # 12 * 15 = 180 deg
    headings = []
    td = TensorDict({"action": south}, batch_size=[1])
    for _ in range(5):
        td = env.step(td)["next"].set("action", south)
        headings.append(_deg(wrap_to_2pi(td["state", "seeker"][0, 2])).item())
    assert headings == pytest.approx([45.0, 90.0, 135.0, 180.0, 180.0], abs=1e-3)


def test_without_max_turn_the_heading_jumps_to_the_commanded_direction():
    env = _env([1], seeker_start=[100.0, 100.0, 0.0])
    out = _step(env, torch.tensor([12]))
    assert _deg(out["state", "seeker"][0, 2]).item() == pytest.approx(180.0, abs=1e-4)
