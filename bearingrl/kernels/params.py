"""What the fused kernels are given: the named parameter vectors, the sensor codes, the
support check, and float32 numpy views of tensors.

Every kernel reads its parameters from two small vectors, ``fp`` (float32) and ``ip``
(int64), indexed by the ``FP`` and ``IP`` enums (numba folds ``fp[FP.DT_S]`` to a constant
index). ``pack_params(params, sensor)`` builds both from the ``SimParams`` and the public
constants of the sensor; ``FusedStep`` and ``FusedPlanner`` each call it once.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np
import torch

from bearingrl.kernels.rng import MAX_PARTICLES
from bearingrl.sim.antenna import DirOmniSensor, GainPattern, RssSensor
from bearingrl.sim.sensors import BearingSensor, FrontBackSensor, Sensor
from bearingrl.sim.types import SimParams

SENSOR_BEARING = 0
SENSOR_FRONT_BACK = 1
SENSOR_DIR_OMNI = 2  # the antenna sensors (``sim.antenna``): a gain table appended to ``fp``
SENSOR_RSS = 3
ANTENNA_SENSORS = (SENSOR_DIR_OMNI, SENSOR_RSS)
# An antenna sensor's gain patterns as tables at every 0.1 degrees of the relative angle (3,601
# values, the last = the first), the true one at ``TRUE_TABLE`` and the filter's at
# ``FILTER_TABLE`` of ``fp``: linear between entries, so a pattern whose rows are all on that grid
# is the same piecewise-linear function as ``GainPattern.gain_dbi``.
TABLE_STEPS_PER_DEG = 10
TABLE_STEPS = 360 * TABLE_STEPS_PER_DEG


class FP(IntEnum):
    """Indices into the float32 parameter vector ``fp``."""

    DT_S = 0
    DOMAIN_SIZE_M = 1  # L
    POS_NOISE_M = 2  # process noise of the particles' positions
    VEL_NOISE_MPS = 3  # ... and velocities
    LOGLIK_A = 4  # bearing: 1 / (2 filter_sigma^2) (loglik -a delta^2); front_back: log p (the side agrees)
    LOGLIK_B = 5  # bearing: 0; front_back: log (1 - p) (the side disagrees)
    MEASURE_NOISE = 6  # the true sensor's noise: bearing sigma (rad), front_back p_correct
    MAX_TURN_RAD = 7  # the seeker's turn limit per step, -1 for none
    BIN_SCALE = 8  # bins / L
    OBS_BIN_SCALE = 9  # obs_bins / L
    SPEED_MAX_MPS = 10  # the prior's largest target speed (injection)
    INJECT_FRACTION = 11
    SAFE_DISTANCE_SQ = 12  # d^2
    INV_LOG_CELLS = 13  # 1 / log(bins^2) (H_n)
    ESS_THRESHOLD = 14  # ess_fraction * N (0 without the ESS gate)
    INV_POOL = 15  # 1 / (bins // obs_bins) (pooling the histogram to the observation)
    LOGLIK_BOUND = 16  # the sensor's largest log-likelihood: 0 (bearing) or log p (front_back)
    INV_DIAGONAL = 17  # 1 / (L sqrt 2) (the tracking term of ``sim.simulator.step_table``)
    LAMBDA_ENTROPY = 18  # eq. 10's l1, l2, l3 (``SimParams.reward_weights``)
    LAMBDA_TRACKING = 19
    LAMBDA_COLLISION = 20
    INV_DOMAIN_SIZE = 21  # 1 / L (the seeker columns of ``step_table``)
    ANT_OFFSET = 22  # antenna sensors: -G_omni (dir_omni) or P_tx - PL(d0) (rss), dB
    ANT_EXP_TRUE = 23  # rss: 10 n, the path loss per decade of distance (the world's); 0 for dir_omni
    ANT_EXP_FILTER = 24  # ... the filter's
    ANT_D0 = 25  # rss: the reference distance d0 (m); 1 for dir_omni


TRUE_TABLE = len(FP)  # where the antenna sensors' tables start in ``fp``
FILTER_TABLE = TRUE_TABLE + TABLE_STEPS + 1


class IP(IntEnum):
    """Indices into the int64 parameter vector ``ip``."""

    BINS = 0
    OBS_BINS = 1
    SEPARATE_OBS = 2  # bins % obs_bins != 0: the observation is binned on its own, not pooled
    SENSOR = 3  # SENSOR_BEARING, SENSOR_FRONT_BACK, SENSOR_DIR_OMNI or SENSOR_RSS
    ESS = 4  # the ESS gate is on (ess_fraction set): log-weights are carried
    INJECT = 5  # inject_fraction > 0


def sensor_code(sensor: Sensor) -> int | None:
    """The kernels' code of ``sensor`` (``None`` for a sensor they do not know, subclasses included)."""
    if type(sensor) is BearingSensor:
        return SENSOR_BEARING
    if type(sensor) is FrontBackSensor:
        return SENSOR_FRONT_BACK
    if type(sensor) is DirOmniSensor:
        return SENSOR_DIR_OMNI
    if type(sensor) is RssSensor:
        return SENSOR_RSS
    return None


