"""The PWM actuator (``action="pwm"``): the four 16-bit motor commands the Crazyflie's firmware writes.

Each action entry ``a`` in [-1, 1] is the command ``round((a + 1) / 2 * 65535)`` of one motor, in the order of the
airframe's motors (:data:`~quadcopter_env.physics.params.MOTOR_ORDER`; M1..M4 on the ``x`` layout). The command's thrust
is Bitcraze's 2015 PWM-to-thrust measurement of the Crazyflie 2.0 (:data:`~quadcopter_env.actuators.crazyflie_firmware.
PWM_TABLE`, interpolated), and the motor speed command is the model's speed of that thrust
(``F = k_force omega^2``, clipped to the model's motor range), which the model's motor lag then follows. The
commands hold over the control period. Battery-voltage sag is not modelled: the table's bench supply
(4.01 V idle, 3.30 V at 93.75 %) is what the curve includes.

The table is the firmware documentation's own measurement at 16 commands, of the whole vehicle; Förster's
per-motor quadratic (2015, one motor on a test stand) lies within 4.3 % of it from 50 % to 93.75 % (where the
Crazyflie hovers, at about 54 %), 4-15 % below it from 12.5 % to 43.25 % and 31 % above it at 6.25 %
(tests/test_actuators.py checks each).
The curve is the Crazyflie's motors' in newtons, for any airframe (not scaled): a model whose hover needs
more than ``PWM_THRUST_MAX_N`` (0.157 N) per motor is refused at construction; a lighter one flies the same
curve.

The compiled interface is that of :mod:`quadcopter_env.actuators.motor_speeds` (docs/extending.md).
"""

from __future__ import annotations

import sys

import numpy as np
from numba import njit

from quadcopter_env.actuators import crazyflie_firmware as fw
from quadcopter_env.actuators.motor_speeds import begin_s, substep_s  # noqa: F401 (the commands hold over the control period; no state)
from quadcopter_env.layout import ACTION_SIZE, P_K, P_WMAX, P_WMIN, Layout
from quadcopter_env.physics.params import QuadParams
from quadcopter_env.registration import register_actuator

NAME = "pwm"
ROW = Layout("pwm_row", ())
ROW_SIZE = ROW.size
STATE = Layout("pwm_state", ())
STATE_SIZE = STATE.size
#: No inner loop: the commands hold over the control period.
LOOP_HZ = 0.0


def check_model(params: QuadParams) -> None:
    """Refuse a model the Crazyflie's motors cannot hold in the air."""
    fw.check_thrust_range(NAME, params, fw.PWM_THRUST_MAX_N, "the 2015 PWM-to-thrust table")


@njit(cache=True, inline="always")
def command_s(row: np.ndarray, state: np.ndarray, v: np.ndarray, action: np.ndarray, cmd: np.ndarray) -> None:
    """Clip the action to [-1, 1] in place and write the motor speeds (rad/s) of its PWM commands into ``cmd``."""
    for j in range(ACTION_SIZE):
        action[j] = min(1.0, max(-1.0, action[j]))
        thrust = fw.pwm_thrust_s(fw.command_counts_s(action[j]))
        cmd[j] = fw.motor_speed_of_thrust_s(thrust, v[P_K], v[P_WMIN], v[P_WMAX])


@njit(cache=True, inline="always")
def hover_action_s(row: np.ndarray, v: np.ndarray, omega_hover: float, out: np.ndarray) -> None:
    """The action of the PWM command whose thrust is the model's at ``omega_hover``, on every motor."""
    pwm = fw.pwm_of_thrust_s(v[P_K] * omega_hover * omega_hover)
    hover = min(1.0, 2.0 * pwm / fw.UINT16_MAX - 1.0)
    for j in range(ACTION_SIZE):
        out[j] = hover


def hover_action(params: QuadParams) -> np.ndarray:
    """The action ``(4,)`` float32 that holds the hover of ``params`` (its first vehicle's, if it holds many)."""
    out = np.zeros(4)
    hover_action_s(ROW.pack(), params.as_array()[0], float(np.ravel(params.omega_hover)[0]), out)
    return out.astype(np.float32)


register_actuator(NAME, sys.modules[__name__])
