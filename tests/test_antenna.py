"""Antenna sensors (docs/model.md, section 3) and the sensor registry.

Statistical checks use fixed seeds and bounds of about 5 standard errors, as tests/test_sensors.py.
"""

from __future__ import annotations

import math

import pytest
import torch

from bearingrl import EnvConfig, RadiolocationEnv
from bearingrl.config import SENSOR_PARAMETERS
from bearingrl.policies.greedy import GreedyPolicy
from bearingrl.sim.antenna import ANTENNA_DIR, DirOmniSensor, GainPattern, RssSensor, endfire_rows, load_pattern
from bearingrl.sim.sensors import SENSORS, register_sensor, sensor_from_config

DEG = math.pi / 180.0
N = 100_000


def _geometry(n, rel_deg, distance=60.0, heading_deg=40.0):
    h = heading_deg * DEG
    b = h + rel_deg * DEG
    seeker = torch.tensor([100.0, 100.0, h]).expand(n, 3).clone()
    target = torch.tensor([100.0 + distance * math.cos(b), 100.0 + distance * math.sin(b), 0.0, 0.0])
    return seeker, target.expand(n, 4).clone()


def test_the_shipped_pattern_is_the_end_fire_array_it_names():
    pattern = load_pattern("endfire2")
    rows = endfire_rows()
    assert list(zip(pattern.angles_deg, pattern.gains_dbi, strict=True)) == rows
    assert pattern.gains_dbi[0] == pytest.approx(10 * math.log10(2), abs=1e-4)  # directivity 2 on boresight
    assert min(pattern.gains_dbi) == pytest.approx(10 * math.log10(2) - 30.0, abs=1e-4)  # the floor, behind
    af = abs(math.cos(math.pi / 4 * (math.cos(math.radians(90)) - 1)))  # side-on: 3 dB below the peak
    assert pattern.gains_dbi[90] == pytest.approx(10 * math.log10(2) + 20 * math.log10(af), abs=1e-4)


