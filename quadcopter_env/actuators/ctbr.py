"""The collective-thrust and body-rate actuator (``action="ctbr"``): the Crazyflie firmware's rate controller.

=====  =====================================================  ======================================
entry  meaning                                                action -1 .. 1
=====  =====================================================  ======================================
0      thrust command (counts), the setpoint's uint16 thrust  0 .. 65535, ``round((a + 1) / 2 * 65535)``
1      roll rate setpoint ``w_x`` (deg/s, frame C)            -720 .. 720
2      pitch rate setpoint ``w_y`` (deg/s, frame C)           -720 .. 720
3      yaw rate setpoint ``w_z`` (deg/s, frame C)             -400 .. 400
=====  =====================================================  ======================================

The rates are of frame C (``c_x`` forward, ``c_y`` left, ``c_z`` up; docs/model.md), so a positive pitch rate
lowers the nose; the firmware's own pitch setpoint is its negative (controller_pid.c negates the pitch gyro, and
a cflib rate setpoint carries the firmware's sign). The ranges are the firmware's rate-mode maxima
(:data:`~quadcopter_env.actuators.crazyflie_firmware.MAX_RATE_DPS`).

Every 2 ms, before each RK4 substep (so the env's RK4 step must be 2 ms: ``control_hz * substeps == 500``), the
rate loop runs as controllerPid does in rate mode: the three rate PIDs of attitude_pid_controller.c on the true
body rates (or, with ``gyro_lpf_hz``, on the firmware's low-pass-filtered gyro: below), each output saturated to
int16, the yaw output negated, the
X-layout mixing and capping of power_distribution_quadrotor.c, and the battery compensation of motors.c, taken as
ideal (a command c gives c / 65535 * 0.12 N, 0 below its minimum thrust; the cap acts on the commands). Each
motor's thrust becomes the model's motor speed of it (``F = k_force omega^2``, clipped), which the model's motor
lag follows. A thrust command of 0 stops the motors and resets the PIDs, as controllerPid does; every episode
begins with them reset (pidReset: integral 0, previous measurement 0).

The yaw is where the model departs from the firmware: in rate mode controllerPid integrates the yaw rate setpoint
into a yaw angle setpoint, and its yaw *attitude* PID (on the estimated yaw) sets the yaw rate PID's setpoint; here
the yaw rate setpoint goes to the yaw rate PID directly. Given the yaw rate PID's setpoint, the loop follows the
firmware's compiled code to float32 rounding (tests/test_firmware_golden.py).

Two options of the realism settings (:mod:`quadcopter_env.sim.realism`, both off by default) bring in what the
firmware does around the loop (:mod:`~quadcopter_env.actuators.crazyflie_firmware` cites the lines):

=========================  ==========================================================================================
keyword                    what the rate loop then does
=========================  ==========================================================================================
``gyro_lpf_hz``            reads the gyro through the sensor driver's second-order low-pass (``lpf2pApply``) instead
                           of the true rates: ``"firmware"`` is its 80 Hz cut-off, a number another (Hz, below
                           500). The filter runs at the sensor's 1000 Hz, two samples per 2 ms tick: the tick's true
                           rate and, before it, the mean of it and the previous tick's (the env has no state in
                           between; against exact 1000 Hz samples of a sine rate its gyro is off by 0.4 % of the
                           amplitude at 20 Hz, 2.3 % at 50 Hz: tests/test_firmware_options.py). It starts each
                           episode at rest at the first tick's rate (``lpf2pReset``): the filter of a vehicle that
                           has turned steadily so far.
``setpoint_thrust_cap``    limits the setpoint's thrust as the firmware's commander does: ``"rpyt"`` as the legacy
                           setpoint packet of cflib's ``send_setpoint`` (below 1000 counts 0, above 60000 cut to
                           60000; ``crtp_commander_rpyt.c``), a number c as ``min(thrust, c)`` counts
=========================  ==========================================================================================

The actuator's env-wide row (:data:`ROW`, packed by :func:`row`) holds them. The legacy packet's thrust lock (the
thrust held at 0 from boot until a packet of thrust 0 arrives) is not modelled.

The mixer is the Crazyflie's X layout (M1 front-right, M2 back-right, M3 back-left, M4 front-left), so the
actuator refuses the ``plus`` layout (the ``crazyflie`` preset): use ``model="cf2x"``. The gains and thrust are
the Crazyflie's, unscaled: a model whose hover needs 0.12 N per motor or more is refused.

The compiled interface is that of :mod:`quadcopter_env.actuators.motor_speeds` (docs/extending.md).
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np
from numba import njit

from quadcopter_env.actuators import crazyflie_firmware as fw
from quadcopter_env.actuators.command import CommandEntry, CommandTable
from quadcopter_env.layout import ACTION_SIZE, P_K, P_WMAX, P_WMIN, V_MOTOR, Layout
from quadcopter_env.physics.params import QuadParams
from quadcopter_env.registration import register_actuator

NAME = "ctbr"
#: The options: ``gyro_lpf`` 1 to filter the gyro with ``gyro_lpf_coefficients`` (a1, a2, b0, b1, b2 of
#: :func:`~quadcopter_env.actuators.crazyflie_firmware.lpf2p_coefficients`), 0 for the true rates; the setpoint's
#: thrust limits (counts: below ``thrust_min_counts`` 0, above ``thrust_max_counts`` cut).
ROW = Layout(
    "ctbr_row",
    (("gyro_lpf", 1), ("gyro_lpf_coefficients", 5), ("thrust_min_counts", 1), ("thrust_max_counts", 1)),
)
ROW_SIZE = ROW.size
#: The realism keywords the row reads (the settings refuse them for other actuators).
REALISM_KEYWORDS = ("gyro_lpf_hz", "setpoint_thrust_cap")
#: Per vehicle: the setpoint (thrust counts; roll, pitch, yaw rates in deg/s in the firmware's controller
#: frame, pitch negated), each rate PID's integral (deg) and previous measurement (deg/s), the motor commands;
#: with the filter, its two delay elements per axis (rad/s, axis-major), the previous tick's true rates (rad/s)
#: and whether it has started this episode.
STATE = Layout(
    "ctbr_state",
    (("thrust_counts", 1), ("rate_setpoint_dps", 3), ("pid_integral_deg", 3), ("pid_previous_dps", 3),
     ("motor_counts", 4), ("gyro_lpf_delay_rad_s", 6), ("gyro_previous_rad_s", 3), ("gyro_lpf_started", 1)),
)  # fmt: skip
STATE_SIZE = STATE.size
#: The rate loop's rate: the env's RK4 steps must be its period.
LOOP_HZ = fw.RATE_LOOP_HZ
_THRUST, _SETPOINT = STATE.offset("thrust_counts"), STATE.offset("rate_setpoint_dps")
_INTEG, _PREV = STATE.offset("pid_integral_deg"), STATE.offset("pid_previous_dps")
_MOTORS = STATE.offset("motor_counts")
_LPF_DELAY, _GYRO_PREV = STATE.offset("gyro_lpf_delay_rad_s"), STATE.offset("gyro_previous_rad_s")
_LPF_STARTED = STATE.offset("gyro_lpf_started")
_LPF, _LPF_COEF = ROW.offset("gyro_lpf"), ROW.offset("gyro_lpf_coefficients")
_THRUST_MIN, _THRUST_MAX = ROW.offset("thrust_min_counts"), ROW.offset("thrust_max_counts")
_DEG_PER_RAD = 180.0 / math.pi
_KP0, _KP1, _KP2 = fw.RATE_KP
_KI0, _KI1, _KI2 = fw.RATE_KI
_KD0, _KD1, _KD2 = fw.RATE_KD
_IL0, _IL1, _IL2 = fw.RATE_INTEGRATION_LIMIT
_MAX0, _MAX1, _MAX2 = fw.MAX_RATE_DPS
#: The command: the setpoint's thrust (counts, rounded half up) and the three rates (deg/s, frame C), each the
#: firmware's rate-mode maximum at the action +1 and its negative at -1.
COMMAND = CommandTable(
    actuator=NAME,
    name="ctbr_setpoint",
    c_argument="setpoint",
    c_function="quad_policy_ctbr_setpoint",
    summary="thrust (counts 0..65535) and roll, pitch, yaw rate setpoints (deg/s, frame C)",
    entries=(
        CommandEntry("thrust command", "counts", 0.0, fw.UINT16_MAX, True, "COUNTS_MAX"),
        CommandEntry("roll rate w_x", "deg/s", -_MAX0, _MAX0, macro="MAX_ROLL_RATE_DPS"),
        CommandEntry("pitch rate w_y", "deg/s", -_MAX1, _MAX1, macro="MAX_PITCH_RATE_DPS"),
        CommandEntry("yaw rate w_z", "deg/s", -_MAX2, _MAX2, macro="MAX_YAW_RATE_DPS"),
    ),
    per_motor=False,
    usage=(
        '{function}(action, {arg}): the env\'s action map (action="ctbr") to the rate-mode',
        "  setpoint, a clipped to [-1, 1]: {arg}[0] the thrust command floor((a_0 + 1) / 2 * 65535 + 0.5),",
        "  whole counts 0..65535 held in a float; {arg}[1], [2], [3] the roll, pitch, yaw rates w_x = 720 a_1,",
        "  w_y = 720 a_2, w_z = 400 a_3 (deg/s) of frame C (x forward, y left, z up: +w_y lowers the nose).",
        "  With cflib (docs/export.md): params flightmode.stabModeRoll = 0 and flightmode.stabModePitch = 0",
        "  (rate mode; yaw is in rate mode by default); cf.commander.send_setpoint(0, 0, 0, 0) once (thrust 0",
        "  unlocks the thrust), then each control period",
        "  cf.commander.send_setpoint({arg}[1], {arg}[2], -{arg}[3], int({arg}[0])).",
        "  The firmware sends a thrust below 1000 as 0 and caps it at 60000; its yaw rate moves a yaw",
        "  setpoint that the attitude PID tracks (the env feeds the yaw rate to the rate PID).",
    ),
)


def check_model(params: QuadParams) -> None:
    """Refuse a model the firmware's X mixer or its thrust range does not fit."""
    if params.layout != "x":
        raise ValueError(
            f"action='ctbr' mixes for the Crazyflie's X layout (power_distribution_quadrotor.c), but the model has "
            f"layout={params.layout!r}: use model='cf2x' (or a model with layout='x')"
        )
    fw.check_thrust_range(NAME, params, fw.THRUST_MAX_N, "THRUST_MAX of platform_defaults_cf2.h")


