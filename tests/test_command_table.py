"""Each shipped actuator's command table (``COMMAND``) reproduces the actuator's compiled ``command_s``, the map both
envs compose; the registry refuses a malformed table."""

from __future__ import annotations

import types

import numpy as np
import pytest

from quadcopter_env.actuators import crazyflie_firmware as fw
from quadcopter_env.actuators.command import CommandEntry, CommandTable
from quadcopter_env.layout import ACTION_SIZE, P_K, P_WMAX, P_WMIN
from quadcopter_env.physics.params import PRESETS
from quadcopter_env.registration import ACTUATORS, command_table, register_actuator

#: Every shipped actuator, with the models it is checked on.
ACTUATOR_COMMANDS = {"motor_speeds": ("crazyflie", "cf2x"), "pwm": ("cf2x", "cf21"), "ctbr": ("cf2x",)}


def random_actions(seed: int) -> np.ndarray:
    """Actions over and beyond [-1, 1], the corners, and float32 actions at half counts (where rounding turns)."""
    rng = np.random.default_rng(seed)
    ties = (2.0 * (rng.integers(0, 65535, (300, ACTION_SIZE)) + 0.5) / 65535.0 - 1.0).astype(np.float32)
    corners = np.array([[-1, 1, 0, -1], [1, -1, 1, 0], [-2, 2, -1e-9, 1e-9]])
    return np.concatenate([rng.uniform(-1.3, 1.3, (3000, ACTION_SIZE)), ties, corners]).astype(np.float64)


def compiled_command(name: str, params, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(command, motor speed commands)`` of the actuator's compiled ``command_s`` for each action: the command as
    the actuator holds it (motor speeds; the counts the firmware transcription takes for pwm; the ctbr state's
    thrust and setpoint, whose pitch is the firmware's -w_y)."""
    module = ACTUATORS[name]
    row = module.row(params) if hasattr(module, "row") else np.zeros(module.ROW_SIZE)
    v = params.as_array()[0]
    command, speeds = np.empty(actions.shape), np.empty(actions.shape)
    for k, a in enumerate(actions):
        state, cmd = np.zeros(module.STATE_SIZE), np.zeros(ACTION_SIZE)
        module.begin_s(row, state, v)
        clipped = a.copy()
        module.command_s(row, state, v, clipped, cmd)
        if name == "motor_speeds":
            command[k] = cmd
        elif name == "pwm":
            command[k] = [fw.command_counts_s(x) for x in clipped]
        else:
            roll, pitch, yaw = state[module.STATE["rate_setpoint_dps"]]
            command[k] = [state[module.STATE["thrust_counts"]][0], roll, -pitch, yaw]
        speeds[k] = cmd
    return command, speeds


def model_bounds(params) -> dict[str, float]:
    v = params.as_array()[0]
    return {"omega_min": float(v[P_WMIN]), "omega_max": float(v[P_WMAX])}


def test_every_shipped_actuator_is_checked_here_and_declares_a_table():
    shipped = {name for name, module in ACTUATORS.items() if module.__name__.startswith("quadcopter_env.actuators.")}
    assert set(ACTUATOR_COMMANDS) == shipped
    for name in shipped:
        table = command_table(name)
        assert isinstance(table, CommandTable) and table.actuator == name and len(table.entries) == ACTION_SIZE


@pytest.mark.parametrize(
    "name, model", [(name, model) for name, models in ACTUATOR_COMMANDS.items() for model in models]
)
def test_the_table_reproduces_the_actuators_compiled_command(name, model):
    params = PRESETS[model]
    actions = random_actions(seed=len(name) + len(model))
    expected, speeds = compiled_command(name, params, actions)
    table = command_table(name)
    actual = table.of_action(actions, model_bounds(params))
    counts = table.counts
    np.testing.assert_array_equal(actual[:, counts], expected[:, counts])
    np.testing.assert_allclose(actual[:, ~counts], expected[:, ~counts], rtol=1e-12, atol=0)
    low, high = table.bounds(model_bounds(params))
    assert np.all(actual >= low) and np.all(actual <= high)
    assert np.any(actual == low) and np.any(actual == high)  # the clipping is exercised
    if name == "pwm" and params.pwm_curve is None:  # the motors get the 2015 table's speeds of those counts
        k, lo, hi = float(params.as_array()[0][P_K]), *model_bounds(params).values()
        of_counts = np.vectorize(lambda c: fw.motor_speed_of_thrust_s(fw.pwm_thrust_s(c), k, lo, hi))(actual)
        np.testing.assert_allclose(speeds, of_counts, rtol=1e-12, atol=0)


def _actuator(command: object) -> types.ModuleType:
    """A copy of the motor-speed actuator module with ``COMMAND`` replaced."""
    module = types.ModuleType("scratch_actuator")
    module.__dict__.update({k: v for k, v in vars(ACTUATORS["motor_speeds"]).items() if not k.startswith("__")})
    module.COMMAND = command
    return module


def test_the_registry_refuses_a_malformed_table_in_one_line():
    good = ACTUATORS["motor_speeds"].COMMAND
    with pytest.raises(ValueError, match=r"COMMAND must be a quadcopter_env\.actuators\.command\.CommandTable"):
        register_actuator("scratch", _actuator({"motor_speeds_rad_s": "affine"}))
    short = CommandTable(**{**vars(good), "actuator": "scratch", "entries": good.entries[:3]})
    with pytest.raises(ValueError, match="COMMAND has 3 entries, ACTION_SIZE is 4"):
        register_actuator("scratch", _actuator(short))
    with pytest.raises(ValueError, match="COMMAND is for actuator='motor_speeds'; give it actuator='scratch'"):
        register_actuator("scratch", _actuator(good))
    assert "scratch" not in ACTUATORS
    with pytest.raises(ValueError, match="bound 'omega_hover' is not a model parameter"):
        CommandTable(**{**vars(good), "entries": (CommandEntry("x", "rad/s", 0.0, "omega_hover"),) * 4})


def test_a_scratch_actuator_with_a_table_registers_and_one_without_is_refused_by_the_export():
    from agents.export import ExportError, command_table_of

    table = CommandTable(**{**vars(ACTUATORS["motor_speeds"].COMMAND), "actuator": "scratch_table"})
    register_actuator("scratch_table", _actuator(table))
    bare = _actuator(None)
    del bare.COMMAND
    register_actuator("scratch_bare", bare)
    try:
        assert command_table_of("scratch_table") is table
        with pytest.raises(ExportError, match="action='scratch_bare' declares no command table") as err:
            command_table_of("scratch_bare")
        assert "\n" not in str(err.value) and "COMMAND = CommandTable(" in str(err.value)
    finally:
        del ACTUATORS["scratch_table"], ACTUATORS["scratch_bare"]
