"""Every packed row of the compiled step and every observation, declared once as ordered ``(name, width)`` blocks.

The compiled step keeps its inputs and state in float64 rows (Numba unboxes each array argument on every call,
so few wide rows beat many small ones). Each row is a :class:`Layout` here; the column constants the kernels
read (``P_*``, ``O_*``, ``V_*``) are generated from it, and Numba folds module-level integers into the machine
code, so a named column costs what a literal did. Readers of a row or of an observation take the slices and
names from here and never count offsets themselves.

===================  =============================================================================
layout               holds
===================  =============================================================================
:data:`STATE`        one vehicle's true state ``p_N, v_N, q_NC, w_C`` (:mod:`quadcopter_env.physics.dynamics`)
:data:`PARAMS`       one vehicle's model (:class:`~quadcopter_env.physics.params.QuadParams` packed; ``P_*``)
:data:`OPTIONS`      the env-wide realism options (``O_*``; :mod:`quadcopter_env.sim.realism` fills it)
:data:`VEHICLE`      one vehicle's episode: its drawn model (``PARAMS`` first), motors, disturbance,
                     step count, then from :data:`V_TASK` the task's and the actuator's states and
                     the observation's rings (``V_*``)
:data:`CONSTANTS`    the env-wide constants of the step (``C_*``), then the task's and actuator's rows
:data:`SINGLE_WORK`  the single env's outputs (``W_*``), then the task's reward terms
observation          :func:`observation_layout`: the measurement of a mode, the task's blocks, the
                     position error integral, the action history
===================  =============================================================================

A task or an actuator declares its own rows with :class:`Layout` (docs/extending.md); the step places them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np


@dataclasses.dataclass(frozen=True)
class Layout:
    """Ordered named blocks of consecutive columns of one row, starting at column ``start``.

    ``layout["name"]`` is the block's slice, :meth:`offset` its first column; :meth:`names` names every
    column (a block of width 1 by its name, a wider one ``name_0``, ``name_1``, ... unless ``entry_names``
    gives them). ``frames`` gives the frame (``"N"``, ``"C"``) of the blocks that are vectors of one, for
    readers that turn them (the heading frame, :meth:`vectors_of`); ``descriptions`` says in words what a block
    holds, for readers that document it (the exported policy's header).
    """

    name: str
    blocks: tuple[tuple[str, int], ...]
    start: int = 0
    entry_names: Mapping[str, tuple[str, ...]] = dataclasses.field(default_factory=dict)
    frames: Mapping[str, str] = dataclasses.field(default_factory=dict)
    descriptions: Mapping[str, str] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        offsets, column = {}, self.start
        for block, width in self.blocks:
            if block in offsets:
                raise ValueError(f"layout {self.name!r} declares block {block!r} twice")
            if width < 0:
                raise ValueError(f"layout {self.name!r}: block {block!r} has a negative width {width}")
            offsets[block] = column
            column += width
        object.__setattr__(self, "_offsets", offsets)
        object.__setattr__(self, "_widths", dict(self.blocks))
        object.__setattr__(self, "end", column)
        for block, names in self.entry_names.items():
            if len(names) != self.width(block):
                raise ValueError(f"layout {self.name!r}: {len(names)} entry names for block {block!r}")

    @property
    def size(self) -> int:
        """Columns from 0 to the end of the last block (a row holding this layout has at least as many)."""
        return self.end

    def offset(self, block: str) -> int:
        """First column of ``block``."""
        try:
            return self._offsets[block]
        except KeyError:
            raise KeyError(f"layout {self.name!r} has no block {block!r}; blocks: {', '.join(self._offsets)}") from None

    def width(self, block: str) -> int:
        """Columns of ``block``."""
        return self[block].stop - self[block].start

    def __getitem__(self, block: str) -> slice:
        start = self.offset(block)
        return slice(start, start + self._widths[block])

    def __contains__(self, block: object) -> bool:
        return block in self._offsets

    def vectors_of(self, frame: str) -> tuple[str, ...]:
        """The blocks, in order, that are 3-vectors of ``frame`` (``frames``; empty blocks left out)."""
        return tuple(b for b, width in self.blocks if width == 3 and self.frames.get(b) == frame)

    def then(self, name: str, blocks: Sequence[tuple[str, int]], **entry_names: tuple[str, ...]) -> Layout:
        """A layout that continues this row after its last block."""
        return Layout(name, tuple(blocks), self.end, entry_names)

    def names(self) -> tuple[str, ...]:
        """The name of every column from :attr:`start` to the end, in order."""
        out: list[str] = []
        for block, width in self.blocks:
            given = self.entry_names.get(block)
            out += given or ([block] if width == 1 else [f"{block}_{j}" for j in range(width)])
        return tuple(out)

    def pack(self, row: np.ndarray | None = None, **values: Any) -> np.ndarray:
        """Write ``values`` (block name -> a number or ``width`` numbers) into ``row`` (a new zero row if None)."""
        row = np.zeros(self.end) if row is None else row
        for block, value in values.items():
            row[..., self[block]] = value
        return row

    def unpack(self, row: np.ndarray) -> dict[str, np.ndarray]:
        """Every block of ``row`` (``(..., size)``) as a view, by name."""
        return {block: row[..., self[block]] for block, _ in self.blocks}


# ----------------------------------------------------------------------------------------------------
# The true state of one vehicle (quadcopter_env.physics.dynamics; its docstring tables units and frames).

STATE = Layout("state", (("p_N", 3), ("v_N", 3), ("q_NC", 4), ("w_C", 3)))
STATE_SIZE = STATE.size

# ----------------------------------------------------------------------------------------------------
# The model: one vehicle's QuadParams (fields first, in QuadParams order; then the inertia, 0 for the
# point mass of m and L, and the airframe layout, 1 for "x").

PARAMS = Layout(
    "params",
    (
        ("mass", 1), ("arm_length", 1), ("g", 1), ("k_force", 1), ("k_torque", 1), ("omega_min", 1),
        ("omega_max", 1), ("motor_tau_up_s", 1), ("motor_tau_down_s", 1),
        ("inertia_xx", 1), ("inertia_yy", 1), ("inertia_zz", 1), ("layout_x", 1),
    ),
)  # fmt: skip
P_MASS, P_ARM, P_G = PARAMS.offset("mass"), PARAMS.offset("arm_length"), PARAMS.offset("g")
P_K, P_KT = PARAMS.offset("k_force"), PARAMS.offset("k_torque")
P_WMIN, P_WMAX = PARAMS.offset("omega_min"), PARAMS.offset("omega_max")
P_TAU_UP, P_TAU_DOWN = PARAMS.offset("motor_tau_up_s"), PARAMS.offset("motor_tau_down_s")
P_IXX, P_IYY, P_IZZ = PARAMS.offset("inertia_xx"), PARAMS.offset("inertia_yy"), PARAMS.offset("inertia_zz")
P_LAYOUT_X = PARAMS.offset("layout_x")

# ----------------------------------------------------------------------------------------------------
# The realism options (one row per env; realism.RealismSettings.options_array packs it).

#: Quantities ``randomize`` can draw, each uniformly in its ``(low, high)`` per episode, in draw order (the
#: pairs fill ``randomize_ranges``). ``inertia_scale`` multiplies the nominal inertia; ``thrust_to_weight``
#: sets ``omega_max`` so that four motors at full speed lift that multiple of the drawn weight.
RANDOMIZABLE: tuple[str, ...] = (
    "mass",
    "inertia_scale",
    "arm_length",
    "k_force",
    "k_torque",
    "motor_tau_up_s",
    "motor_tau_down_s",
    "thrust_to_weight",
)

OPTIONS = Layout(
    "options",
    (
        ("any", 1),  # 1 when any option is on (else the kernel takes the paper's path)
        ("disturbance", 1),  # 1 with a disturbance
        ("force_sigma_N", 1), ("torque_sigma_Nm", 1),  # per-axis sigma of the episode's constant force, torque
        ("gust_sigma_N", 1), ("gust_decay", 1), ("gust_drive_N", 1),  # sigma; exp(-dt/tau); sigma sqrt(1 - decay^2)
        ("observation_mode", 1),  # index in OBSERVATION_MODES
        ("measurement_size", 1), ("delay_steps", 1), ("action_history", 1),
        ("noise", 1),  # 1 with observation noise
        ("noise_position_m", 1), ("noise_orientation", 1), ("noise_velocity_m_s", 1),
        ("noise_angular_velocity_rad_s", 1),
        ("accel_lsb_per_g", 1), ("gyro_lsb_per_dps", 1), ("accel_sigma_g", 1), ("gyro_sigma_dps", 1),
        ("randomize", 1),  # 1 with randomisation
        ("randomize_ranges", 2 * len(RANDOMIZABLE)),  # (low, high) pairs in RANDOMIZABLE order; NaN: not drawn
        ("integral_bound_m_s", 1),  # the position error integral's clip; 0: off
        ("integral_radius_m", 1),  # it adds the error only within this distance of the target; inf: always
        ("control_dt_s", 1),  # the control period the integral multiplies
        ("task_observation_size", 1),  # entries of the task's block (its settings' observation layout)
    ),
)  # fmt: skip
O_FLAGS_ANY, O_DISTURB = OPTIONS.offset("any"), OPTIONS.offset("disturbance")
O_FORCE_SIGMA, O_TORQUE_SIGMA = OPTIONS.offset("force_sigma_N"), OPTIONS.offset("torque_sigma_Nm")
O_GUST_SIGMA, O_GUST_DECAY, O_GUST_DRIVE = (OPTIONS.offset(b) for b in ("gust_sigma_N", "gust_decay", "gust_drive_N"))
O_MODE, O_MEASURE_SIZE = OPTIONS.offset("observation_mode"), OPTIONS.offset("measurement_size")
O_DELAY, O_HISTORY = OPTIONS.offset("delay_steps"), OPTIONS.offset("action_history")
O_NOISE, O_NOISE_POS = OPTIONS.offset("noise"), OPTIONS.offset("noise_position_m")
O_NOISE_ORI, O_NOISE_VEL = OPTIONS.offset("noise_orientation"), OPTIONS.offset("noise_velocity_m_s")
O_NOISE_RATE = OPTIONS.offset("noise_angular_velocity_rad_s")
O_ACCEL_LSB, O_GYRO_LSB = OPTIONS.offset("accel_lsb_per_g"), OPTIONS.offset("gyro_lsb_per_dps")
O_ACCEL_SIGMA, O_GYRO_SIGMA = OPTIONS.offset("accel_sigma_g"), OPTIONS.offset("gyro_sigma_dps")
O_RANDOMIZE, O_RANGES = OPTIONS.offset("randomize"), OPTIONS.offset("randomize_ranges")
O_INTEGRAL_BOUND, O_CONTROL_DT = OPTIONS.offset("integral_bound_m_s"), OPTIONS.offset("control_dt_s")
O_TASK_OBSERVATION_SIZE = OPTIONS.offset("task_observation_size")
O_INTEGRAL_RADIUS = OPTIONS.offset("integral_radius_m")
OPTIONS_SIZE = OPTIONS.size

# ----------------------------------------------------------------------------------------------------
# One vehicle's episode: its packed model first (the physics reads it with the P_* columns), then its state.

VEHICLE = PARAMS.then(
    "vehicle",
    (
        ("hover_action", 4),  # the action that holds the episode's hover, per entry (the actuator writes it)
        ("omega_hover_rad_s", 1),
        ("motor_rad_s", 4),  # the motor speeds: the state of the motor lag
        ("disturbance", 6),  # applied: force (N, frame N), torque (N m, frame C)
        ("disturbance_constant", 6),  # the episode's constant part
        ("gust_N", 3),  # the gust force (frame N)
        ("delay_slot", 1),  # slot of the newest measurement in the delay ring
        ("history_slot", 1),  # slot of the newest action in the history ring
        ("position_error_integral_m_s", 3),  # the integral of the observed position error (frame N)
        ("episode_steps", 1),  # control steps since the episode began: its time is this times the period
    ),
)
V_HOVER_ACTION, V_OMEGA_HOVER = VEHICLE.offset("hover_action"), VEHICLE.offset("omega_hover_rad_s")
V_HOVER_ACTION_END = V_HOVER_ACTION + VEHICLE.width("hover_action")
V_MOTOR, V_DIST = VEHICLE.offset("motor_rad_s"), VEHICLE.offset("disturbance")
V_DIST_CONST, V_GUST = VEHICLE.offset("disturbance_constant"), VEHICLE.offset("gust_N")
V_RING_POS, V_HIST_POS = VEHICLE.offset("delay_slot"), VEHICLE.offset("history_slot")
V_INTEGRAL, V_STEPS = VEHICLE.offset("position_error_integral_m_s"), VEHICLE.offset("episode_steps")
#: The task's state (its width: the task's STATE), then the actuator's, then the rings close the row:
#: (delay + 1) measurements, then the action history (K x 4 float32, two a column).
V_TASK = VEHICLE.end


def vehicle_width(
    measurement_size: int, delay_steps: int, action_history: int, task_state: int = 3, actuator_state: int = 0
) -> int:
    """Columns of a vehicle row with the components' states (by default the hover task's and the motor-speed
    actuator's), its delay ring and its action history ring."""
    return V_TASK + task_state + actuator_state + (delay_steps + 1) * measurement_size + 2 * action_history


# ----------------------------------------------------------------------------------------------------
# The env-wide constants of the compiled step (one row per env): the integration, the step budget, the
# options, the nominal model (the single env's; the vector env keeps one per vehicle), then the task's row
# and the actuator's (their widths: their ROW).

CONSTANTS = Layout(
    "constants",
    (("h_s", 1), ("substeps", 1), ("max_steps", 1), ("options", OPTIONS.size), ("params", PARAMS.size)),
)
C_H, C_SUBSTEPS, C_MAX_STEPS = CONSTANTS.offset("h_s"), CONSTANTS.offset("substeps"), CONSTANTS.offset("max_steps")
C_OPTIONS, C_PARAMS = CONSTANTS.offset("options"), CONSTANTS.offset("params")
C_TASK = CONSTANTS.end

#: The single env's work row: the action (clipped by the step), the applied motor speeds (rad/s), the reward,
#: the termination code, then the weighted reward terms (their number: the task's).
SINGLE_WORK = Layout("single_work", (("action", 4), ("motor_rad_s", 4), ("reward", 1), ("termination", 1)))
W_ACTION, W_OMEGA = SINGLE_WORK.offset("action"), SINGLE_WORK.offset("motor_rad_s")
W_REWARD, W_CODE = SINGLE_WORK.offset("reward"), SINGLE_WORK.offset("termination")
W_TERMS = SINGLE_WORK.end


# ----------------------------------------------------------------------------------------------------
# The observation: one measurement (its blocks by mode), the position error integral, the action history.

OBSERVATION_MODES: tuple[str, ...] = ("euler", "rotation_matrix", "imu")

#: Blocks of the measurement of each mode, with the names of their entries (units in the names). Every mode
#: ends with the position error and the velocity, so those sit 6 and 3 entries before its end.
MEASUREMENTS: dict[str, Layout] = {
    "euler": Layout(
        "euler",
        (("euler_rad", 3), ("euler_rates_rad_s", 3), ("position_error_m", 3), ("velocity_m_s", 3)),
        frames={"position_error_m": "N", "velocity_m_s": "N"},
        entry_names={
            "euler_rad": ("roll_a_rad", "pitch_b_rad", "yaw_c_rad"),
            "euler_rates_rad_s": ("roll_rate_a_dot_rad_s", "pitch_rate_b_dot_rad_s", "yaw_rate_c_dot_rad_s"),
        },
    ),
    "rotation_matrix": Layout(
        "rotation_matrix",
        (("R_NC", 9), ("w_C_rad_s", 3), ("position_error_m", 3), ("velocity_m_s", 3)),
        frames={"w_C_rad_s": "C", "position_error_m": "N", "velocity_m_s": "N"},
        entry_names={
            "R_NC": tuple(f"R_NC_{r}{c}" for r in range(3) for c in range(3)),
            "w_C_rad_s": ("wx_C_rad_s", "wy_C_rad_s", "wz_C_rad_s"),
        },
    ),
    "imu": Layout(
        "imu",
        (("accel_C_m_s2", 3), ("gyro_C_rad_s", 3), ("position_error_m", 3), ("velocity_m_s", 3)),
        frames={"accel_C_m_s2": "C", "gyro_C_rad_s": "C", "position_error_m": "N", "velocity_m_s": "N"},
        entry_names={
            "accel_C_m_s2": ("accel_x_C_m_s2", "accel_y_C_m_s2", "accel_z_C_m_s2"),
            "gyro_C_rad_s": ("gyro_x_C_rad_s", "gyro_y_C_rad_s", "gyro_z_C_rad_s"),
        },
    ),
}
_COMMON = {
    "position_error_m": ("x_error_m", "y_error_m", "z_error_m"),
    "velocity_m_s": ("vx_m_s", "vy_m_s", "vz_m_s"),
}
for _mode, _layout in MEASUREMENTS.items():
    MEASUREMENTS[_mode] = dataclasses.replace(_layout, entry_names={**_layout.entry_names, **_COMMON})
del _mode, _layout

#: Entries of the measurement of each mode.
MEASUREMENT_SIZES: dict[str, int] = {mode: layout.size for mode, layout in MEASUREMENTS.items()}
#: The position error's first entry in every mode's measurement is this many entries before its end.
POSITION_ERROR_FROM_END = 6
assert all(m.offset("position_error_m") == m.size - POSITION_ERROR_FROM_END for m in MEASUREMENTS.values())
#: Entries of the default (Euler) observation.
EULER_SIZE = MEASUREMENT_SIZES["euler"]
#: Entries of one action (motor speed commands front, left, back, right; M1..M4 on an "x" airframe).
ACTION_SIZE = 4
ACTION_NAMES: tuple[str, ...] = ("motor_0", "motor_1", "motor_2", "motor_3")


def observation_layout(
    mode: str = "euler", integral: bool = False, action_history: int = 0, task: Layout | None = None
) -> Layout:
    """The observation's blocks: the measurement of ``mode``, the task's blocks (its ``OBSERVATION``; none
    for hover), the position error integral (3 entries, if observed), then the last ``action_history``
    actions, oldest first (4 entries each)."""
    task = task or Layout("no_task", ())
    if mode not in MEASUREMENTS:
        raise ValueError(f"observation must be one of {', '.join(map(repr, OBSERVATION_MODES))}, got {mode!r}")
    measurement = MEASUREMENTS[mode]
    history_names = tuple(f"action_t-{action_history - k}_{j}" for k in range(action_history) for j in range(4))
    return Layout(
        f"observation_{mode}",
        (
            *measurement.blocks,
            *task.blocks,
            ("position_error_integral_m_s", 3 if integral else 0),
            ("action_history", ACTION_SIZE * action_history),
        ),
        entry_names={
            **measurement.entry_names,
            **task.entry_names,
            "position_error_integral_m_s": ("x_error_integral_m_s", "y_error_integral_m_s", "z_error_integral_m_s")
            if integral
            else (),
            "action_history": history_names,
        },
        frames={**measurement.frames, **task.frames, "position_error_integral_m_s": "N"},
        descriptions={**measurement.descriptions, **task.descriptions},
    )


def action_history_slice(observation_size: int, action_history: int) -> slice:
    """Where the last ``action_history`` actions sit in an observation of ``observation_size`` entries: the
    observation's last block (:func:`observation_layout`), whatever the mode and the blocks before it."""
    return slice(observation_size - ACTION_SIZE * action_history, observation_size)


def observation_low(observation: Layout, noisy: bool, integral_bound_m_s: float | None) -> np.ndarray:
    """The lower bound of every entry of ``observation`` (the upper is its negative), float32.

    Euler angles are bounded by their branch and rotation-matrix entries by 1 (without noise, which may push
    them beyond), the position error integral by its clip bound, the action history by the action space;
    the rest is unbounded.
    """
    low = np.full(observation.size, -np.inf, dtype=np.float32)
    if not noisy and "euler_rad" in observation:
        low[observation["euler_rad"]] = (-np.pi, -np.pi / 2, -np.pi)
    if not noisy and "R_NC" in observation:
        low[observation["R_NC"]] = -1.0
    if integral_bound_m_s is not None:
        low[observation["position_error_integral_m_s"]] = -integral_bound_m_s
    low[observation["action_history"]] = -1.0
    return low