def row(params: QuadParams, realism: Any = None) -> np.ndarray:
    """The actuator's row (:data:`ROW`) of the realism settings' ``gyro_lpf_hz`` and ``setpoint_thrust_cap``
    (None: no realism settings, both off)."""
    cutoff_hz = None if realism is None else realism.gyro_lpf_hz
    cap = None if realism is None else realism.setpoint_thrust_cap
    low, high = (0.0, fw.UINT16_MAX) if cap is None else cap
    coefficients = (0.0,) * 5 if cutoff_hz is None else fw.lpf2p_coefficients(fw.GYRO_LPF_SAMPLE_HZ, cutoff_hz)
    return ROW.pack(
        gyro_lpf=0.0 if cutoff_hz is None else 1.0,
        gyro_lpf_coefficients=np.array(coefficients),
        thrust_min_counts=low,
        thrust_max_counts=high,
    )


@njit(cache=True, _nrt=False)
def command_s(row: np.ndarray, state: np.ndarray, v: np.ndarray, action: np.ndarray, cmd: np.ndarray) -> None:
    """Clip the action to [-1, 1] in place and hold its setpoint (the thrust within the row's limits) for the
    rate loop; ``cmd`` gets the motor state (the loop's first tick, before the first substep, rewrites it; the
    motor lag starts from it before that)."""
    for j in range(ACTION_SIZE):
        action[j] = min(1.0, max(-1.0, action[j]))
        cmd[j] = v[V_MOTOR + j]  # never what the caller's buffer held
    thrust = fw.command_counts_s(action[0])
    state[_THRUST] = 0.0 if thrust < row[_THRUST_MIN] else min(thrust, row[_THRUST_MAX])  # the commander's limits
    state[_SETPOINT] = action[1] * _MAX0
    state[_SETPOINT + 1] = -(action[2] * _MAX1)  # the firmware's pitch is -w_y
    state[_SETPOINT + 2] = action[3] * _MAX2


