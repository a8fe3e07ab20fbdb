"""The PWM actuator (``action="pwm"``): the four 16-bit motor commands the Crazyflie's firmware writes.

Each action entry ``a`` in [-1, 1] is the command ``round((a + 1) / 2 * 65535)`` of one motor, in the order of the
airframe's motors (:data:`~quadcopter_env.physics.params.MOTOR_ORDER`; M1..M4 on the ``x`` layout). The command
becomes a motor speed command by one of two curves, chosen by the model's ``pwm_curve``, which the model's motor lag
then follows. The commands hold over the control period.

==============================  ==================================================================================
model                           curve
==============================  ==================================================================================
``pwm_curve=None`` (``cf2x``,   Bitcraze's 2015 PWM-to-thrust measurement of the Crazyflie 2.0
``crazyflie``, ``seed``)        (:data:`~quadcopter_env.actuators.crazyflie_firmware.PWM_TABLE`, interpolated);
                                the speed command is the model's speed of that thrust (``F = k_force omega^2``,
                                clipped to the model's motor range). Its bench supply (4.01 V idle, 3.30 V at
                                93.75 %) is what the curve includes: ``battery_voltage_v`` is refused.
``pwm_curve=(c0, c1, c2)``      the rotor speed a thrust stand measured: ``omega = c0 + c1 V_m + c2 V_m^2``,
(``cf21``: the 2021 stand)      ``V_m = pwm / 65535 * V_battery``, clipped to the model's motor range (0 counts:
                                the motors stop); the thrust is the model's ``k_force omega^2``. ``V_battery`` is
                                the ``battery_voltage_v`` keyword, constant over the episode, by default
                                :data:`~quadcopter_env.actuators.crazyflie_firmware.BATTERY_NOMINAL_V` (3.7 V,
                                one LiPo cell, at which the identification set ``omega_max``). Sag under load is
                                not modelled; the curve is the four motors' mean (the per-motor trims of
                                configs/cf21.yaml are not applied).
==============================  ==================================================================================

The 2015 table is the firmware documentation's own measurement at 16 commands, of the whole vehicle; Förster's
per-motor quadratic (2015, one motor on a test stand) lies within 4.3 % of it from 50 % to 93.75 % (where the
Crazyflie hovers, at about 54 %), 4-15 % below it from 12.5 % to 43.25 % and 31 % above it at 6.25 %
(tests/test_actuators.py checks each).
The table is the Crazyflie's motors' in newtons, for any airframe (not scaled): a model whose hover needs
more than ``PWM_THRUST_MAX_N`` (0.157 N) per motor is refused at construction; a lighter one flies the same
curve. On a stand curve, a model whose hover speed the full command does not reach at the battery voltage is
refused.

The actuator's env-wide row (:data:`ROW`, packed by :func:`row`) holds the curve; the compiled interface is that of
:mod:`quadcopter_env.actuators.motor_speeds` (docs/extending.md).
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
from numba import njit

from quadcopter_env.actuators import crazyflie_firmware as fw
from quadcopter_env.actuators.motor_speeds import begin_s, substep_s  # noqa: F401 (the commands hold over the control period; no state)
from quadcopter_env.layout import ACTION_SIZE, P_K, P_WMAX, P_WMIN, Layout
from quadcopter_env.physics.params import QuadParams
from quadcopter_env.registration import register_actuator

NAME = "pwm"
#: The curve: ``stand_curve`` 0 for the 2015 table (the rest unused), 1 for the stand curve's coefficients
#: ``c0, c1, c2`` at the battery voltage.
ROW = Layout(
    "pwm_row",
    (("stand_curve", 1), ("c0_rad_s", 1), ("c1_rad_s_per_v", 1), ("c2_rad_s_per_v2", 1), ("battery_voltage_v", 1)),
)
ROW_SIZE = ROW.size
STATE = Layout("pwm_state", ())
STATE_SIZE = STATE.size
#: No inner loop: the commands hold over the control period.
LOOP_HZ = 0.0
_STAND, _VBAT = ROW.offset("stand_curve"), ROW.offset("battery_voltage_v")
_C0, _C1, _C2 = ROW.offset("c0_rad_s"), ROW.offset("c1_rad_s_per_v"), ROW.offset("c2_rad_s_per_v2")


def check_model(params: QuadParams) -> None:
    """Refuse a model the Crazyflie's motors cannot hold in the air on the 2015 table (a stand curve: :func:`row`)."""
    if params.pwm_curve is None:
        fw.check_thrust_range(NAME, params, fw.PWM_THRUST_MAX_N, "the 2015 PWM-to-thrust table")