def test_the_gain_is_linear_between_rows_periodic_and_exact_at_each_row(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("# a comment\nangle_deg,gain_dbi\n0,6\n90,0\n180,-10\n270,0\n", encoding="utf-8")
    p = GainPattern.from_csv(path)
    angles = torch.tensor([0.0, 45.0, 90.0, 135.0, 315.0, 360.0, -45.0, 720.0 + 90.0]) * DEG
    expected = torch.tensor([6.0, 3.0, 0.0, -5.0, 3.0, 6.0, 3.0, 0.0])
    torch.testing.assert_close(p.gain_dbi(angles.double()), expected.double(), rtol=0.0, atol=1e-5)


@pytest.mark.parametrize(
    "text, match",
    [
        ("angle,gain\n0,1\n1,2\n2,3\n", "header must name angle_deg and gain_dbi"),
        ("angle_deg,gain_dbi\n0,1\n10,x\n20,3\n", "line 3: angle_deg and gain_dbi must be numbers"),
        ("angle_deg,gain_dbi\n0,1\n20,2\n10,3\n", "strictly increasing"),
        ("angle_deg,gain_dbi\n0,1\n360,2\n10,3\n", r"in \[0, 360\)"),
        ("angle_deg,gain_dbi\n0,1\n10,2\n", "at least 3"),
    ],
)
def test_a_bad_pattern_file_is_one_error_naming_what_is_wrong(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ValueError, match=match):
        GainPattern.from_csv(path)
    with pytest.raises(ValueError, match="shipped pattern"):
        load_pattern(str(tmp_path / "missing.csv"))


@pytest.mark.parametrize("rel_deg", [0.0, 70.0, -120.0])
def test_the_pseudo_bearing_is_the_gain_ratio_plus_gaussian_noise(rel_deg):
    sensor = DirOmniSensor(load_pattern("endfire2"), noise_db=2.0, omni_gain_dbi=1.5)
    seeker, target = _geometry(N, rel_deg)
    z = sensor.sample(seeker, target, torch.Generator().manual_seed(3))
    expected = float(sensor.pattern.gain_dbi(torch.tensor([rel_deg * DEG]))[0]) - 1.5
    se = 2.0 / math.sqrt(N)
    assert abs(z.mean().item() - expected) < 5 * se
    assert abs(z.std().item() - 2.0) < 5 * 2.0 / math.sqrt(2 * N)


def test_the_pseudo_bearings_likelihood_peaks_at_the_measured_angle_and_cannot_tell_left_from_right():
    sensor = DirOmniSensor(load_pattern("endfire2"), noise_db=2.0)
    seeker, target = _geometry(1, 100.0)
    z = sensor.measure(seeker, target, torch.zeros(1))
    angles = torch.tensor([100.0, -100.0, 0.0, 160.0]) * DEG + seeker[0, 2]
    ranges = torch.tensor([60.0, 30.0, 60.0, 60.0])  # the range does not matter to this sensor
    particles = torch.stack([100 + ranges * torch.cos(angles), 100 + ranges * torch.sin(angles),
                             torch.zeros(4), torch.zeros(4)])[:, None, :]  # fmt: skip
    ll = sensor.log_likelihood(z, seeker, particles)[0].tolist()
    assert ll[0] == pytest.approx(0.0, abs=1e-4) and ll[1] == pytest.approx(ll[0], abs=1e-4)  # the mirror image
    assert ll[2] < ll[0] - 1.0 and ll[3] < ll[0] - 1.0


def test_the_received_strength_falls_with_distance_by_the_path_loss_exponent():
    cfg = EnvConfig(sensor="rss", sensor_params={"shadowing_db": 1.0, "path_loss_exponent": 3.0})
    sensor = sensor_from_config(cfg)
    assert isinstance(sensor, RssSensor)
    seeker, near = _geometry(N, 0.0, distance=10.0)
    _, far = _geometry(N, 0.0, distance=100.0)
    gen = torch.Generator().manual_seed(5)
    drop = sensor.sample(seeker, near, gen).mean() - sensor.sample(seeker, far, gen).mean()
    assert abs(drop.item() - 30.0) < 5 * math.sqrt(2.0 / N)  # 10 n log10(100 / 10) dB, n = 3
    z = sensor.measure(seeker[:1], near[:1], torch.zeros(1))
    particles = torch.stack(
        [
            near[:1, 0],
            torch.tensor([100.0 + 40 * math.cos(40 * DEG)]),
            near[:1, 1],
            torch.tensor([100.0 + 40 * math.sin(40 * DEG)]),
        ]
    ).reshape(2, 2)
    particles = torch.cat([particles, torch.zeros(2, 2)])[:, None, :]  # [4, 1, 2]: the target, then 40 m on
    ll = sensor.log_likelihood(z, seeker[:1], particles)[0].tolist()
    assert ll[0] > ll[1] + 10.0  # range information: the bearing alone would not tell them apart


def test_the_filter_uses_its_own_pattern_and_noise_and_a_planner_imagines_the_filters_model(tmp_path):
    flat = tmp_path / "flat.csv"
    flat.write_text("angle_deg,gain_dbi\n0,0\n120,0\n240,0\n", encoding="utf-8")
    cfg = EnvConfig(sensor="dir_omni", sensor_params={"filter_pattern": str(flat), "filter_noise_db": 4.0})
    world, model = sensor_from_config(cfg), sensor_from_config(cfg, model=True)
    assert world.pattern.name.endswith("endfire2.csv") and world.filter_pattern.name == str(flat)
    assert (world.noise_db, world.filter_noise_db) == (2.0, 4.0)
    assert model.pattern.name == str(flat) and model.noise_db == 4.0  # the planner's world is the filter's
    seeker, target = _geometry(1, 30.0)
    particles = torch.tensor([[[100.0, 300.0]], [[100.0, -50.0]], [[0.0, 0.0]], [[0.0, 0.0]]])
    ll = world.log_likelihood(torch.tensor([1.0]), seeker, particles)[0].tolist()
    assert ll[0] == ll[1]  # a flat pattern gives every angle the same likelihood


def test_a_sensor_params_key_another_sensor_takes_is_refused_naming_the_allowed_keys():
    with pytest.raises(ValueError, match=r"EnvConfig.sensor_params.shadowing_db must be one of \['pattern'"):
        EnvConfig(sensor="dir_omni", sensor_params={"shadowing_db": 3.0})
    with pytest.raises(ValueError, match="EnvConfig.sensor_params must be null with sensor 'bearing'"):
        EnvConfig(sensor_params={"noise_db": 3.0})
    with pytest.raises(ValueError, match=r"EnvConfig.sensor_params.noise_db must be a number in \[0.01, 30\]"):
        EnvConfig(sensor="dir_omni", sensor_params={"noise_db": 0.0})
    from bearingrl.config import to_dict

    assert "sensor_params" not in to_dict(EnvConfig())  # older configs and sweep identities unchanged
    given = {"shadowing_db": 3.0}
    assert to_dict(EnvConfig(sensor="rss", sensor_params=given))["sensor_params"] == given


@pytest.mark.parametrize("sensor", ["dir_omni", "rss"])
def test_greedy_tracks_with_each_antenna_sensor_better_than_standing_still(sensor):
    cfg = EnvConfig(sensor=sensor, backend="eager", n_particles=300, horizon=25)
    errors = {}
    for name in ("greedy", "still"):
        env = RadiolocationEnv(cfg, batch_size=[8], seed=2, emit_state=True)
        policy = GreedyPolicy(cfg)
        td = env.reset()
        for _ in range(cfg.horizon):
            td = policy(td) if name == "greedy" else td.set("action", torch.full((8,), cfg.n_headings))
            td = env.step(td)["next"]
        errors[name] = td["info", "tracking_error"].mean().item()
    assert errors["greedy"] < errors["still"] - 5.0, errors


class RangeSensor:
    """A sensor no part of the package knows: the distance to the target with Gaussian noise."""

    name = "range_for_test"

    def __init__(self, noise_m: float):
        self.noise_m = noise_m

    @classmethod
    def from_config(cls, cfg, model=False):
        return cls(float((cfg.sensor_params or {}).get("noise_m", 3.0)))

    def draw_noise(self, shape, generator, device="cpu"):
        return torch.randn(shape, generator=generator, device=device)

    def measure(self, seeker, target, noise):
        return torch.hypot(target[..., 0] - seeker[..., 0], target[..., 1] - seeker[..., 1]) + self.noise_m * noise

    def sample(self, seeker, target, generator):
        return self.measure(seeker, target, self.draw_noise(seeker.shape[:-1], generator, seeker.device))

    def log_likelihood(self, z, seeker, particles):
        d = torch.hypot(particles[0] - seeker[..., 0, None], particles[1] - seeker[..., 1, None])
        return -0.5 * ((z[..., None] - d) / self.noise_m) ** 2


@pytest.fixture
def range_sensor():
    from bearingrl.config import SensorParameter

    spec = {"noise_m": SensorParameter(3.0, "a number > 0", lambda v: isinstance(v, (int, float)) and v > 0)}
    register_sensor(RangeSensor, spec)
    try:
        yield RangeSensor
    finally:
        SENSORS.pop(RangeSensor.name)
        SENSOR_PARAMETERS.pop(RangeSensor.name)


def test_a_new_sensor_registered_from_outside_runs_in_the_env_the_filter_and_greedy(range_sensor):
    with pytest.raises(ValueError, match="registered already"):
        register_sensor(RangeSensor)
    cfg = EnvConfig(sensor="range_for_test", sensor_params={"noise_m": 2.0}, backend="eager", n_particles=500,
                    horizon=30)  # fmt: skip
    with pytest.raises(ValueError, match="noise_m must be a number > 0"):
        EnvConfig(sensor="range_for_test", sensor_params={"noise_m": -1.0})
    env = RadiolocationEnv(cfg, batch_size=[16], seed=1, emit_state=True)
    assert isinstance(env.simulator.sensor, RangeSensor) and env.simulator.sensor.noise_m == 2.0
    policy = GreedyPolicy(cfg)
    td = env.reset()
    first = None
    for t in range(cfg.horizon):
        td = env.step(policy(td))["next"]
        first = td["info", "tracking_error"].mean().item() if t == 0 else first
    assert td["info", "tracking_error"].mean().item() < 0.5 * first  # the filter learns from it


def test_the_shipped_patterns_folder_holds_only_loadable_patterns():
    names = sorted(p.stem for p in ANTENNA_DIR.glob("*.csv"))
    assert "endfire2" in names
    for name in names:
        assert len(load_pattern(name).angles_deg) >= 3


def test_a_planner_imagines_the_received_strength_with_the_filters_exponent_and_shadowing():
    cfg = EnvConfig(sensor="rss", sensor_params={"filter_path_loss_exponent": 3.0, "filter_shadowing_db": 6.0})
    world, model = sensor_from_config(cfg), sensor_from_config(cfg, model=True)
    assert (world.params["path_loss_exponent"], world.filter_exponent) == (2.0, 3.0)
    assert (world.params["shadowing_db"], world.filter_shadowing_db) == (4.0, 6.0)
    assert (model.params["path_loss_exponent"], model.params["shadowing_db"]) == (3.0, 6.0)
    assert (model.filter_exponent, model.filter_shadowing_db) == (3.0, 6.0)