@njit(cache=True, inline="always")
def _reset_s(state: np.ndarray) -> None:
    for j in range(3):
        state[_INTEG + j] = 0.0
        state[_PREV + j] = 0.0


@njit(cache=True, inline="always")
def rate_loop_s(state: np.ndarray, wx_rad_s: float, wy_rad_s: float, wz_rad_s: float) -> None:
    """One 2 ms tick of the rate loop at the body rates ``w_C`` (rad/s): the motor commands (counts) into
    ``state``'s ``motor_counts``."""
    thrust = state[_THRUST]
    if thrust == 0.0:  # controllerPid: no thrust, no motors, PIDs reinitialised
        _reset_s(state)
        for j in range(4):
            state[_MOTORS + j] = 0.0
        return
    pid = state[_INTEG : _PREV + 3]
    roll = fw.rate_pid_s(state[_SETPOINT], wx_rad_s * _DEG_PER_RAD, pid[0:4:3], _KP0, _KI0, _KD0, _IL0)
    pitch = fw.rate_pid_s(state[_SETPOINT + 1], -wy_rad_s * _DEG_PER_RAD, pid[1:5:3], _KP1, _KI1, _KD1, _IL1)
    yaw = fw.rate_pid_s(state[_SETPOINT + 2], wz_rad_s * _DEG_PER_RAD, pid[2:6:3], _KP2, _KI2, _KD2, _IL2)
    fw.mix_x_s(
        thrust, fw.saturate_int16_s(roll), fw.saturate_int16_s(pitch), -fw.saturate_int16_s(yaw),
        state[_MOTORS : _MOTORS + 4],
    )  # fmt: skip


