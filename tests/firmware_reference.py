"""A plain-Python transcription of the Crazyflie firmware's rate loop, mixer and thrust maps, from its C source.

Written from bitcraze/crazyflie-firmware at commit 2a18fc299d7b48cf094d26c38a79f33dec64b5d7, line by line, as
the reference the compiled actuators (quadcopter_env/actuators/ctbr.py, actuator_pwm.py) are tested against:

- ``src/utils/src/pid.c``: ``pidInit``, ``pidReset``, ``pidSetIntegralLimit``, ``pidUpdate``;
- ``src/modules/src/controller/attitude_pid_controller.c``: ``saturateSignedInt16``,
  ``attitudeControllerCorrectRatePID``;
- ``src/modules/src/controller/controller_pid.c``: the rate-mode path of ``controllerPid`` (gyro y negated,
  yaw output negated, thrust 0 resets);
- ``src/modules/src/power_distribution_quadrotor.c``: ``powerDistributionLegacy``, ``powerDistributionCap``;
- ``src/drivers/src/motors.c``: ``motorsCompensateBatteryVoltage`` (thrust = c / 65535 * THRUST_MAX);
- ``src/platform/interface/platform_defaults_cf2.h``: the gains and thrust limits, typed in again here;
- ``docs/functional-areas/pwm-to-thrust.md``: the 2015 table.

It computes in Python floats (float64) where the firmware has float32.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

# platform_defaults_cf2.h
PID_ROLL_RATE_KP, PID_ROLL_RATE_KI, PID_ROLL_RATE_KD, PID_ROLL_RATE_KFF = 250.0, 500.0, 2.5, 0.0
PID_ROLL_RATE_INTEGRATION_LIMIT = 33.3
PID_PITCH_RATE_KP, PID_PITCH_RATE_KI, PID_PITCH_RATE_KD, PID_PITCH_RATE_KFF = 250.0, 500.0, 2.5, 0.0
PID_PITCH_RATE_INTEGRATION_LIMIT = 33.3
PID_YAW_RATE_KP, PID_YAW_RATE_KI, PID_YAW_RATE_KD, PID_YAW_RATE_KFF = 120.0, 16.7, 0.0, 0.0
PID_YAW_RATE_INTEGRATION_LIMIT = 166.7
THRUST_MIN = 0.012817578393224994  # N per motor (CONFIG_ENABLE_THRUST_BAT_COMPENSATED, CRAZYFLIE_21_PLUS)
THRUST_MAX = 0.12
# pid.h
DEFAULT_PID_INTEGRATION_LIMIT = 5000.0
DEFAULT_PID_OUTPUT_LIMIT = 0.0
# stabilizer_types.h: ATTITUDE_RATE RATE_500_HZ; controller_pid.c: ATTITUDE_UPDATE_DT (1 / ATTITUDE_RATE)
ATTITUDE_UPDATE_DT = 1.0 / 500.0
INT16_MAX = 32767
UINT16_MAX = 65535

# pwm-to-thrust.md, "Old measurements (2015)": (PWM %, thrust in g of the whole vehicle)
TABLE_2015 = [
    (0, 0.0), (6.25, 1.6), (12.5, 4.8), (18.75, 7.9), (25, 10.9), (31.25, 13.9), (37.5, 17.3), (43.25, 21.0),
    (50, 24.4), (56.25, 28.6), (62.5, 32.8), (68.75, 37.3), (75, 41.7), (81.25, 46.0), (87.5, 51.9),
    (93.75, 57.9),
]  # fmt: skip


def constrain(value: float, low: float, high: float) -> float:  # num.c
    return min(high, max(low, value))


@dataclass
class PidObject:
    kp: float
    ki: float
    kd: float
    kff: float
    dt: float = ATTITUDE_UPDATE_DT
    desired: float = 0.0
    error: float = 0.0
    prevMeasured: float = 0.0  # the C field names
    integ: float = 0.0
    deriv: float = 0.0
    iLimit: float = DEFAULT_PID_INTEGRATION_LIMIT
    outputLimit: float = DEFAULT_PID_OUTPUT_LIMIT


def pid_update(pid: PidObject, measured: float) -> float:
    """pidUpdate(pid, measured, isYawAngle=false), the D filter off (ATTITUDE_RATE_LPF_ENABLE false)."""
    output = 0.0
    pid.error = pid.desired - measured
    output += pid.kp * pid.error
    delta = -(measured - pid.prevMeasured)
    pid.deriv = delta / pid.dt
    if math.isnan(pid.deriv):
        pid.deriv = 0.0
    output += pid.kd * pid.deriv
    pid.integ += pid.error * pid.dt
    if pid.iLimit != 0:
        pid.integ = constrain(pid.integ, -pid.iLimit, pid.iLimit)
    output += pid.ki * pid.integ
    output += pid.kff * pid.desired
    if pid.outputLimit != 0:
        output = constrain(output, -pid.outputLimit, pid.outputLimit)
    pid.prevMeasured = measured
    return output


def pid_reset(pid: PidObject, actual: float) -> None:
    pid.error = 0.0
    pid.prevMeasured = actual
    pid.integ = 0.0
    pid.deriv = 0.0


def saturate_signed_int16(value: float) -> int:
    if value > INT16_MAX:
        return INT16_MAX
    if value < -INT16_MAX:
        return -INT16_MAX
    return int(value)  # the C cast truncates toward zero, as int() does


class RateController:
    """attitudeControllerInit's rate PIDs and controllerPid's rate-mode path, one call per 2 ms tick."""

    def __init__(self) -> None:
        self.roll = PidObject(PID_ROLL_RATE_KP, PID_ROLL_RATE_KI, PID_ROLL_RATE_KD, PID_ROLL_RATE_KFF)
        self.pitch = PidObject(PID_PITCH_RATE_KP, PID_PITCH_RATE_KI, PID_PITCH_RATE_KD, PID_PITCH_RATE_KFF)
        self.yaw = PidObject(PID_YAW_RATE_KP, PID_YAW_RATE_KI, PID_YAW_RATE_KD, PID_YAW_RATE_KFF)
        self.roll.iLimit = PID_ROLL_RATE_INTEGRATION_LIMIT
        self.pitch.iLimit = PID_PITCH_RATE_INTEGRATION_LIMIT
        self.yaw.iLimit = PID_YAW_RATE_INTEGRATION_LIMIT

    def reset(self) -> None:  # attitudeControllerResetAllPID: the rate PIDs reset to 0
        for pid in (self.roll, self.pitch, self.yaw):
            pid_reset(pid, 0.0)

    def tick(
        self, thrust: float, rate_desired: tuple[float, float, float], gyro_dps: tuple[float, float, float]
    ) -> tuple[float, int, int, int]:
        """``control``'s (thrust, roll, pitch, yaw) of one tick: rate setpoints in the firmware's controller frame
        (its pitch), the gyro in the body frame (x forward, y left, z up), deg/s."""
        self.roll.desired = rate_desired[0]
        roll = saturate_signed_int16(pid_update(self.roll, gyro_dps[0]))
        self.pitch.desired = rate_desired[1]
        pitch = saturate_signed_int16(pid_update(self.pitch, -gyro_dps[1]))
        self.yaw.desired = rate_desired[2]
        yaw = saturate_signed_int16(pid_update(self.yaw, gyro_dps[2]))
        yaw = -yaw  # control->yaw = -control->yaw
        if thrust == 0:
            self.reset()  # controllerPidReinitialize
            return 0.0, 0, 0, 0
        return thrust, roll, pitch, yaw


def power_distribution_legacy(thrust: float, roll: int, pitch: int, yaw: int) -> list[int]:
    r = int(roll / 2.0)  # int16_t r = control->roll / 2.0f
    p = int(pitch / 2.0)
    return [
        int(thrust - r + p + yaw),  # m1 (int32 from float: truncated)
        int(thrust - r - p - yaw),  # m2
        int(thrust + r - p + yaw),  # m3
        int(thrust + r + p - yaw),  # m4
    ]


def power_distribution_cap(uncapped: list[int], idle_thrust: int = 0) -> list[int]:
    highest = 0
    for thrust in uncapped:
        if thrust > highest:
            highest = thrust
    reduction = highest - UINT16_MAX if highest > UINT16_MAX else 0
    return [max(idle_thrust, thrust - reduction) for thrust in uncapped]


def compensated_thrust_N(command: int) -> float:
    """The thrust motorsCompensateBatteryVoltage aims at for ``command``: 0 below THRUST_MIN."""
    thrust = command / 65535.0 * THRUST_MAX
    return 0.0 if thrust < THRUST_MIN else thrust


def table_thrust_per_motor_N(pwm_percent: float) -> float:
    """The 2015 table's thrust per motor (N) at a PWM percentage, linear between its rows."""
    rows = TABLE_2015
    for (p0, g0), (p1, g1) in itertools.pairwise(rows):
        if pwm_percent <= p1 or (p1, g1) == rows[-1]:
            grams = g0 + (pwm_percent - p0) * (g1 - g0) / (p1 - p0)
            return grams / 4.0 * 9.80665e-3
    raise AssertionError("unreachable")


def foerster_thrust_N(pwm: float) -> float:
    """Förster 2015, one motor: f = 2.130295e-11 u^2 + 1.032633e-6 u + 5.48456e-4 (N), u in [0, 65535]."""
    return 2.130295e-11 * pwm * pwm + 1.032633e-6 * pwm + 5.48456e-4
