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
                                one LiPo cell, at which the identification set ``omega_max``), or with
                                ``battery_voltage_v="sag"`` the model's battery under load (below); the curve is
                                the four motors' mean (the per-motor trims of configs/cf21.yaml are not applied).
==============================  ==================================================================================

With ``battery_voltage_v="sag"`` (a stand curve and a model ``battery``,
:class:`~quadcopter_env.physics.params.Battery`; ``cf21``'s is identified by :mod:`quadcopter_env.real.battery`) the
battery is a state of each vehicle, updated once per control step ``dt`` from the step's commands (duties
``d_j = pwm_j / 65535``):

====================================  ==========================================================================
quantity                              per control step
====================================  ==========================================================================
current ``I`` (A)                     ``I_0 + sum_j (a1 d_j + a2 d_j^2)``
lagged current ``I_f`` (A)            ``I + exp(-dt / lag_s) (I_f - I)`` (``lag_s`` 0: ``I_f = I``)
loaded voltage ``V`` (V)              ``V_oc - R I_f``: the ``V_battery`` of the step's stand curve; in the info
                                      as ``battery_voltage_v`` (``(1,)``; the vector env's ``(N, 1)``)
open-circuit voltage ``V_oc`` (V)     then ``V_oc - I dt / C`` (the charge drawn)
====================================  ==========================================================================

An episode begins at ``V_oc = open_circuit_v`` with ``I_f`` the current of the hover command, which (as the hover
action) solves the stand curve at its own loaded voltage.

The 2015 table is the firmware documentation's own measurement at 16 commands, of the whole vehicle; Förster's
per-motor quadratic (2015, one motor on a test stand) lies within 4.3 % of it from 50 % to 93.75 % (where the
Crazyflie hovers, at about 54 %), 4-15 % below it from 12.5 % to 43.25 % and 31 % above it at 6.25 %
(tests/test_actuators.py checks each).
The table is the Crazyflie's motors' in newtons, for any airframe (not scaled): a model whose hover needs
more than ``PWM_THRUST_MAX_N`` (0.157 N) per motor is refused at construction; a lighter one flies the same
curve. On a stand curve, a model whose hover speed the full command does not reach at the battery voltage is
refused.

The actuator's env-wide row (:data:`ROW`, packed by :func:`row`) holds the curve and the battery, its per-vehicle
state (:data:`STATE`) the battery's; the compiled interface is that of :mod:`quadcopter_env.actuators.motor_speeds`
(docs/extending.md).
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np
from numba import njit

from quadcopter_env.actuators import crazyflie_firmware as fw
from quadcopter_env.actuators.command import CommandEntry, CommandTable
from quadcopter_env.actuators.motor_speeds import substep_s  # noqa: F401 (the commands hold over the control period)
from quadcopter_env.layout import ACTION_SIZE, P_K, P_WMAX, P_WMIN, V_OMEGA_HOVER, Layout
from quadcopter_env.physics.params import QuadParams
from quadcopter_env.registration import register_actuator

NAME = "pwm"
#: The command: each motor's 16-bit command, 0 at the action -1 to 65535 at +1, rounded half up.
COMMAND = CommandTable(
    actuator=NAME,
    name="pwm_counts",
    c_argument="pwm_counts",
    c_function="quad_policy_pwm_counts",
    summary="16-bit motor commands (counts 0..65535)",
    entries=(CommandEntry("command of motor {motor}", "counts", 0.0, fw.UINT16_MAX, True, "COUNTS_MAX"),) * ACTION_SIZE,
    per_motor=True,
    usage=(
        "{function}(action, {arg}): the env's action map (action=\"pwm\") to the firmware's 16-bit",
        "  motor commands: {arg}[j] = floor((a_j + 1) / 2 * 65535 + 0.5), a clipped to [-1, 1], whole counts",
        "  0..65535 held in a float (exact; cast to uint16_t for the firmware), motors in the action's order.",
        "  With cflib (docs/export.md): params motorPowerSet.enable = 1, then each control period",
        "  motorPowerSet.m1..m4 = (int){arg}[0..3] ({order});",
        "  this bypasses the firmware's controller.",
    ),
)
#: The curve: ``stand_curve`` 0 for the 2015 table (the rest unused), 1 for the stand curve's coefficients
#: ``c0, c1, c2`` at the battery voltage; ``sag`` 1 for the battery under load (the blocks after it; else unused):
#: ``lag_decay`` is ``exp(-dt / lag_s)``, ``discharge_v_per_a`` is ``dt / C``.
ROW = Layout(
    "pwm_row",
    (("stand_curve", 1), ("c0_rad_s", 1), ("c1_rad_s_per_v", 1), ("c2_rad_s_per_v2", 1), ("battery_voltage_v", 1),
     ("sag", 1), ("open_circuit_v", 1), ("resistance_ohm", 1), ("lag_decay", 1), ("discharge_v_per_a", 1),
     ("idle_current_a", 1), ("motor_current_a", 1), ("motor_current2_a", 1)),
)  # fmt: skip
ROW_SIZE = ROW.size
#: Per vehicle, with ``battery_voltage_v="sag"`` (else unused): the open-circuit voltage, the lagged current and
#: the loaded voltage of the last command.
STATE = Layout("pwm_state", (("open_circuit_v", 1), ("lagged_current_a", 1), ("battery_voltage_v", 1)))
STATE_SIZE = STATE.size
#: No inner loop: the commands hold over the control period.
LOOP_HZ = 0.0
#: The realism option this actuator applies (the settings refuse it for the others).
REALISM_KEYWORDS = ("battery_voltage_v",)
_STAND, _VBAT = ROW.offset("stand_curve"), ROW.offset("battery_voltage_v")
_C0, _C1, _C2 = ROW.offset("c0_rad_s"), ROW.offset("c1_rad_s_per_v"), ROW.offset("c2_rad_s_per_v2")
_SAG, _VOC0, _R = ROW.offset("sag"), ROW.offset("open_circuit_v"), ROW.offset("resistance_ohm")
_DECAY, _DISCHARGE = ROW.offset("lag_decay"), ROW.offset("discharge_v_per_a")
_I0, _I1, _I2 = ROW.offset("idle_current_a"), ROW.offset("motor_current_a"), ROW.offset("motor_current2_a")
_S_VOC, _S_IF, _S_V = (STATE.offset(b) for b in ("open_circuit_v", "lagged_current_a", "battery_voltage_v"))
_HOVER_ITERATIONS = 60  # the hover's fixed point contracts by R dI/dV_m (about 0.2 on cf21): converged long before


def check_model(params: QuadParams) -> None:
    """Refuse a model the Crazyflie's motors cannot hold in the air on the 2015 table (a stand curve: :func:`row`)."""
    if params.pwm_curve is None:
        fw.check_thrust_range(NAME, params, fw.PWM_THRUST_MAX_N, "the 2015 PWM-to-thrust table")


def sagging(realism: Any) -> bool:
    """Whether the realism settings ask for the battery under load (``battery_voltage_v="sag"``)."""
    voltage = None if realism is None else realism.battery_voltage_v
    return isinstance(voltage, str) and voltage == "sag"


def row(params: QuadParams, realism: Any = None, control_dt_s: float | None = None) -> np.ndarray:
    """The actuator's row (:data:`ROW`) of ``params``, the realism settings' ``battery_voltage_v`` (None: no
    realism settings, the default voltage) and, for ``"sag"``, the control period ``control_dt_s`` (s);
    ``ValueError`` for a battery without a stand curve or a model battery, or one too low to hover."""
    voltage = None if realism is None else realism.battery_voltage_v
    if params.pwm_curve is None:
        if voltage is not None:
            raise ValueError(
                "battery_voltage_v sets the battery of a stand PWM curve, but the model has pwm_curve=None (the 2015 "
                "table, measured on a bench supply): leave battery_voltage_v out or use model='cf21'"
            )
        return ROW.pack(stand_curve=0.0)
    c0, c1, c2 = params.pwm_curve
    battery = params.battery
    if sagging(realism):
        if battery is None:
            raise ValueError(
                "battery_voltage_v='sag' simulates the model's battery under load, but the model has battery=None: "
                "use model='cf21' or give the model a battery (the battery block of configs/cf21.yaml)"
            )
        if control_dt_s is None or not control_dt_s > 0:
            raise ValueError(f"battery_voltage_v='sag' needs the control period control_dt_s > 0, got {control_dt_s!r}")
        full = battery.current_a(np.ones(4))
        voltage = battery.open_circuit_v - battery.resistance_ohm * full  # steady at full command, fully charged
        label = f"'sag' ({voltage:.4g} V at full command from {battery.open_circuit_v:g} V open-circuit)"
        fix = "the model's battery sags too far: check its open_circuit_v and resistance_ohm"
    else:
        voltage = fw.BATTERY_NOMINAL_V if voltage is None else voltage
        label, fix = f"{voltage:g} V", "raise battery_voltage_v"
    top = min(float(np.min(params.omega_max)), fw.stand_speed_s(fw.UINT16_MAX, voltage, c0, c1, c2))
    if c1 + 2.0 * c2 * voltage <= 0 or top <= float(np.max(params.omega_hover)):
        raise ValueError(
            f"action='pwm' at battery_voltage_v={label} reaches {top:.6g} rad/s at full command on the model's "
            f"pwm_curve, not above its hover speed {float(np.max(params.omega_hover)):.6g} rad/s (or the curve falls): "
            f"{fix}"
        )
    out = ROW.pack(stand_curve=1.0, c0_rad_s=c0, c1_rad_s_per_v=c1, c2_rad_s_per_v2=c2, battery_voltage_v=voltage)
    if sagging(realism):
        ROW.pack(
            out, sag=1.0, open_circuit_v=battery.open_circuit_v, resistance_ohm=battery.resistance_ohm,
            lag_decay=math.exp(-control_dt_s / battery.lag_s) if battery.lag_s > 0 else 0.0,
            discharge_v_per_a=control_dt_s / battery.charge_per_volt_c, idle_current_a=battery.idle_current_a,
            motor_current_a=battery.motor_current_a, motor_current2_a=battery.motor_current2_a,
        )  # fmt: skip
    return out


def info_blocks(realism: Any) -> tuple[str, ...]:
    """The blocks of :data:`STATE` the env reports in its info, by their names: the loaded voltage with "sag"."""
    return ("battery_voltage_v",) if sagging(realism) else ()


@njit(cache=True, inline="always")
def current_s(row: np.ndarray, duty_sum: float, duty2_sum: float) -> float:
    """The battery's current (A) of the sums of the four duties and of their squares."""
    return row[_I0] + row[_I1] * duty_sum + row[_I2] * duty2_sum


@njit(cache=True, inline="always")
def sag_step_s(row: np.ndarray, state: np.ndarray, action: np.ndarray) -> float:
    """One control step of the battery under the commands of ``action``, already clipped to [-1, 1]: the loaded
    voltage (V) of the step; the state advances (lagged current, loaded voltage, then the discharged open-circuit
    voltage)."""
    duty_sum, duty2_sum = 0.0, 0.0
    for j in range(ACTION_SIZE):
        d = fw.command_counts_s(action[j]) / fw.UINT16_MAX
        duty_sum += d
        duty2_sum += d * d
    current = current_s(row, duty_sum, duty2_sum)
    lagged = current + row[_DECAY] * (state[_S_IF] - current)
    state[_S_IF] = lagged
    voltage = state[_S_VOC] - row[_R] * lagged
    state[_S_V] = voltage
    state[_S_VOC] -= row[_DISCHARGE] * current
    return voltage


@njit(cache=True, _nrt=False)
def command_s(row: np.ndarray, state: np.ndarray, v: np.ndarray, action: np.ndarray, cmd: np.ndarray) -> None:
    """Clip the action to [-1, 1] in place and write the motor speeds (rad/s) of its PWM commands into ``cmd``."""
    for j in range(ACTION_SIZE):
        action[j] = min(1.0, max(-1.0, action[j]))
    voltage = sag_step_s(row, state, action) if row[_SAG] != 0.0 else row[_VBAT]
    for j in range(ACTION_SIZE):
        counts = fw.command_counts_s(action[j])
        if row[_STAND] == 0.0:
            thrust = fw.pwm_thrust_s(counts)
            cmd[j] = fw.motor_speed_of_thrust_s(thrust, v[P_K], v[P_WMIN], v[P_WMAX])
        else:
            # A command of 0 stops the motors, as the firmware's; the stand's fit starts above 5000 rpm.
            speed = 0.0 if counts == 0.0 else fw.stand_speed_s(counts, voltage, row[_C0], row[_C1], row[_C2])
            cmd[j] = min(v[P_WMAX], max(v[P_WMIN], speed))


@njit(cache=True, inline="always")
def sag_hover_s(row: np.ndarray, omega_hover: float) -> tuple[float, float, float]:
    """``(pwm, current, voltage)`` of the hover under load: the PWM (counts, not rounded) whose stand-curve speed at
    the loaded voltage ``open_circuit_v - R I(pwm)`` of a full battery is ``omega_hover`` on every motor."""
    voltage, pwm, current = row[_VOC0] - row[_R] * row[_I0], 0.0, row[_I0]
    for _ in range(_HOVER_ITERATIONS):
        pwm = fw.stand_pwm_of_speed_s(omega_hover, voltage, row[_C0], row[_C1], row[_C2])
        d = pwm / fw.UINT16_MAX
        current = current_s(row, 4.0 * d, 4.0 * d * d)
        voltage = row[_VOC0] - row[_R] * current
    return pwm, current, voltage


@njit(cache=True, _nrt=False)
def begin_s(row: np.ndarray, state: np.ndarray, v: np.ndarray) -> None:
    """With the battery under load: a full battery (``open_circuit_v``) carrying the hover's current."""
    if row[_SAG] != 0.0:
        _, current, voltage = sag_hover_s(row, v[V_OMEGA_HOVER])
        state[_S_VOC] = row[_VOC0]
        state[_S_IF] = current
        state[_S_V] = voltage


@njit(cache=True, _nrt=False)
def hover_action_s(row: np.ndarray, v: np.ndarray, omega_hover: float, out: np.ndarray) -> None:
    """The action of the PWM command whose thrust (the 2015 table) or speed (a stand curve, at its loaded voltage
    under "sag") is the model's at ``omega_hover``, on every motor."""
    if row[_STAND] == 0.0:
        pwm = fw.pwm_of_thrust_s(v[P_K] * omega_hover * omega_hover)
    elif row[_SAG] != 0.0:
        pwm = sag_hover_s(row, omega_hover)[0]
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
