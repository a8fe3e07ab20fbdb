"""The motor-speed actuator of ``Quadcopter-v0``: four commands in [-1, 1], each an affine map to a motor speed.

An actuator is a module with this compiled interface, registered under its name
(:func:`~quadcopter_env.registration.register_actuator`; this one at the end of the module), which the step
(:mod:`quadcopter_env.engine.simulator`) composes with a task; docs/extending.md shows how to write another one.

=======================  =========================================================================================
name                     meaning
=======================  =========================================================================================
``NAME``                 the actuator's name (it names its compiled kernels)
``ACTION_SIZE``          entries of one action
``ROW``                  :class:`~quadcopter_env.layout.Layout` of its env-wide row (``ROW_SIZE`` columns)
``STATE``                layout of its per-vehicle state in the vehicle row (``STATE_SIZE`` columns)
``LOOP_HZ``              the rate of its inner loop, which ``substep_s`` runs: the env's RK4 steps are then its
                         period (0: none, any RK4 step)
``check_model``          ``(params)``: raise a one-line ``ValueError`` for a model it cannot drive
``command_s``            ``(row, state, v, action, cmd)``: clip ``action`` in place, write the 4 motor speed
                         commands (rad/s) of it for the model ``v`` (:data:`~quadcopter_env.layout.PARAMS` columns)
``substep_s``            ``(row, state, v, x, cmd) -> bool``: runs before every RK4 substep of the state ``x``;
                         may rewrite ``cmd`` (an inner rate controller runs here) and says whether it did
``begin_s``              ``(row, state, v)``: begin an episode of the model ``v``: reset ``state`` (an inner
                         controller's integrators)
``hover_action_s``       ``(row, v, omega_hover, out)``: write the ``(4,)`` action that holds the hover speed of
                         every motor into ``out`` (the effort penalty's reference, the action history's start)
``COMMAND``              (optional) its :class:`~quadcopter_env.actuators.command.CommandTable`: the command's
                         entries, units, ranges and map, from which ``agents.export`` writes the C and ONNX maps
=======================  =========================================================================================
"""

from __future__ import annotations

import sys

import numpy as np
from numba import njit

from quadcopter_env.actuators.command import CommandEntry, CommandTable
from quadcopter_env.layout import ACTION_SIZE, P_WMAX, P_WMIN, Layout
from quadcopter_env.physics.params import QuadParams
from quadcopter_env.registration import register_actuator

NAME = "motor_speeds"
ROW = Layout("motor_speeds_row", ())
ROW_SIZE = ROW.size
STATE = Layout("motor_speeds_state", ())
STATE_SIZE = STATE.size
#: No inner loop: the commands hold over the control period, any RK4 step will do.
LOOP_HZ = 0.0
#: The command: each motor's speed, ``omega_min`` at the action -1 to ``omega_max`` at +1 (the model's limits).
COMMAND = CommandTable(
    actuator=NAME,
    name="motor_speeds_rad_s",
    c_argument="omega_rad_s",
    c_function="quad_policy_motor_speeds",
    summary="motor speeds (rad/s)",
    entries=(CommandEntry("speed of motor {motor}", "rad/s", "omega_min", "omega_max"),) * ACTION_SIZE,
    per_motor=True,
    usage=("{function}(action, {arg}): the env's action map to motor speeds (rad/s).",),
)


def check_model(params: QuadParams) -> None:
    """Every model takes motor speeds."""


@njit(cache=True, inline="always")
def motor_speed_s(action: float, omega_min: float, omega_max: float) -> float:
    """Motor speed (rad/s) of one action in [-1, 1]: the affine map of the action space."""
    return omega_min + 0.5 * (action + 1.0) * (omega_max - omega_min)


@njit(cache=True, _nrt=False)
def command_s(row: np.ndarray, state: np.ndarray, v: np.ndarray, action: np.ndarray, cmd: np.ndarray) -> None:
    """Clip the action to [-1, 1] in place and write the motor speeds it commands into ``cmd`` (rad/s)."""
    for j in range(ACTION_SIZE):
        action[j] = min(1.0, max(-1.0, action[j]))
        cmd[j] = motor_speed_s(action[j], v[P_WMIN], v[P_WMAX])


@njit(cache=True, inline="always")
def substep_s(row: np.ndarray, state: np.ndarray, v: np.ndarray, x: np.ndarray, cmd: np.ndarray) -> bool:
    """Motor speeds are held over the control period: nothing changes between substeps."""
    return False


@njit(cache=True, _nrt=False)
def begin_s(row: np.ndarray, state: np.ndarray, v: np.ndarray) -> None:
    """Motor speeds keep no state."""


@njit(cache=True, _nrt=False)
def hover_action_s(row: np.ndarray, v: np.ndarray, omega_hover: float, out: np.ndarray) -> None:
    """Write the action that commands ``omega_hover`` (rad/s) on every motor of the model ``v`` into ``out``."""
    lo, hi = v[P_WMIN], v[P_WMAX]
    hover = 2.0 * (omega_hover - lo) / (hi - lo) - 1.0
    for j in range(ACTION_SIZE):
        out[j] = hover


# ----------------------------------------------------------------------------------------------------
# The same map in numpy (controllers, export, analysis).


def hover_action(omega_hover: np.ndarray | float, omega_min: np.ndarray | float, omega_max: np.ndarray | float):
    """The action in [-1, 1] that commands the hover speed on every motor."""
    return 2.0 * (omega_hover - omega_min) / (omega_max - omega_min) - 1.0


def _motor_limits(params: QuadParams) -> tuple[np.ndarray, np.ndarray]:
    """``omega_min``, ``omega_max`` (rad/s), shaped ``()`` or ``(N, 1)`` to broadcast over motors."""
    return (
        np.asarray(params.omega_min, dtype=np.float64)[..., None],
        np.asarray(params.omega_max, dtype=np.float64)[..., None],
    )


def motor_speeds_from_action(action: np.ndarray, params: QuadParams) -> np.ndarray:
    """Motor speeds (rad/s) ``(..., 4)`` of env actions (clipped to [-1, 1] first): the action map."""
    lo, hi = _motor_limits(params)
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return lo + (a + 1.0) * 0.5 * (hi - lo)


def action_from_motor_speeds(omega_rad_s: np.ndarray, params: QuadParams) -> np.ndarray:
    """Env actions ``(..., 4)`` float32 that command motor speeds ``omega_rad_s`` (rad/s), clipped."""
    lo, hi = _motor_limits(params)
    a = 2.0 * (np.asarray(omega_rad_s, dtype=np.float64) - lo) / (hi - lo) - 1.0
    return np.clip(a, -1.0, 1.0).astype(np.float32)


register_actuator(NAME, sys.modules[__name__])
