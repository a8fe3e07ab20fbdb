"""The observation pipeline of one vehicle: measurement (each mode, its noise), delay, integral, history.

Every function reads the env-wide options row (``O_*``) and writes the vehicle's row (``V_*``) and its
observation, whose blocks :func:`quadcopter_env.layout.observation_layout` declares; the compiled step
(:mod:`quadcopter_env.engine.simulator`) says where in the observation each block goes. The ICM-20948 itself
(registers, bytes) is :mod:`quadcopter_env.sim.sensors`; the ``"imu"`` mode measures the same quantities here.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from quadcopter_env.layout import (
    MEASUREMENTS,
    O_ACCEL_LSB,
    O_ACCEL_SIGMA,
    O_CONTROL_DT,
    O_DELAY,
    O_GYRO_LSB,
    O_GYRO_SIGMA,
    O_HISTORY,
    O_INTEGRAL_BOUND,
    O_INTEGRAL_RADIUS,
    O_MEASURE_SIZE,
    O_MODE,
    O_NOISE,
    O_NOISE_ORI,
    O_NOISE_POS,
    O_NOISE_RATE,
    O_NOISE_VEL,
    P_G,
    P_K,
    P_MASS,
    P_WMAX,
    P_WMIN,
    POSITION_ERROR_FROM_END,
    V_DIST,
    V_HIST_POS,
    V_INTEGRAL,
    V_MOTOR,
    V_RING_POS,
)
from quadcopter_env.physics.rotations import euler_from_quat_s, euler_rates_from_body_rates_s
from quadcopter_env.sim.draws import gauss_pair_s

_DEG_PER_RAD = 180.0 / math.pi  # as quadcopter_env.sim.sensors
# Where each mode's measurement puts the position error (then the velocity).
_EULER_POS = MEASUREMENTS["euler"].offset("position_error_m")
_ROTMAT_POS = MEASUREMENTS["rotation_matrix"].offset("position_error_m")
_IMU_POS = MEASUREMENTS["imu"].offset("position_error_m")


@njit(cache=True, inline="always")
def _quantized_s(value: float, lsb: float) -> float:
    """``value`` through an int16 register of ``lsb`` counts per unit: rounded (ties away from 0), clamped."""
    scaled = value * lsb
    t = math.trunc(scaled)
    counts = t + math.copysign(1.0, scaled) if abs(scaled - t) == 0.5 else np.rint(scaled)
    return min(32767.0, max(-32768.0, counts)) / lsb


@njit(cache=True, inline="always")
def observe_s(x: np.ndarray, target: np.ndarray, obs: np.ndarray) -> float:
    """Write the 12-value Euler measurement of state ``x`` relative to the reference ``target`` into ``obs``
    (:data:`~quadcopter_env.layout.MEASUREMENTS` ``["euler"]``); return the yaw ``c`` (rad) in float64, for the
    reward."""
    a, b, c = euler_from_quat_s(x[6], x[7], x[8], x[9])
    da, db, dc = euler_rates_from_body_rates_s(a, b, c, x[10], x[11], x[12])
    obs[0], obs[1], obs[2] = a, b, c
    obs[3], obs[4], obs[5] = da, db, dc
    obs[6], obs[7], obs[8] = x[0] - target[0], x[1] - target[1], x[2] - target[2]
    obs[9], obs[10], obs[11] = x[3], x[4], x[5]
    return c


@njit(cache=True, inline="always")
def tilt_s(x: np.ndarray) -> float:
    """Angle (rad) between c_z and n_z: ``acos(R22)``."""
    return math.acos(min(1.0, max(-1.0, 1.0 - 2.0 * (x[7] * x[7] + x[8] * x[8]))))


@njit(cache=True, _nrt=False)
def measure_s(
    x: np.ndarray,
    target: np.ndarray,
    v: np.ndarray,
    options: np.ndarray,
    next_double: Any,
    rng_state: Any,
    out: np.ndarray,
) -> None:
    """Write one measurement of the true state ``x`` (mode and noise of ``options``) into ``out``."""
    mode, noisy = options[O_MODE], options[O_NOISE] != 0.0
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    if mode == 0.0:
        observe_s(x, target, out)
        first, n_ori, n_rate = _EULER_POS, 3, 3
    elif mode == 1.0:
        out[0] = 1.0 - 2.0 * (qy * qy + qz * qz)
        out[1] = 2.0 * (qx * qy - qw * qz)
        out[2] = 2.0 * (qx * qz + qw * qy)
        out[3] = 2.0 * (qx * qy + qw * qz)
        out[4] = 1.0 - 2.0 * (qx * qx + qz * qz)
        out[5] = 2.0 * (qy * qz - qw * qx)
        out[6] = 2.0 * (qx * qz - qw * qy)
        out[7] = 2.0 * (qy * qz + qw * qx)
        out[8] = 1.0 - 2.0 * (qx * qx + qy * qy)
        out[9], out[10], out[11] = x[10], x[11], x[12]
        for j in range(3):
            out[_ROTMAT_POS + j] = x[j] - target[j]
            out[_ROTMAT_POS + 3 + j] = x[3 + j]
        first, n_ori, n_rate = _ROTMAT_POS, 9, 3
    else:
        # Accelerometer: f_C = (0, 0, T/m) + R_NC^T F / m in this drag-free model; gyro: w_C. Both pass
        # the sensor's noise (g, dps) and int16 registers, reported in m/s^2 and rad/s.
        u = 0.0
        for j in range(4):
            w = min(v[P_WMAX], max(v[P_WMIN], v[V_MOTOR + j]))
            u += w * w
        m, g = v[P_MASS], v[P_G]
        fx, fy, fz = v[V_DIST] / m, v[V_DIST + 1] / m, v[V_DIST + 2] / m
        acc = (
            (1.0 - 2.0 * (qy * qy + qz * qz)) * fx + 2.0 * (qx * qy + qw * qz) * fy + 2.0 * (qx * qz - qw * qy) * fz,
            2.0 * (qx * qy - qw * qz) * fx + (1.0 - 2.0 * (qx * qx + qz * qz)) * fy + 2.0 * (qy * qz + qw * qx) * fz,
            v[P_K] * u / m
            + 2.0 * (qx * qz + qw * qy) * fx
            + 2.0 * (qy * qz - qw * qx) * fy
            + (1.0 - 2.0 * (qx * qx + qy * qy)) * fz,
        )
        a_lsb, a_sigma = options[O_ACCEL_LSB], options[O_ACCEL_SIGMA]
        g_lsb, g_sigma = options[O_GYRO_LSB], options[O_GYRO_SIGMA]
        n0 = n1 = n2 = n3 = n4 = n5 = 0.0
        if a_sigma > 0.0 or g_sigma > 0.0:
            n0, n1 = gauss_pair_s(next_double, rng_state)
            n2, n3 = gauss_pair_s(next_double, rng_state)
            n4, n5 = gauss_pair_s(next_double, rng_state)
        out[0] = _quantized_s(acc[0] / g + a_sigma * n0, a_lsb) * g
        out[1] = _quantized_s(acc[1] / g + a_sigma * n1, a_lsb) * g
        out[2] = _quantized_s(acc[2] / g + a_sigma * n2, a_lsb) * g
        out[3] = _quantized_s(x[10] * _DEG_PER_RAD + g_sigma * n3, g_lsb) / _DEG_PER_RAD
        out[4] = _quantized_s(x[11] * _DEG_PER_RAD + g_sigma * n4, g_lsb) / _DEG_PER_RAD
        out[5] = _quantized_s(x[12] * _DEG_PER_RAD + g_sigma * n5, g_lsb) / _DEG_PER_RAD
        for j in range(3):
            out[_IMU_POS + j] = x[j] - target[j]
            out[_IMU_POS + 3 + j] = x[3 + j]
        first, n_ori, n_rate = _IMU_POS, 0, 0
    if noisy:
        # Entry order: orientation, angular velocity, position, velocity (the layout of every mode), one
        # normal each, drawn in pairs.
        start = first - n_ori - n_rate
        spare = 0.0
        for j in range(start, first + 6):
            if (j - start) % 2 == 0:
                z, spare = gauss_pair_s(next_double, rng_state)
            else:
                z = spare
            if j < n_ori:
                sigma = options[O_NOISE_ORI]
            elif j < first:
                sigma = options[O_NOISE_RATE]
            elif j < first + 3:
                sigma = options[O_NOISE_POS]
            else:
                sigma = options[O_NOISE_VEL]
            out[j] += sigma * z


@njit(cache=True, _nrt=False)
def observe_delayed_s(
    x: np.ndarray,
    target: np.ndarray,
    v: np.ndarray,
    options: np.ndarray,
    next_double: Any,
    rng_state: Any,
    obs: np.ndarray,
    start: bool,
    ring: int,
) -> None:
    """Measure, push the measurement into the delay ring (from column ``ring`` of ``v``), and write the
    delayed one into ``obs``.

    At the start of an episode (``start``) every ring slot holds the first measurement.
    """
    size, slots = int(options[O_MEASURE_SIZE]), int(options[O_DELAY]) + 1
    pos = 0 if start else (int(v[V_RING_POS]) + 1) % slots
    v[V_RING_POS] = pos
    newest = ring + pos * size
    measure_s(x, target, v, options, next_double, rng_state, v[newest : newest + size])
    if start:
        for slot in range(slots):
            for j in range(size):
                v[ring + slot * size + j] = v[newest + j]
    oldest = ring + ((pos + 1) % slots) * size
    for j in range(size):
        obs[j] = v[oldest + j]


@njit(cache=True, _nrt=False)
def integrate_error_s(v: np.ndarray, options: np.ndarray, obs: np.ndarray, start: bool, at: int) -> None:
    """Add the observed position error times the control period to the vehicle's integral (each axis
    clipped to the bound: anti-windup; 0 at the start) and write it at entry ``at`` of ``obs``. Beyond the
    radius (the observed error's norm) the integral holds its value: conditional integration.

    It integrates what the policy observes (after noise and delay, as a float32 observation), as a
    vehicle's firmware would from its state estimate.
    """
    bound = options[O_INTEGRAL_BOUND]
    if bound == 0.0:
        return
    size, dt, radius = int(options[O_MEASURE_SIZE]), options[O_CONTROL_DT], options[O_INTEGRAL_RADIUS]
    error = size - POSITION_ERROR_FROM_END  # as far from the measurement's end in every mode
    adds = True
    if radius != math.inf:  # without the option (inf) the distance decides nothing
        distance_sq = 0.0
        for j in range(3):
            distance_sq += float(obs[error + j]) * float(obs[error + j])
        adds = distance_sq <= radius * radius
    for j in range(3):
        if start:
            total = 0.0
        elif adds:
            total = min(bound, max(-bound, v[V_INTEGRAL + j] + obs[error + j] * dt))
        else:
            total = v[V_INTEGRAL + j]
        v[V_INTEGRAL + j] = total
        obs[at + j] = total


@njit(cache=True, _nrt=False)
def push_history_s(
    v: np.ndarray,
    options: np.ndarray,
    obs: np.ndarray,
    action: np.ndarray,
    hover: np.ndarray,
    start: bool,
    ring: int,
    at: int,
) -> None:
    """Push ``action`` into the history ring (after the delay ring from column ``ring`` of ``v``) and copy
    the history, oldest first, to entry ``at`` of ``obs``. At the start, every action holds the hover
    action ``hover`` (``(4,)``, per entry): the motors start at the hover speed, so does the history.

    The ring holds float32, as the observation does (two per float64 column of the row): the same values,
    half the memory, and the copy runs over two contiguous spans.
    """
    size, history = int(options[O_MEASURE_SIZE]), int(options[O_HISTORY])
    if history == 0:
        return
    width = action.shape[0]
    f32 = v.view(np.float32)
    hist = 2 * (ring + (int(options[O_DELAY]) + 1) * size)  # in float32 entries
    pos = 0 if start else (int(v[V_HIST_POS]) + 1) % history
    v[V_HIST_POS] = pos
    first, last = (0, history) if start else (pos, pos + 1)
    for k in range(first, last):
        slot = hist + width * k
        for j in range(width):
            f32[slot + j] = hover[j] if start else action[j]
    split = hist + width * (pos + 1)
    end = hist + width * history
    out = at
    for j in range(split, end):  # the oldest actions, then the newest
        obs[out] = f32[j]
        out += 1
    for j in range(hist, split):
        obs[out] = f32[j]
        out += 1