def _off_grid(pattern: GainPattern) -> float | None:
    """The first row angle of ``pattern`` that is not a multiple of the tables' step, or None."""
    for angle in pattern.angles_deg:
        if abs(angle * TABLE_STEPS_PER_DEG - round(angle * TABLE_STEPS_PER_DEG)) > 1e-6:
            return angle
    return None


def gain_table(pattern: GainPattern) -> np.ndarray:
    """``pattern``'s gain (dBi) at every ``1 / TABLE_STEPS_PER_DEG`` degrees from 0 to 360, float32."""
    angles = torch.arange(TABLE_STEPS + 1, dtype=torch.float64) * (math.pi / (180.0 * TABLE_STEPS_PER_DEG))
    return pattern.gain_dbi(angles).numpy().astype(np.float32)


def unsupported_reason(params: SimParams, sensor: Sensor) -> str | None:
    """Why the fused kernels cannot run this configuration (``None`` if they can). They run on
    the CPU only: ``sim.simulator.fused_unavailable`` checks the device too."""
    code = sensor_code(sensor)
    if code is None:
        return f"the fused kernel knows the bearing, front_back, dir_omni and rss sensors, got {type(sensor).__name__}"
    if code in ANTENNA_SENSORS:
        for pattern in (sensor.pattern, sensor.filter_pattern):
            angle = _off_grid(pattern)
            if angle is not None:
                return (
                    f"the fused kernel reads gain patterns on a {1 / TABLE_STEPS_PER_DEG:g} degree grid; "
                    f"{pattern.name} has a row at {angle} degrees"
                )
    if params.filter.n_particles >= MAX_PARTICLES:
        return f"the fused kernel supports fewer than {MAX_PARTICLES} particles"
    return None