def row(params: QuadParams, realism: Any = None) -> np.ndarray:
    """The actuator's row (:data:`ROW`) of ``params`` and the realism settings' ``battery_voltage_v`` (None: no
    realism settings, the default voltage); ``ValueError`` for a voltage without a stand curve or one too low to
    hover."""
    voltage = None if realism is None else realism.battery_voltage_v
    if params.pwm_curve is None:
        if voltage is not None:
            raise ValueError(
                "battery_voltage_v sets the battery of a stand PWM curve, but the model has pwm_curve=None (the 2015 "
                "table, measured on a bench supply): leave battery_voltage_v out or use model='cf21'"
            )
        return ROW.pack(stand_curve=0.0)
    voltage = fw.BATTERY_NOMINAL_V if voltage is None else voltage
    c0, c1, c2 = params.pwm_curve
    top = min(float(np.min(params.omega_max)), fw.stand_speed_s(fw.UINT16_MAX, voltage, c0, c1, c2))
    if c1 + 2.0 * c2 * voltage <= 0 or top <= float(np.max(params.omega_hover)):
        raise ValueError(
            f"action='pwm' at battery_voltage_v={voltage:g} V reaches {top:.6g} rad/s at full command on the model's "
            f"pwm_curve, not above its hover speed {float(np.max(params.omega_hover)):.6g} rad/s (or the curve falls): "
            "raise battery_voltage_v"
        )
    return ROW.pack(stand_curve=1.0, c0_rad_s=c0, c1_rad_s_per_v=c1, c2_rad_s_per_v2=c2, battery_voltage_v=voltage)


@njit(cache=True, inline="always")
def command_s(row: np.ndarray, state: np.ndarray, v: np.ndarray, action: np.ndarray, cmd: np.ndarray) -> None:
    """Clip the action to [-1, 1] in place and write the motor speeds (rad/s) of its PWM commands into ``cmd``."""
    for j in range(ACTION_SIZE):
        action[j] = min(1.0, max(-1.0, action[j]))
        counts = fw.command_counts_s(action[j])
        if row[_STAND] == 0.0:
            thrust = fw.pwm_thrust_s(counts)
            cmd[j] = fw.motor_speed_of_thrust_s(thrust, v[P_K], v[P_WMIN], v[P_WMAX])
        else:
            # A command of 0 stops the motors, as the firmware's; the stand's fit starts above 5000 rpm.
            speed = 0.0 if counts == 0.0 else fw.stand_speed_s(counts, row[_VBAT], row[_C0], row[_C1], row[_C2])
            cmd[j] = min(v[P_WMAX], max(v[P_WMIN], speed))


@njit(cache=True, inline="always")
def hover_action_s(row: np.ndarray, v: np.ndarray, omega_hover: float, out: np.ndarray) -> None:
    """The action of the PWM command whose thrust (the 2015 table) or speed (a stand curve) is the model's at
    ``omega_hover``, on every motor."""
    if row[_STAND] == 0.0:
        pwm = fw.pwm_of_thrust_s(v[P_K] * omega_hover * omega_hover)
    else:
        pwm = fw.stand_pwm_of_speed_s(omega_hover, row[_VBAT], row[_C0], row[_C1], row[_C2])
    hover = min(1.0, 2.0 * pwm / fw.UINT16_MAX - 1.0)
    for j in range(ACTION_SIZE):
        out[j] = hover


def hover_action(params: QuadParams) -> np.ndarray:
    """The action ``(4,)`` float32 that holds the hover of ``params`` (its first vehicle's, if it holds many) at
    the default battery voltage."""
    out = np.zeros(4)
    hover_action_s(row(params), params.as_array()[0], float(np.ravel(params.omega_hover)[0]), out)
    return out.astype(np.float32)


register_actuator(NAME, sys.modules[__name__])
