"""Sensor statistics (docs/model.md, section 3).

Tolerances: every statistical check uses a fixed seed and a bound of about 5 standard
errors of the estimate, so a correct sensor fails with probability < 1e-6 for a fresh seed
and a wrong sigma / p_correct (off by 2 % or more) fails for sure at these sample sizes.
"""

import math

import pytest
import torch

from bearingrl.sim.geometry import wrap_to_pi
from bearingrl.sim.sensors import BearingSensor, FrontBackSensor, make_sensor

DEG = math.pi / 180.0
N_SAMPLES = 200_000


def _geometry(n, rel_bearing_deg, heading_deg=40.0):
    """Seekers at (100, 100) with ``heading`` and a target at the given relative bearing."""
    h = heading_deg * DEG
    abs_b = h + rel_bearing_deg * DEG
    seeker = torch.tensor([100.0, 100.0, h]).expand(n, 3).clone()
    target = torch.tensor([100.0 + 60 * math.cos(abs_b), 100.0 + 60 * math.sin(abs_b), 0.0, 0.0]).expand(n, 4).clone()
    return seeker, target


@pytest.mark.parametrize("sigma_deg", [2.0, 5.0, 20.0])
@pytest.mark.parametrize("rel_bearing_deg", [100.0, 0.0, 180.0])
def test_bearing_samples_have_mean_at_the_true_relative_bearing_and_spread_sigma(sigma_deg, rel_bearing_deg):
    sensor = BearingSensor(sigma_rad=sigma_deg * DEG)
    seeker, target = _geometry(N_SAMPLES, rel_bearing_deg)
    z = sensor.sample(seeker, target, torch.Generator().manual_seed(1))
    assert bool(((z >= 0) & (z < 2 * math.pi)).all())  # wrapped to [0, 360)
    # the error is taken around the circle, so rel = 0 (samples on both sides of 0/360) works too
    err_deg = wrap_to_pi(z.double() - rel_bearing_deg * DEG) / DEG
    se_mean = sigma_deg / math.sqrt(N_SAMPLES)  # standard error of the mean
    se_std = sigma_deg / math.sqrt(2 * N_SAMPLES)  # standard error of the standard deviation
    assert abs(err_deg.mean().item()) < 5 * se_mean
    assert abs(err_deg.std().item() - sigma_deg) < 5 * se_std
    # a Gaussian: about 68.3 % within one sigma (binomial SE ~ 0.001)
    inside = (err_deg.abs() < sigma_deg).double().mean().item()
    assert abs(inside - 0.6827) < 5 * math.sqrt(0.6827 * 0.3173 / N_SAMPLES)


def test_bearing_sample_is_reproducible_for_a_seeded_generator():
    sensor = BearingSensor(sigma_rad=5 * DEG)
    seeker, target = _geometry(100, 30.0)
    a = sensor.sample(seeker, target, torch.Generator().manual_seed(7))
    b = sensor.sample(seeker, target, torch.Generator().manual_seed(7))
    assert torch.equal(a, b)


def test_bearing_log_likelihood_is_a_gaussian_of_the_wrapped_error_with_filter_sigma():
    sensor = BearingSensor(sigma_rad=5 * DEG, filter_sigma_rad=8 * DEG)
    seeker = torch.tensor([[100.0, 100.0, 30.0 * DEG]])
    ang = torch.linspace(-179.0, 179.0, 37) * DEG
    particles = torch.stack((100 + 40 * torch.cos(ang), 100 + 40 * torch.sin(ang), 0 * ang, 0 * ang))[:, None]
    z = torch.tensor([(-150.0 - 30.0) % 360.0 * DEG])  # measured relative bearing of absolute -150 deg
    ll = sensor.log_likelihood(z, seeker, particles)[0].double()
    err = wrap_to_pi(ang.double() - (-150.0 * DEG))
    expected = -0.5 * (err / (8 * DEG)) ** 2
    torch.testing.assert_close(ll, expected, atol=1e-3, rtol=1e-4)