def pack_params(params: SimParams, sensor: Sensor) -> tuple[np.ndarray, np.ndarray]:
    """``(fp float32, ip [len(IP)] int64)`` for ``params`` and a supported ``sensor``: ``fp`` is
    ``[len(FP)]``, with an antenna sensor's two gain tables after it (``TRUE_TABLE``, ``FILTER_TABLE``)."""
    reason = unsupported_reason(params, sensor)
    if reason is not None:
        raise ValueError(reason)
    filt, code = params.filter, sensor_code(sensor)
    antenna = {FP.ANT_OFFSET: 0.0, FP.ANT_EXP_TRUE: 0.0, FP.ANT_EXP_FILTER: 0.0, FP.ANT_D0: 1.0}
    if code == SENSOR_BEARING:
        c_a, c_b, c_m, bound = sensor.half_inv_var, 0.0, sensor.sigma_rad, 0.0
    elif code == SENSOR_FRONT_BACK:
        c_a, c_b, c_m = sensor.log_right, sensor.log_wrong, sensor.p_correct
        bound = c_a
    elif code == SENSOR_DIR_OMNI:  # loglik -c_a (z - expected)^2, at most 0
        c_a, c_b, c_m, bound = 0.5 / sensor.filter_noise_db**2, 0.0, sensor.noise_db, 0.0
        antenna[FP.ANT_OFFSET] = -sensor.omni_gain_dbi
    else:
        p = sensor.params
        c_a, c_b, c_m, bound = 0.5 / sensor.filter_shadowing_db**2, 0.0, p["shadowing_db"], 0.0
        antenna.update(
            {
                FP.ANT_OFFSET: p["tx_power_dbm"] - p["ref_loss_db"],
                FP.ANT_EXP_TRUE: 10.0 * p["path_loss_exponent"],
                FP.ANT_EXP_FILTER: 10.0 * sensor.filter_exponent,
                FP.ANT_D0: p["ref_distance_m"],
            }
        )
    n, bins, obins = filt.n_particles, params.bins, params.obs_bins
    l1, l2, l3 = params.reward_weights
    values = {
        FP.DT_S: filt.dt_s,
        FP.DOMAIN_SIZE_M: filt.domain_size_m,
        FP.POS_NOISE_M: filt.pos_noise_m,
        FP.VEL_NOISE_MPS: filt.vel_noise_mps,
        FP.LOGLIK_A: c_a,
        FP.LOGLIK_B: c_b,
        FP.MEASURE_NOISE: c_m,
        FP.MAX_TURN_RAD: -1.0 if params.max_turn_rad is None else params.max_turn_rad,
        FP.BIN_SCALE: bins / filt.domain_size_m,
        FP.OBS_BIN_SCALE: obins / filt.domain_size_m,
        FP.SPEED_MAX_MPS: filt.speed_max_mps,
        FP.INJECT_FRACTION: filt.inject_fraction,
        FP.SAFE_DISTANCE_SQ: params.safe_distance_m**2,
        FP.INV_LOG_CELLS: 1.0 / math.log(bins**2),
        FP.ESS_THRESHOLD: (filt.ess_fraction or 0.0) * n,
        FP.INV_POOL: 1.0 / (bins // obins),
        FP.LOGLIK_BOUND: bound,
        FP.INV_DIAGONAL: 1.0 / (filt.domain_size_m * math.sqrt(2.0)),
        FP.LAMBDA_ENTROPY: l1,
        FP.LAMBDA_TRACKING: l2,
        FP.LAMBDA_COLLISION: l3,
        FP.INV_DOMAIN_SIZE: 1.0 / filt.domain_size_m,
        **antenna,
    }
    flags = {
        IP.BINS: bins,
        IP.OBS_BINS: obins,
        IP.SEPARATE_OBS: bins % obins != 0,
        IP.SENSOR: code,
        IP.ESS: filt.ess_fraction is not None,
        IP.INJECT: filt.inject_fraction > 0.0,
    }
    tables = code in ANTENNA_SENSORS
    fp = np.zeros(FILTER_TABLE + TABLE_STEPS + 1 if tables else len(FP), dtype=np.float32)
    for index, value in values.items():
        fp[index] = value
    if tables:
        fp[TRUE_TABLE:FILTER_TABLE] = gain_table(sensor.pattern)
        fp[FILTER_TABLE:] = gain_table(sensor.filter_pattern)
    ip = np.zeros(len(IP), dtype=np.int64)
    for index, value in flags.items():
        ip[index] = value
    return fp, ip


def as_numpy(t: torch.Tensor) -> np.ndarray:
    """A C-contiguous float32 numpy view (or copy) of a CPU tensor."""
    if t.dtype != torch.float32:
        t = t.to(torch.float32)
    view = t.detach().numpy()
    # One memory layout only: every other layout would compile the kernel once more.
    return view if view.flags.c_contiguous else np.ascontiguousarray(view)
