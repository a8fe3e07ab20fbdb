"""The Crazyflie's command path from the radio to the rotors, as the ``pwm`` and ``ctbr`` actuators model it.

Every constant comes from the Bitcraze firmware (github.com/bitcraze/crazyflie-firmware, the snapshot at
commit :data:`FIRMWARE_COMMIT`; the rate controller's files last changed in commit 121e3d0, 2026-04-07) or from
the firmware's documentation page ``docs/functional-areas/pwm-to-thrust.md``:

=================================  ======================================================================
constant                           source
=================================  ======================================================================
:data:`RATE_KP`, ``_KI``, ``_KD``  ``platform_defaults_cf2.h`` ``PID_{ROLL,PITCH,YAW}_RATE_K{P,I,D}``
:data:`RATE_INTEGRATION_LIMIT`     ``platform_defaults_cf2.h`` ``PID_*_RATE_INTEGRATION_LIMIT``
no output limit, no D filter       ``pid.h`` ``DEFAULT_PID_OUTPUT_LIMIT 0.0``; ``platform_defaults.h``
                                   ``ATTITUDE_RATE_LPF_ENABLE false``
:data:`RATE_LOOP_HZ`               ``stabilizer_types.h`` ``ATTITUDE_RATE RATE_500_HZ``
:data:`INT16_LIMIT`                ``attitude_pid_controller.c`` ``saturateSignedInt16`` (+-``INT16_MAX``)
:data:`THRUST_MAX_N`, ``_MIN_N``   ``platform_defaults_cf2.h``, battery compensation on (the ``Kconfig``
                                   default), Crazyflie 2.1+ propellers (its default case)
:data:`MAX_RATE_DPS`               ``crtp_commander_generic.c`` ``s_CppmEmu{Roll,Pitch,Yaw}MaxRateDps``
:data:`PWM_TABLE`                  ``pwm-to-thrust.md``, "Old measurements (2015)": thrust of the whole
                                   Crazyflie 2.0 against PWM, 16 steps
:data:`GYRO_LPF_CUTOFF_HZ`,        ``sensors_bmi088_bmp3xx.c`` (Crazyflie 2.1) lines 140 and 546 and
:data:`GYRO_LPF_SAMPLE_HZ`         ``sensors_mpu9250_lps25h.c`` (2.0) lines 132 and 399: ``GYRO_LPF_CUTOFF_FREQ 80``,
                                   ``lpf2pInit(&gyroLpf[i], 1000, ...)``; every gyro sample of the 1000 Hz
                                   sensor task goes through it (lines 330, 338) before the controller reads it
:func:`lpf2p_coefficients`,        ``utils/src/filter.c`` ``lpf2pSetCutoffFreq``, ``lpf2pApply``, ``lpf2pReset``:
:func:`lpf2p_apply_s`              a second-order Butterworth low-pass (bilinear, cut-off pre-warped)
:data:`RPYT_MIN_THRUST`,           ``crtp_commander_rpyt.c`` lines 38-39 and 135-139 (the legacy setpoint packet,
:data:`RPYT_MAX_THRUST`            cflib's ``send_setpoint``): a thrust below ``MIN_THRUST`` is 0, above it
                                   ``fminf(thrust, MAX_THRUST)``; the generic commander's packets do not limit it
=================================  ======================================================================

The rate gains and limits are those of every release since 2018.01 at least (in ``pid.h`` until 2022.09);
release 2016.02 had roll/pitch rate Kp 70, Ki 0, Kd 0. The firmware computes in float32; these functions
compute the same operations in float64 (and the integer conversions the C code makes: truncation toward
zero), so they follow it to float32 rounding.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

FIRMWARE_COMMIT = "2a18fc299d7b48cf094d26c38a79f33dec64b5d7"

#: Rate PID gains per axis (roll, pitch, yaw) of the firmware's controller frame (deg/s in, int16 counts out).
RATE_KP = (250.0, 250.0, 120.0)
RATE_KI = (500.0, 500.0, 16.7)
RATE_KD = (2.5, 2.5, 0.0)
#: Bound of each rate PID's integral (deg); pidUpdate clamps it unless it is 0.
RATE_INTEGRATION_LIMIT = (33.3, 33.3, 166.7)
#: The attitude-rate loop's rate (Hz) and period (s).
RATE_LOOP_HZ = 500.0
RATE_DT_S = 1.0 / RATE_LOOP_HZ
#: saturateSignedInt16 clamps to +-INT16_MAX (not INT16_MIN, so that the value can be negated).
INT16_LIMIT = 32767.0
#: Largest motor command (UINT16_MAX).
UINT16_MAX = 65535.0
#: Thrust per motor (N) of the full command, and the least the battery compensation produces (below it the
#: motor is off): ``motorsCompensateBatteryVoltage`` maps a command c to c / 65535 * THRUST_MAX.
THRUST_MAX_N = 0.12
THRUST_MIN_N = 0.012817578393224994
#: The firmware's largest rate setpoints of its rate mode (deg/s): roll, pitch, yaw.
MAX_RATE_DPS = (720.0, 720.0, 400.0)
#: The gyro's low-pass filter in the sensor drivers: its cut-off (Hz) and the rate of the samples it filters (Hz).
GYRO_LPF_CUTOFF_HZ = 80.0
GYRO_LPF_SAMPLE_HZ = 1000.0
#: Gyro samples the filter takes per tick of the rate loop (1000 Hz / 500 Hz).
GYRO_SAMPLES_PER_TICK = 2
#: The legacy RPYT setpoint's thrust: below MIN_THRUST the motors stop, above MAX_THRUST it is cut (counts).
RPYT_MIN_THRUST = 1000.0
RPYT_MAX_THRUST = 60000.0
#: Standard gravity (m/s^2): the table's grams of thrust to newtons.
GRAM_FORCE_N = 9.80665e-3

#: Bitcraze's 2015 measurement (pwm-to-thrust.md): PWM (% of 65535) and the thrust of all four motors (g).
PWM_TABLE = (
    (0.0, 0.0), (6.25, 1.6), (12.5, 4.8), (18.75, 7.9), (25.0, 10.9), (31.25, 13.9), (37.5, 17.3),
    (43.25, 21.0), (50.0, 24.4), (56.25, 28.6), (62.5, 32.8), (68.75, 37.3), (75.0, 41.7), (81.25, 46.0),
    (87.5, 51.9), (93.75, 57.9),
)  # fmt: skip
#: The table as the curve's nodes: PWM command (counts) and thrust per motor (N); piecewise linear between
#: them and, from 93.75 % to 100 %, along the last segment.
PWM_NODES = np.array([p / 100.0 * UINT16_MAX for p, _ in PWM_TABLE])
THRUST_NODES_N = np.array([g / 4.0 * GRAM_FORCE_N for _, g in PWM_TABLE])
_NODES = len(PWM_TABLE)
#: Thrust per motor (N) at the full command, on the extrapolated last segment.
PWM_THRUST_MAX_N = float(
    THRUST_NODES_N[-1]
    + (UINT16_MAX - PWM_NODES[-1]) * (THRUST_NODES_N[-1] - THRUST_NODES_N[-2]) / (PWM_NODES[-1] - PWM_NODES[-2])
)


#: One LiPo cell's nominal voltage (V): the ``pwm`` actuator's battery on a stand curve unless
#: ``battery_voltage_v`` is given, and the voltage at which quadcopter_env.real.identify sets ``omega_max``.
BATTERY_NOMINAL_V = 3.7


@njit(cache=True, inline="always")
def stand_speed_s(pwm: float, battery_v: float, c0: float, c1: float, c2: float) -> float:
    """Steady rotor speed (rad/s) of the command ``pwm`` (counts) on a stand curve: ``c0 + c1 V_m + c2 V_m^2``,
    ``V_m = pwm / 65535 * battery_v`` (V)."""
    vm = pwm / UINT16_MAX * battery_v
    return c0 + c1 * vm + c2 * vm * vm


@njit(cache=True, inline="always")
def stand_pwm_of_speed_s(omega: float, battery_v: float, c0: float, c1: float, c2: float) -> float:
    """The command (counts, not rounded) whose :func:`stand_speed_s` is ``omega`` (rad/s), clipped to [0, 65535]."""
    rise = omega - c0
    if rise <= 0.0:
        return 0.0
    # The root of c2 V^2 + c1 V = rise in the form without cancellation (it also holds for c2 = 0).
    vm = 2.0 * rise / (c1 + math.sqrt(max(0.0, c1 * c1 + 4.0 * c2 * rise)))
    return min(UINT16_MAX, vm / battery_v * UINT16_MAX)


@njit(cache=True, inline="always")
def pwm_thrust_s(pwm: float) -> float:
    """Thrust of one motor (N) at the command ``pwm`` in [0, 65535]: :data:`PWM_TABLE` interpolated."""
    k = 1
    while k < _NODES - 1 and pwm > PWM_NODES[k]:
        k += 1
    u0, u1 = PWM_NODES[k - 1], PWM_NODES[k]
    f0, f1 = THRUST_NODES_N[k - 1], THRUST_NODES_N[k]
    return f0 + (pwm - u0) * (f1 - f0) / (u1 - u0)


@njit(cache=True, inline="always")
def pwm_of_thrust_s(thrust_N: float) -> float:
    """The command (counts, not rounded) of :func:`pwm_thrust_s` that gives ``thrust_N`` (N), clipped to [0, 65535]."""
    if thrust_N <= 0.0:
        return 0.0
    k = 1
    while k < _NODES - 1 and thrust_N > THRUST_NODES_N[k]:
        k += 1
    u0, u1 = PWM_NODES[k - 1], PWM_NODES[k]
    f0, f1 = THRUST_NODES_N[k - 1], THRUST_NODES_N[k]
    return min(UINT16_MAX, u0 + (thrust_N - f0) * (u1 - u0) / (f1 - f0))


def lpf2p_coefficients(sample_hz: float, cutoff_hz: float) -> tuple[float, float, float, float, float]:
    """lpf2pSetCutoffFreq: the filter's ``(a1, a2, b0, b1, b2)`` of ``y = b0 d0 + b1 d1 + b2 d2``,
    ``d0 = x - a1 d1 - a2 d2`` (float64 of the firmware's float32 formula)."""
    ohm = math.tan(math.pi / (sample_hz / cutoff_hz))
    c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
    b0 = ohm * ohm / c
    a1 = 2.0 * (ohm * ohm - 1.0) / c
    a2 = (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c
    return a1, a2, b0, 2.0 * b0, b0


@njit(cache=True, inline="always")
def lpf2p_apply_s(coefficients: np.ndarray, delay: np.ndarray, sample: float) -> float:
    """lpf2pApply: one sample through the filter of ``coefficients`` (a1, a2, b0, b1, b2); ``delay`` (its two
    delay elements) is updated. A non-finite internal value restarts from the sample, as the firmware's."""
    a1, a2, b0, b1, b2 = coefficients[0], coefficients[1], coefficients[2], coefficients[3], coefficients[4]
    d0 = sample - delay[0] * a1 - delay[1] * a2
    if not math.isfinite(d0):
        d0 = sample
    output = d0 * b0 + delay[0] * b1 + delay[1] * b2
    delay[1] = delay[0]
    delay[0] = d0
    return output


@njit(cache=True, inline="always")
def lpf2p_reset_s(coefficients: np.ndarray, delay: np.ndarray, sample: float) -> float:
    """lpf2pReset: the filter at rest at ``sample`` (its steady state), then :func:`lpf2p_apply_s` of it."""
    value = sample / (coefficients[2] + coefficients[3] + coefficients[4])
    delay[0] = value
    delay[1] = value
    return lpf2p_apply_s(coefficients, delay, sample)


@njit(cache=True, inline="always")
def command_counts_s(action: float) -> float:
    """The uint16 command of an action in [-1, 1]: ``(action + 1) / 2 * 65535``, rounded half up."""
    return math.floor(0.5 * (action + 1.0) * UINT16_MAX + 0.5)


@njit(cache=True, inline="always")
def saturate_int16_s(value: float) -> float:
    """saturateSignedInt16: clamp to +-32767, else truncate toward zero (the C cast)."""
    if value > INT16_LIMIT:
        return INT16_LIMIT
    if value < -INT16_LIMIT:
        return -INT16_LIMIT
    return float(math.trunc(value))


@njit(cache=True, inline="always")
def rate_pid_s(
    desired: float, measured: float, pid: np.ndarray, kp: float, ki: float, kd: float, i_limit: float
) -> float:
    """One pidUpdate of a rate PID (``pid``: its integral, then its previous measurement), not yaw-wrapped.

    P on the error, D on the negative change of the measurement (no derivative kick), unfiltered; the integral
    of the error clamped to +-``i_limit`` (unless 0); no feed-forward (KFF 0) and no output limit.
    """
    error = desired - measured
    output = kp * error
    deriv = -(measured - pid[1]) / RATE_DT_S
    if math.isnan(deriv):
        deriv = 0.0
    output += kd * deriv
    integ = pid[0] + error * RATE_DT_S
    if i_limit != 0.0:
        integ = min(i_limit, max(-i_limit, integ))
    pid[0] = integ
    output += ki * integ
    pid[1] = measured
    return output


@njit(cache=True, inline="always")
def mix_x_s(thrust: float, roll: float, pitch: float, yaw: float, motors: np.ndarray) -> None:
    """powerDistributionLegacy, then powerDistributionCap: the motor commands M1..M4 (counts) of the X layout.

    ``roll``, ``pitch``, ``yaw`` are the controller's int16 outputs (``yaw`` already negated, as controllerPid
    does). Each command is truncated to an integer; if the highest exceeds 65535, all are lowered by the
    excess (capping keeps the torque), then each is raised to 0 at least (idle thrust 0).
    """
    r, p = float(math.trunc(roll / 2.0)), float(math.trunc(pitch / 2.0))
    motors[0] = math.trunc(thrust - r + p + yaw)
    motors[1] = math.trunc(thrust - r - p - yaw)
    motors[2] = math.trunc(thrust + r - p + yaw)
    motors[3] = math.trunc(thrust + r + p - yaw)
    highest = max(0.0, motors[0], motors[1], motors[2], motors[3])
    reduction = highest - UINT16_MAX if highest > UINT16_MAX else 0.0
    for j in range(4):
        motors[j] = max(0.0, motors[j] - reduction)


@njit(cache=True, inline="always")
def compensated_thrust_s(command: float) -> float:
    """Thrust of one motor (N) of a command (counts) through the battery compensation: c / 65535 * THRUST_MAX,
    0 below THRUST_MIN (motorsCompensateBatteryVoltage; the battery assumed able to give it)."""
    thrust = command / UINT16_MAX * THRUST_MAX_N
    return 0.0 if thrust < THRUST_MIN_N else thrust


@njit(cache=True, inline="always")
def motor_speed_of_thrust_s(thrust_N: float, k_force: float, omega_min: float, omega_max: float) -> float:
    """The motor speed (rad/s) of the model that gives ``thrust_N`` (N): ``sqrt(F / k_force)``, clipped to the
    model's motor range (the model's own ``F = k_force omega^2``; its motor lag then follows the command)."""
    return min(omega_max, max(omega_min, math.sqrt(max(0.0, thrust_N) / k_force)))


def check_thrust_range(action: str, params, thrust_max_N: float, where: str) -> None:
    """Refuse, in one line, a model whose hover needs more thrust per motor than the Crazyflie's motors give."""
    hover_N = float(np.max(np.asarray(params.mass) * np.asarray(params.g) / 4.0))
    if hover_N >= thrust_max_N:
        raise ValueError(
            f"action={action!r} drives the Crazyflie 2.x motors ({where}: at most {thrust_max_N:.4g} N per motor), "
            f"but the model needs {hover_N:.4g} N per motor to hover: use a Crazyflie model (model='cf2x') or "
            "action='motor_speeds'"
        )