def test_log_likelihood_broadcasts_over_leading_dims():
    sensor = BearingSensor(sigma_rad=5 * DEG)
    gen = torch.Generator().manual_seed(0)
    seeker = torch.rand(3, 5, 3, generator=gen) * 200
    particles = torch.rand(4, 3, 5, 11, generator=gen) * 200
    z = torch.rand(3, 5, generator=gen) * 2 * math.pi
    ll = sensor.log_likelihood(z, seeker, particles)
    assert ll.shape == (3, 5, 11)
    flat = sensor.log_likelihood(z.reshape(15), seeker.reshape(15, 3), particles.reshape(4, 15, 11))
    torch.testing.assert_close(ll.reshape(15, 11), flat)


@pytest.mark.parametrize("p_correct", [0.9, 0.7])
@pytest.mark.parametrize(("rel_bearing_deg", "front"), [(10.0, True), (-80.0, True), (100.0, False), (180.0, False)])
def test_front_back_is_right_with_probability_p_correct(p_correct, rel_bearing_deg, front):
    sensor = FrontBackSensor(p_correct)
    seeker, target = _geometry(N_SAMPLES, rel_bearing_deg, heading_deg=200.0)
    z = sensor.sample(seeker, target, torch.Generator().manual_seed(3))
    assert set(z.unique().tolist()) <= {0.0, 1.0}
    right = ((z > 0.5) == front).double().mean().item()
    # binomial 5-SE bound (SE = 0.00067 for p = 0.9, 0.001 for p = 0.7)
    assert abs(right - p_correct) < 5 * math.sqrt(p_correct * (1 - p_correct) / N_SAMPLES)


def test_front_back_log_likelihood_ratio_is_log_p_over_1_minus_p():
    sensor = FrontBackSensor(0.9)
    seeker = torch.tensor([[100.0, 100.0, 0.0]])  # facing north
    particles = torch.tensor([[150.0, 50.0], [100.0, 100.0], [0.0, 0.0], [0.0, 0.0]])[:, None]  # ahead, behind
    ll_front = sensor.log_likelihood(torch.tensor([1.0]), seeker, particles)[0]
    ll_back = sensor.log_likelihood(torch.tensor([0.0]), seeker, particles)[0]
    ratio = math.log(0.9 / 0.1)
    assert (ll_front[0] - ll_front[1]).item() == pytest.approx(ratio, rel=1e-5)
    assert (ll_back[1] - ll_back[0]).item() == pytest.approx(ratio, rel=1e-5)


def test_make_sensor_builds_by_name_and_rejects_unknown_names():
    assert isinstance(make_sensor("bearing", 0.1, None, 0.9), BearingSensor)
    assert isinstance(make_sensor("front_back", 0.1, None, 0.9), FrontBackSensor)
    with pytest.raises(ValueError, match="sensor"):
        make_sensor("sonar", 0.1, None, 0.9)


def test_front_back_filter_uses_its_own_assumed_accuracy():
    """With ``filter_p_correct`` the likelihood uses the filter's p, the samples the true one."""
    import math

    from bearingrl.config import EnvConfig
    from bearingrl.sim import make_simulator

    sim = make_simulator(EnvConfig(sensor="front_back", p_correct=0.9, filter_p_correct=0.7))
    assert sim.sensor.p_correct == 0.9
    seeker = torch.tensor([[100.0, 100.0, 0.0]])
    particles = torch.tensor([[[150.0, 50.0]], [[100.0, 100.0]], [[0.0, 0.0]], [[0.0, 0.0]]])  # ahead, behind
    ll = sim.sensor.log_likelihood(torch.tensor([1.0]), seeker, particles)
    assert torch.allclose(ll, torch.tensor([[math.log(0.7), math.log(0.3)]]))
    with pytest.raises(ValueError, match="filter_p_correct"):
        EnvConfig(filter_p_correct=1.5)