@njit(cache=True, inline="always")
def filtered_rate_s(row: np.ndarray, state: np.ndarray, axis: int, rate_rad_s: float) -> float:
    """The gyro the firmware's controller reads at this tick on one axis (rad/s): the tick's two 1000 Hz samples
    (the mean of the previous tick's true rate and this one's, then this one's) through the filter."""
    coefficients = row[_LPF_COEF : _LPF_COEF + 5]
    delay = state[_LPF_DELAY + 2 * axis : _LPF_DELAY + 2 * axis + 2]
    if state[_LPF_STARTED] == 0.0:  # the episode's first tick: the filter at rest at this rate
        out = fw.lpf2p_reset_s(coefficients, delay, rate_rad_s)
    else:
        fw.lpf2p_apply_s(coefficients, delay, 0.5 * (state[_GYRO_PREV + axis] + rate_rad_s))
        out = fw.lpf2p_apply_s(coefficients, delay, rate_rad_s)
    state[_GYRO_PREV + axis] = rate_rad_s
    return out


@njit(cache=True, _nrt=False)
def substep_s(row: np.ndarray, state: np.ndarray, v: np.ndarray, x: np.ndarray, cmd: np.ndarray) -> bool:
    """A tick of the rate loop on the body rates of ``x`` (or the filtered gyro of them); the motor speeds of its
    commands into ``cmd``."""
    if row[_LPF] == 0.0:
        rate_loop_s(state, x[10], x[11], x[12])
    else:
        wx, wy = filtered_rate_s(row, state, 0, x[10]), filtered_rate_s(row, state, 1, x[11])
        wz = filtered_rate_s(row, state, 2, x[12])
        state[_LPF_STARTED] = 1.0
        rate_loop_s(state, wx, wy, wz)
    for j in range(4):
        thrust = fw.compensated_thrust_s(state[_MOTORS + j])
        cmd[j] = fw.motor_speed_of_thrust_s(thrust, v[P_K], v[P_WMIN], v[P_WMAX])
    return True


@njit(cache=True, _nrt=False)
def begin_s(row: np.ndarray, state: np.ndarray, v: np.ndarray) -> None:
    """pidReset of the three rate PIDs; no setpoint, motors off until the first step's; the gyro filter (if on)
    starts at the first tick."""
    _reset_s(state)
    state[_LPF_STARTED] = 0.0
    state[_THRUST] = 0.0
    for j in range(3):
        state[_SETPOINT + j] = 0.0
    for j in range(4):
        state[_MOTORS + j] = 0.0


@njit(cache=True, _nrt=False)
def hover_action_s(row: np.ndarray, v: np.ndarray, omega_hover: float, out: np.ndarray) -> None:
    """The hover thrust command of the model at ``omega_hover`` (rad/s) and zero rates."""
    thrust = v[P_K] * omega_hover * omega_hover
    out[0] = min(1.0, 2.0 * thrust / fw.THRUST_MAX_N - 1.0)
    for j in range(1, 4):
        out[j] = 0.0


def hover_action(params: QuadParams) -> np.ndarray:
    """The action ``(4,)`` float32 that holds the hover of ``params`` (its first vehicle's, if it holds many)."""
    out = np.zeros(4)
    hover_action_s(row(params), params.as_array()[0], float(np.ravel(params.omega_hover)[0]), out)
    return out.astype(np.float32)


register_actuator(NAME, sys.modules[__name__])
