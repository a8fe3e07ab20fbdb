"""The tracking task: follow a reference that moves with episode time (``task="track"``).

``gym.make("Quadcopter-v0", task="track", reference="figure8")``. The references are closed forms of the
episode time ``t`` (s), shifted by a time offset ``t0`` drawn per episode (``random_phase``), with ``tau = t +
t0``; each gives its position, velocity and acceleration (frame N):

============  ====================================================================================================
reference     position ``p*(tau) - centre_N`` (m); ``w = 2 pi / period_s`` (rad/s)
============  ====================================================================================================
``circle``    ``(s_x cos(w tau), s_y sin(w tau), 0)``: counter-clockwise seen from above
``figure8``   ``(s_x sin(w tau), s_y sin(2 w tau), 0)``: the 1:2 Lissajous figure eight
``lissajous`` ``(s_x sin(a w tau + phi), s_y sin(b w tau), 0)`` with ``(a, b) = lissajous_ratio``,
              ``phi = lissajous_phase_rad``
``waypoints`` straight segments at ``speed_m_s`` through ``num_waypoints`` points drawn per episode uniformly in
              ``centre_N +- waypoint_box_m``, in order and back to the first (a closed loop, flown again and
              again); the velocity jumps at each waypoint, the acceleration is 0 on the segments
============  ====================================================================================================

``(s_x, s_y) = size_m``. The periodic references stay at the height of ``centre_N``; the time offset is
uniform in ``[0, period)`` (the loop's duration for waypoints), 0 with ``random_phase=False``. Peak speed of
the periodic references: ``w sqrt(s_x^2 + (2 s_y)^2)`` for the figure eight (1.40 m/s at the defaults,
``s = 1`` m, ``period_s = 10``), ``w max(s_x, s_y)`` for the circle (:meth:`TrackTask.peak_speed_m_s`).

The observation adds, after the measurement (whose position error is taken to the reference position), the
velocity error ``v_N - v*`` (m/s, N), computed from the true state, and the reference's acceleration ``a*``
(m/s^2, N), the feed-forward of a tracking controller, and, with ``reference_lookahead=K``, the look-ahead:
the reference positions ``K`` times ahead, ``p*(tau + k dt_la) - p_N`` for ``k = 1..K`` (m, N; ``dt_la =
reference_lookahead_spacing_s``), so a policy sees where the path goes, not only where it is. The start state
is drawn around the reference at time 0 (position and velocity offsets from the reference's). An episode
terminates when the state is not finite, the vehicle is at or below ``ground_z_m``, further than
``max_position_error_m`` from the reference position (the flight volume: a ball that moves along the path), or
tilted beyond ``max_tilt_rad``.

**Tracking criterion** (:func:`tracking_rms_m`, :func:`meets_tracking_criterion`): an episode passes when it
was not terminated and the RMS of the position error ``|p_N - p*|`` over its last
:data:`CRITERION_WINDOW_S` seconds is under :data:`CRITERION_RMS_M`, on the default figure eight (peak speed
1.40 m/s).

The compiled interface is the one of :mod:`quadcopter_env.tasks.hover` (docs/extending.md).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from numba import njit

from quadcopter_env._checks import positive_integer, real_number
from quadcopter_env.layout import Layout
from quadcopter_env.physics.rotations import quat_from_euler_s
from quadcopter_env.registration import register_task
from quadcopter_env.sim.draws import next_double_s
from quadcopter_env.tasks import criteria, hover
from quadcopter_env.tasks.scene import Scene

NAME = "track"
REFERENCES = ("circle", "figure8", "lissajous", "waypoints")
#: The most waypoints a loop may have (the columns the task state keeps for them).
MAX_WAYPOINTS = 8
#: The most look-ahead points an observation may have.
MAX_LOOKAHEAD = 20
#: The tracking criterion: RMS position error (m) over the last CRITERION_WINDOW_S seconds of an episode.
CRITERION_RMS_M = 0.1
CRITERION_WINDOW_S = 5.0
#: The stricter bound the tables report beside the criterion's: how close a controller tracks, not only whether.
STRICT_RMS_M = 0.05

#: Saturation of the penalty quantities (see :class:`TrackWeights`).
POSITION_ERROR_CAP_M = 1.0
VELOCITY_ERROR_CAP_M_S = 2.0

#: Reward terms, in the order of the compiled weight vector and the ``reward_<name>`` info keys.
REWARD_TERMS: tuple[str, ...] = (
    "alive", "position_error", "velocity_error", "attitude", "yaw", "body_rate", "effort", "crash",
)  # fmt: skip
NUM_TERMS = len(REWARD_TERMS)
#: Why an episode terminated, by code (0: it did not); ``flight_volume``: too far from the reference.
TERMINATION_REASONS: tuple[str, ...] = hover.TERMINATION_REASONS


@dataclasses.dataclass(frozen=True)
class TrackWeights(hover.TermWeights):
    """Weights of the tracking reward's terms; each term is ``weight * quantity`` (penalties enter negated).

    ============== ============================================================== ========== =======
    term           quantity                                                       unit       default
    ============== ============================================================== ========== =======
    alive          1 per step survived (not terminated)                           -          1.5
    position_error ``-min(|p_N - p*|, 1)``, distance to the reference position    m          1.0
    velocity_error ``-min(|v_N - v*|, 2)``, to the reference velocity             m/s        0.05
    attitude       ``-tilt``, angle between c_z and n_z                           rad        0.1
    yaw            ``-min(|c|, 1)``, yaw wrapped to (-pi, pi] (the heading stays 0) rad        0.1
    body_rate      ``-min(|w_C|, 5)``                                             rad/s      0.02
    effort         ``-min(sum_j (action_j - hover_action_j)^2, 1)``               (action)^2 0.01
    crash          ``-1`` on the step that terminates                             -          10.0
    ============== ============================================================== ========== =======

    **Surviving always pays**, as in the hover reward: every penalty is bounded (the tilt by ``max_tilt_rad``
    while flying), and with the default weights they sum to at most 1.41 (1.47 for any tilt limit below
    pi/2), less than the alive bonus: every step alive earns at least 0.03.
    """

    alive: float = 1.5
    position_error: float = 1.0
    velocity_error: float = 0.05
    attitude: float = 0.1
    yaw: float = 0.1
    body_rate: float = 0.02
    effort: float = 0.01
    crash: float = 10.0

    TERMS: ClassVar[tuple[str, ...]] = REWARD_TERMS
    OF_TASK: ClassVar[str] = " of task 'track'"


def _not_real(value: Any) -> bool:
    """Whether ``value`` holds booleans, complex numbers or strings (which numpy would convert)."""
    return np.asarray(value).dtype.kind not in "fiu"


def _pair(value: Any, name: str, unit: str) -> np.ndarray:
    """A positive number or two as a float64 ``(2,)`` array."""
    try:
        array = np.broadcast_to(np.asarray(value, dtype=np.float64), (2,)).copy()
    except (ValueError, TypeError) as err:
        raise ValueError(f"{name} must be a positive number or 2 ({unit}), got {value!r}") from err
    if _not_real(value) or not np.all(np.isfinite(array)) or np.any(array <= 0):
        raise ValueError(f"{name} must be a positive number or 2 ({unit}), got {value!r}")
    return array


#: The Lissajous reference's default frequencies (units of w) and phase of x (rad).
_DEFAULT_RATIO, _DEFAULT_PHASE_RAD = (3.0, 2.0), math.pi / 2


@dataclasses.dataclass(frozen=True, eq=False)
class TrackTask:
    """Follow a reference path (module docstring): its shape, where an episode starts and where it ends.

    Attributes:
        reference: ``"circle"``, ``"figure8"``, ``"lissajous"`` or ``"waypoints"``.
        size_m: half extents ``(s_x, s_y)`` of the periodic references along x and y (m), one number or two.
        period_s: period of the periodic references (s); ``w = 2 pi / period_s``.
        lissajous_ratio: the Lissajous frequencies ``(a, b)`` in units of ``w`` (positive whole numbers, so that
            the curve closes over ``period_s``); ``reference="lissajous"`` only.
        lissajous_phase_rad: the Lissajous phase ``phi`` of x (rad); ``reference="lissajous"`` only.
        speed_m_s: speed along the waypoint loop (m/s).
        num_waypoints: waypoints of a loop, 2 to :data:`MAX_WAYPOINTS`.
        waypoint_box_m: waypoints are uniform in ``centre_N +- waypoint_box_m`` per axis (m), scalar or 3.
        centre_N: centre of the path (m, frame N); its z is the height of the periodic references.
        random_phase: draw the time offset ``t0`` per episode (uniform over one period or loop); False: 0.
        max_tilt_rad: terminate when the thrust axis tilts further than this from vertical (rad).
        max_position_error_m: terminate when further than this from the reference position (m).
        ground_z_m: terminate when the centre of mass is at or below this height (m).
        start_position_m: start position offset from the reference's, uniform in +- this per axis (m).
        start_euler_rad: start roll, pitch, yaw, uniform in +- this per angle (rad).
        start_velocity_m_s: start velocity offset from the reference's, uniform in +- this per axis (m/s, N).
        start_body_rate_rad_s: start body rates, uniform in +- this per axis (rad/s, frame C).
        reference_lookahead: ``K``, the future reference positions the observation adds (0 to
            :data:`MAX_LOOKAHEAD`; 0: none, the default).
        reference_lookahead_spacing_s: the time between two look-ahead points (s), the first one this far ahead.
    """

    reference: str = "figure8"
    size_m: Any = 1.0
    period_s: float = 10.0
    lissajous_ratio: Any = _DEFAULT_RATIO
    lissajous_phase_rad: float = _DEFAULT_PHASE_RAD
    speed_m_s: float = 1.0
    num_waypoints: int = 4
    waypoint_box_m: Any = (1.0, 1.0, 0.3)
    centre_N: Any = (0.0, 0.0, 1.0)
    random_phase: bool = True
    max_tilt_rad: float = 1.0
    max_position_error_m: float = 1.5
    ground_z_m: float = 0.0
    start_position_m: Any = 0.2
    start_euler_rad: Any = (0.2, 0.2, 0.3)
    start_velocity_m_s: Any = 0.2
    start_body_rate_rad_s: Any = 0.5
    reference_lookahead: int = 0
    reference_lookahead_spacing_s: float = 0.1

    def __post_init__(self) -> None:
        if not isinstance(self.reference, str) or self.reference not in REFERENCES:
            raise ValueError(f"reference must be one of {', '.join(map(repr, REFERENCES))}, got {self.reference!r}")
        object.__setattr__(self, "size_m", _pair(self.size_m, "size_m", "m"))
        object.__setattr__(self, "period_s", real_number("period_s", self.period_s, unit="s", positive=True))
        given_ratio = self.lissajous_ratio
        object.__setattr__(self, "lissajous_ratio", _pair(self.lissajous_ratio, "lissajous_ratio", "in units of w"))
        phase = real_number("lissajous_phase_rad", self.lissajous_phase_rad, unit="rad")
        object.__setattr__(self, "lissajous_phase_rad", phase)
        if self.reference != "lissajous" and (
            np.any(self.lissajous_ratio != _DEFAULT_RATIO) or self.lissajous_phase_rad != _DEFAULT_PHASE_RAD
        ):
            raise ValueError(
                f"lissajous_ratio, lissajous_phase_rad shape only reference='lissajous' (the {self.reference!r} "
                "has its own); drop them or pass reference='lissajous'"
            )
        # Whole frequencies (in units of w) close the curve over period_s, the span random_phase draws over.
        if np.any(self.lissajous_ratio != np.round(self.lissajous_ratio)):
            raise ValueError(
                f"lissajous_ratio must be whole numbers (a, b) so that the curve closes over period_s, got "
                f"{given_ratio!r}; scale period_s instead"
            )
        object.__setattr__(self, "speed_m_s", real_number("speed_m_s", self.speed_m_s, unit="m/s", positive=True))
        k = positive_integer("num_waypoints", self.num_waypoints)
        if not 2 <= k <= MAX_WAYPOINTS:
            raise ValueError(f"num_waypoints must lie in 2..{MAX_WAYPOINTS}, got {self.num_waypoints!r}")
        object.__setattr__(self, "num_waypoints", k)
        object.__setattr__(self, "waypoint_box_m", hover._as_axes(self.waypoint_box_m, "waypoint_box_m", "m"))
        centre = np.asarray(self.centre_N, dtype=np.float64) if not _not_real(self.centre_N) else None
        if centre is None or centre.shape != (3,) or not np.all(np.isfinite(centre)):
            raise ValueError(f"centre_N must be 3 finite numbers (m), got {self.centre_N!r}")
        object.__setattr__(self, "centre_N", centre)
        if not isinstance(self.random_phase, (bool, np.bool_)):
            raise ValueError(f"random_phase must be True or False, got {self.random_phase!r}")
        object.__setattr__(self, "random_phase", bool(self.random_phase))
        object.__setattr__(self, "max_tilt_rad", real_number("max_tilt_rad", self.max_tilt_rad, unit="rad"))
        if not (0.0 < self.max_tilt_rad <= math.pi):
            raise ValueError(f"max_tilt_rad must lie in (0, pi] (pi: no tilt termination), got {self.max_tilt_rad!r}")
        error = real_number("max_position_error_m", self.max_position_error_m, unit="m", positive=True)
        object.__setattr__(self, "max_position_error_m", error)
        object.__setattr__(self, "ground_z_m", real_number("ground_z_m", self.ground_z_m, unit="m"))
        for name, unit in (
            ("start_position_m", "m"), ("start_euler_rad", "rad"), ("start_velocity_m_s", "m/s"),
            ("start_body_rate_rad_s", "rad/s"),
        ):  # fmt: skip
            object.__setattr__(self, name, hover._as_axes(getattr(self, name), name, unit))
        if np.any(self.start_euler_rad[:2] >= self.max_tilt_rad):
            raise ValueError("start_euler_rad roll/pitch ranges must stay below max_tilt_rad")
        if float(np.linalg.norm(self.start_position_m)) >= self.max_position_error_m:
            raise ValueError("start_position_m must stay inside max_position_error_m (the start box's corner too)")
        if (
            isinstance(self.reference_lookahead, (bool, np.bool_))
            or not isinstance(self.reference_lookahead, (int, np.integer))
            or not 0 <= self.reference_lookahead <= MAX_LOOKAHEAD
        ):
            raise ValueError(
                f"reference_lookahead must be a whole number of points in 0..{MAX_LOOKAHEAD}, got "
                f"{self.reference_lookahead!r}"
            )
        object.__setattr__(self, "reference_lookahead", int(self.reference_lookahead))
        spacing = real_number(
            "reference_lookahead_spacing_s", self.reference_lookahead_spacing_s, unit="s", positive=True
        )
        object.__setattr__(self, "reference_lookahead_spacing_s", spacing)
        lowest = self.centre_N[2] - (self.waypoint_box_m[2] if self.reference == "waypoints" else 0.0)
        if lowest - self.start_position_m[2] <= self.ground_z_m:
            raise ValueError(
                "the path's start box reaches the ground: raise centre_N[2] or shrink start_position_m[2]"
                + (" or waypoint_box_m[2]" if self.reference == "waypoints" else "")
            )

    # The periodic references as one Lissajous form: x = s_x sin(a w tau + phi), y = s_y sin(b w tau).
    def lissajous(self) -> tuple[float, float, float]:
        """``(a, b, phi)`` of the reference's Lissajous form (the circle: (1, 1, pi/2); figure8: (1, 2, 0))."""
        if self.reference == "circle":
            return 1.0, 1.0, math.pi / 2
        if self.reference == "figure8":
            return 1.0, 2.0, 0.0
        return float(self.lissajous_ratio[0]), float(self.lissajous_ratio[1]), self.lissajous_phase_rad

    def peak_speed_m_s(self) -> float:
        """The reference's highest speed (m/s): ``speed_m_s`` for waypoints, else the maximum over one period
        (sampled at 10^5 points, for the general Lissajous; closed forms for the circle and figure eight)."""
        w = 2.0 * math.pi / self.period_s
        sx, sy = self.size_m
        if self.reference == "waypoints":
            return self.speed_m_s
        if self.reference == "circle":
            return w * float(max(sx, sy))
        if self.reference == "figure8":
            return w * math.hypot(sx, 2.0 * sy)
        a, b, phi = self.lissajous()
        tau = np.linspace(0.0, self.period_s * max(1.0, 1.0 / min(a, b)), 100_001)
        return float(np.max(np.hypot(sx * a * w * np.cos(a * w * tau + phi), sy * b * w * np.cos(b * w * tau))))

    def start_ranges(self) -> np.ndarray:
        """Packed start ranges ``(4, 3)``: position, Euler angles, velocity, body rates (as the hover task's)."""
        return np.array(
            [self.start_position_m, self.start_euler_rad, self.start_velocity_m_s, self.start_body_rate_rad_s],
            dtype=np.float64,
        )

    def sample_start(self, rng: np.random.Generator, state: np.ndarray | None = None) -> np.ndarray:
        """Draw one episode (the compiled :func:`initial_s`, draw for draw): the waypoints (``3 K`` uniforms in
        [-1, 1), if any), the time offset (one uniform in [0, 1), if ``random_phase``), then the 12 start draws
        around the reference at time 0. ``state`` (the vehicle's task state) gets the draws and the reference
        at time 0; the start state is returned."""
        task_state = np.zeros(STATE_SIZE) if state is None else state
        r = row(self, TrackWeights())
        for j in range(STATE_SIZE):
            task_state[j] = 0.0
        if self.reference == "waypoints":
            u = rng.uniform(-1.0, 1.0, size=3 * self.num_waypoints)
            task_state[_WAYPOINTS : _WAYPOINTS + u.size] = np.tile(self.centre_N, self.num_waypoints) + u * np.tile(
                self.waypoint_box_m, self.num_waypoints
            )
        _loop_s(r, task_state)
        if self.random_phase:
            task_state[_OFFSET] = rng.random() * task_state[_LOOP]
        reference_s(r, 0.0, task_state)
        x = np.empty(13)
        hover.start_state_s(rng.uniform(-1.0, 1.0, size=12), task_state[_REF : _REF + 3], self.start_ranges(), x)
        x[3:6] += task_state[_REF_V : _REF_V + 3]
        return x


# ----------------------------------------------------------------------------------------------------
# The compiled task interface (the step composes it; see quadcopter_env/tasks/hover.py's docstring).

#: The task's env-wide row.
ROW = Layout(
    "track_row",
    (
        ("centre_N", 3), ("size_m", 2), ("omega_rad_s", 1), ("ratio", 2), ("phase_rad", 1), ("period_s", 1),
        ("waypoints", 1), ("num_waypoints", 1), ("waypoint_box_m", 3), ("speed_m_s", 1), ("random_phase", 1),
        ("max_tilt_rad", 1), ("max_position_error_m", 1), ("ground_z_m", 1), ("weights", NUM_TERMS),
        ("start_ranges", 12), ("lookahead", 1), ("lookahead_spacing_s", 1),
    ),
)  # fmt: skip
ROW_SIZE = ROW.size
#: Per vehicle: the reference at the current time (position first: the measurement's position error is
#: taken to it), then the episode's draws: the time offset, the loop's duration and the waypoints, then the
#: shifted time ``tau`` of the reference (the look-ahead starts from it).
STATE = Layout(
    "track_state",
    (
        ("reference_N", 3), ("reference_velocity_N_m_s", 3), ("reference_acceleration_N_m_s2", 3),
        ("time_offset_s", 1), ("loop_s", 1), ("waypoints_N", 3 * MAX_WAYPOINTS), ("reference_time_s", 1),
    ),
)  # fmt: skip
STATE_SIZE = STATE.size
#: After the measurement: the velocity error to the reference (true state), then the reference's acceleration
#: (the feed-forward a tracking controller needs: without it a policy lags the path).
OBSERVATION = Layout(
    "track_observation",
    (("velocity_error_m_s", 3), ("reference_acceleration_m_s2", 3)),
    frames={"velocity_error_m_s": "N", "reference_acceleration_m_s2": "N"},
    entry_names={
        "velocity_error_m_s": ("vx_error_m_s", "vy_error_m_s", "vz_error_m_s"),
        "reference_acceleration_m_s2": ("ax_reference_m_s2", "ay_reference_m_s2", "az_reference_m_s2"),
    },
    descriptions={
        "velocity_error_m_s": "velocity error v_N - v* to the moving reference",
        "reference_acceleration_m_s2": "the reference's acceleration a* (feed-forward)",
    },
)
OBSERVATION_SIZE = OBSERVATION.size


def observation_layout(task: TrackTask) -> Layout:
    """The task's observation block for ``task``: :data:`OBSERVATION`, then one block per look-ahead point,
    ``lookahead_<k>_m`` (``p*(tau + k dt_la) - p_N``, m, frame N)."""
    k_max = task.reference_lookahead
    if k_max == 0:
        return OBSERVATION
    names = [f"lookahead_{k}_m" for k in range(1, k_max + 1)]
    return Layout(
        "track_observation",
        (*OBSERVATION.blocks, *((name, 3) for name in names)),
        frames={**OBSERVATION.frames, **dict.fromkeys(names, "N")},
        entry_names={
            **OBSERVATION.entry_names,
            **{name: tuple(f"{a}_lookahead_{k}_m" for a in "xyz") for k, name in enumerate(names, 1)},
        },
        descriptions={
            **OBSERVATION.descriptions,
            **{
                name: f"look-ahead point {k}: the reference position {k * task.reference_lookahead_spacing_s:g} s "
                "ahead minus the vehicle's, p*(t + k dt_la) - p_N"
                for k, name in enumerate(names, 1)
            },
        },
    )


SETTINGS = TrackTask
WEIGHTS = TrackWeights

_CENTRE, _SIZE, _OMEGA, _RATIO, _PHASE, _PERIOD = (
    ROW.offset(b) for b in ("centre_N", "size_m", "omega_rad_s", "ratio", "phase_rad", "period_s")
)
_IS_WAYPOINTS, _NUM_WP, _BOX, _SPEED, _RANDOM = (
    ROW.offset(b) for b in ("waypoints", "num_waypoints", "waypoint_box_m", "speed_m_s", "random_phase")
)
_TILT, _MAX_ERROR, _GROUND = ROW.offset("max_tilt_rad"), ROW.offset("max_position_error_m"), ROW.offset("ground_z_m")
_WEIGHTS, _RANGES = ROW.offset("weights"), ROW.offset("start_ranges")
_LOOKAHEAD, _SPACING = ROW.offset("lookahead"), ROW.offset("lookahead_spacing_s")
_REF, _REF_V, _REF_A = (
    STATE.offset(b) for b in ("reference_N", "reference_velocity_N_m_s", "reference_acceleration_N_m_s2")
)
_OFFSET, _LOOP, _WAYPOINTS = STATE.offset("time_offset_s"), STATE.offset("loop_s"), STATE.offset("waypoints_N")
_TAU = STATE.offset("reference_time_s")


def row(task: TrackTask, weights: TrackWeights) -> np.ndarray:
    """The task's packed row (:data:`ROW`) for the kernels."""
    a, b, phi = task.lissajous()
    return ROW.pack(
        centre_N=task.centre_N,
        size_m=task.size_m,
        omega_rad_s=2.0 * math.pi / task.period_s,
        ratio=(a, b),
        phase_rad=phi,
        period_s=task.period_s,
        waypoints=float(task.reference == "waypoints"),
        num_waypoints=task.num_waypoints,
        waypoint_box_m=task.waypoint_box_m,
        speed_m_s=task.speed_m_s,
        random_phase=float(task.random_phase),
        max_tilt_rad=task.max_tilt_rad,
        max_position_error_m=task.max_position_error_m,
        ground_z_m=task.ground_z_m,
        weights=weights.as_array(),
        start_ranges=task.start_ranges().ravel(),
        lookahead=task.reference_lookahead,
        lookahead_spacing_s=task.reference_lookahead_spacing_s,
    )


@njit(cache=True, inline="always")
def _segment_m(state: np.ndarray, k: int, n: int) -> tuple[float, float, float, float]:
    """The segment from waypoint ``k`` to the next (of ``n``, the last back to the first): its vector (m, N)
    and length (m)."""
    a, b = _WAYPOINTS + 3 * k, _WAYPOINTS + 3 * ((k + 1) % n)
    dx, dy, dz = state[b] - state[a], state[b + 1] - state[a + 1], state[b + 2] - state[a + 2]
    return dx, dy, dz, math.sqrt(dx * dx + dy * dy + dz * dz)


@njit(cache=True, inline="always")
def _loop_s(row: np.ndarray, state: np.ndarray) -> None:
    """The episode's loop duration into ``state``: the period, or the waypoint loop's length over the speed."""
    if row[_IS_WAYPOINTS] == 0.0:
        state[_LOOP] = row[_PERIOD]
        return
    n, length = int(row[_NUM_WP]), 0.0
    for k in range(n):
        length += _segment_m(state, k, n)[3]
    state[_LOOP] = length / row[_SPEED]


@njit(cache=True, inline="always")
def _loop_segment_s(row: np.ndarray, tau_s: float, state: np.ndarray) -> tuple[int, float]:
    """Where the waypoint loop is at time ``tau_s``: the segment's index and the fraction of it flown (constant
    speed along each segment); ``(-1, 0)`` when every waypoint is in one place."""
    n, loop = int(row[_NUM_WP]), state[_LOOP]
    if loop <= 0.0:
        return -1, 0.0
    s_m = (tau_s % loop) * row[_SPEED]  # the distance flown along the loop
    for k in range(n):
        length = _segment_m(state, k, n)[3]
        if s_m <= length or k == n - 1:
            return k, (min(s_m / length, 1.0) if length > 0.0 else 0.0)
        s_m -= length
    return n - 1, 1.0  # not reached: the last segment takes the rest


@njit(cache=True, inline="always")
def _waypoint_reference_s(row: np.ndarray, tau_s: float, state: np.ndarray) -> None:
    """The waypoint loop at time ``tau_s`` into the reference columns (constant speed along each segment)."""
    for j in range(3):
        state[_REF + j] = state[_WAYPOINTS + j]
        state[_REF_V + j] = 0.0
        state[_REF_A + j] = 0.0
    k, f = _loop_segment_s(row, tau_s, state)
    if k < 0:  # every waypoint in one place: hold it
        return
    n, speed = int(row[_NUM_WP]), row[_SPEED]
    dx, dy, dz, length = _segment_m(state, k, n)
    a = _WAYPOINTS + 3 * k
    state[_REF], state[_REF + 1], state[_REF + 2] = state[a] + f * dx, state[a + 1] + f * dy, state[a + 2] + f * dz
    if length > 0.0:
        state[_REF_V], state[_REF_V + 1], state[_REF_V + 2] = (
            speed * dx / length, speed * dy / length, speed * dz / length,
        )  # fmt: skip


@njit(cache=True, inline="always")
def _position_at_m(row: np.ndarray, tau_s: float, state: np.ndarray) -> tuple[float, float, float]:
    """The reference position (m, N) at shifted time ``tau_s``: what :func:`reference_s` writes, operation for
    operation, without writing the state (the look-ahead's points)."""
    if row[_IS_WAYPOINTS] == 0.0:
        ax, ay = row[_RATIO] * row[_OMEGA] * tau_s + row[_PHASE], row[_RATIO + 1] * row[_OMEGA] * tau_s
        return (
            row[_CENTRE] + row[_SIZE] * math.sin(ax), row[_CENTRE + 1] + row[_SIZE + 1] * math.sin(ay), row[_CENTRE + 2]
        )  # fmt: skip
    k, f = _loop_segment_s(row, tau_s, state)
    if k < 0:
        return state[_WAYPOINTS], state[_WAYPOINTS + 1], state[_WAYPOINTS + 2]
    dx, dy, dz, _ = _segment_m(state, k, int(row[_NUM_WP]))
    a = _WAYPOINTS + 3 * k
    return state[a] + f * dx, state[a + 1] + f * dy, state[a + 2] + f * dz


@njit(cache=True, _nrt=False)
def reference_s(row: np.ndarray, t_s: float, state: np.ndarray) -> None:
    """The reference at episode time ``t_s`` (shifted by the episode's time offset): position, velocity and
    acceleration, frame N (module docstring)."""
    tau = t_s + state[_OFFSET]
    state[_TAU] = tau
    if row[_IS_WAYPOINTS] != 0.0:
        _waypoint_reference_s(row, tau, state)
        return
    w, sx, sy = row[_OMEGA], row[_SIZE], row[_SIZE + 1]
    wa, wb = row[_RATIO] * w, row[_RATIO + 1] * w
    ax, ay = wa * tau + row[_PHASE], wb * tau
    state[_REF] = row[_CENTRE] + sx * math.sin(ax)
    state[_REF + 1] = row[_CENTRE + 1] + sy * math.sin(ay)
    state[_REF + 2] = row[_CENTRE + 2]
    state[_REF_V] = sx * wa * math.cos(ax)
    state[_REF_V + 1] = sy * wb * math.cos(ay)
    state[_REF_V + 2] = 0.0
    state[_REF_A] = -sx * wa * wa * math.sin(ax)
    state[_REF_A + 1] = -sy * wb * wb * math.sin(ay)
    state[_REF_A + 2] = 0.0


@njit(cache=True, inline="always")
def _uniform_s(next_double: Any, rng_state: Any) -> float:
    """One uniform number in [-1, 1): what ``rng.uniform(-1, 1)`` draws."""
    return -1.0 + 2.0 * next_double_s(next_double, rng_state)


@njit(cache=True, _nrt=False)
def initial_s(row: np.ndarray, next_double: Any, rng_state: Any, x: np.ndarray, state: np.ndarray) -> None:
    """Draw an episode: :meth:`TrackTask.sample_start`, draw for draw (the waypoints, the time offset, then
    the start state around the reference at time 0, as the hover task draws its start around the target)."""
    for j in range(STATE_SIZE):
        state[j] = 0.0
    if row[_IS_WAYPOINTS] != 0.0:
        for k in range(int(row[_NUM_WP])):
            for j in range(3):
                state[_WAYPOINTS + 3 * k + j] = row[_CENTRE + j] + _uniform_s(next_double, rng_state) * row[_BOX + j]
    _loop_s(row, state)
    if row[_RANDOM] != 0.0:
        state[_OFFSET] = next_double_s(next_double, rng_state) * state[_LOOP]
    reference_s(row, 0.0, state)
    r = row[_RANGES : _RANGES + 12]
    for j in range(3):
        x[j] = state[_REF + j] + _uniform_s(next_double, rng_state) * r[j]
    e0 = _uniform_s(next_double, rng_state) * r[3]
    e1 = _uniform_s(next_double, rng_state) * r[4]
    e2 = _uniform_s(next_double, rng_state) * r[5]
    for j in range(3):
        x[3 + j] = _uniform_s(next_double, rng_state) * r[6 + j] + state[_REF_V + j]
    for j in range(3):
        x[10 + j] = _uniform_s(next_double, rng_state) * r[9 + j]
    x[6], x[7], x[8], x[9] = quat_from_euler_s(e0, e1, e2)


@njit(cache=True, _nrt=False)
def observation_s(row: np.ndarray, state: np.ndarray, x: np.ndarray, obs: np.ndarray) -> None:
    """The velocity error ``v_N - v*`` (m/s, N), the reference acceleration ``a*`` (m/s^2, N), then the
    look-ahead points ``p*(tau + k dt_la) - p_N`` (m, N), if any (:func:`observation_layout`)."""
    for j in range(3):
        obs[j] = x[3 + j] - state[_REF_V + j]
        obs[3 + j] = state[_REF_A + j]
    for k in range(int(row[_LOOKAHEAD])):
        px, py, pz = _position_at_m(row, state[_TAU] + (k + 1) * row[_SPACING], state)
        at = OBSERVATION_SIZE + 3 * k
        obs[at], obs[at + 1], obs[at + 2] = px - x[0], py - x[1], pz - x[2]


@njit(cache=True, _nrt=False)
def terminal_s(row: np.ndarray, state: np.ndarray, x: np.ndarray, tilt: float) -> int:
    """0 while flying, else the index in :data:`TERMINATION_REASONS` of the first failure found."""
    for j in range(13):
        if not math.isfinite(x[j]):
            return 1
    if x[2] <= row[_GROUND]:
        return 2
    ex, ey, ez = x[0] - state[_REF], x[1] - state[_REF + 1], x[2] - state[_REF + 2]
    if math.sqrt(ex * ex + ey * ey + ez * ez) > row[_MAX_ERROR]:
        return 3
    return 4 if tilt > row[_TILT] else 0


@njit(cache=True, inline="always")
def _effort_s(action: np.ndarray, action_hover: np.ndarray) -> float:
    """``sum_j (action_j - hover_j)^2``: the action's distance from the one that holds the hover (the
    actuator's, per entry)."""
    effort = 0.0
    for j in range(4):
        effort += (action[j] - action_hover[j]) ** 2
    return effort


@njit(cache=True, _nrt=False)
def reward_terms_s(
    row: np.ndarray,
    state: np.ndarray,
    x: np.ndarray,
    action: np.ndarray,
    action_hover: np.ndarray,
    terminated: bool,
    terms: np.ndarray,
    yaw: float,
    tilt: float,
) -> float:
    """Write each weighted term (order :data:`REWARD_TERMS`, :class:`TrackWeights`) into ``terms``; return
    their sum."""
    w = row[_WEIGHTS : _WEIGHTS + NUM_TERMS]
    ex, ey, ez = x[0] - state[_REF], x[1] - state[_REF + 1], x[2] - state[_REF + 2]
    dx, dy, dz = x[3] - state[_REF_V], x[4] - state[_REF_V + 1], x[5] - state[_REF_V + 2]
    terms[0] = 0.0 if terminated else w[0]
    terms[1] = -w[1] * min(math.sqrt(ex * ex + ey * ey + ez * ez), POSITION_ERROR_CAP_M)
    terms[2] = -w[2] * min(math.sqrt(dx * dx + dy * dy + dz * dz), VELOCITY_ERROR_CAP_M_S)
    terms[3] = -w[3] * tilt
    terms[4] = -w[4] * min(abs(yaw), hover.YAW_CAP_RAD)
    terms[5] = -w[5] * min(math.sqrt(x[10] * x[10] + x[11] * x[11] + x[12] * x[12]), hover.BODY_RATE_CAP_RAD_S)
    terms[6] = -w[6] * min(_effort_s(action, action_hover), hover.EFFORT_CAP)
    terms[7] = -w[7] if terminated else 0.0
    total = 0.0
    for j in range(NUM_TERMS):
        total += terms[j]
    return total


# ----------------------------------------------------------------------------------------------------
# Analysis: the reference over an episode and the tracking criterion.


@njit(cache=True)
def _reference_rows(row: np.ndarray, state: np.ndarray, times_s: np.ndarray, out: np.ndarray) -> None:
    work = state.copy()
    for i in range(times_s.shape[0]):
        reference_s(row, times_s[i], work)
        for j in range(9):
            out[i, j] = work[j]


def reference_path(task: TrackTask, task_state: np.ndarray, times_s: np.ndarray) -> np.ndarray:
    """The reference of the episode whose draws ``task_state`` holds (the vehicle's task state, e.g.
    ``env.unwrapped.task_state`` after a reset) at episode times ``times_s``: ``(T, 9)`` position (m),
    velocity (m/s) and acceleration (m/s^2), frame N; the compiled :func:`reference_s`."""
    times = np.ascontiguousarray(times_s, dtype=np.float64).reshape(-1)
    out = np.empty((times.size, 9))
    _reference_rows(row(task, TrackWeights()), np.ascontiguousarray(task_state, dtype=np.float64), times, out)
    return out


def lookahead_path(task: TrackTask, task_state: np.ndarray, times_s: np.ndarray) -> np.ndarray:
    """The look-ahead points the policy sees at episode times ``times_s``: ``(T, K, 3)`` the reference
    positions ``p*(t + k dt_la)``, ``k = 1..K`` (m, N; K = ``reference_lookahead``, 0 columns without it),
    from the episode's draws ``task_state`` (:func:`reference_path`). The replay draws them."""
    times = np.ascontiguousarray(times_s, dtype=np.float64).reshape(-1)
    ahead_s = task.reference_lookahead_spacing_s * np.arange(1, task.reference_lookahead + 1)
    points = reference_path(task, task_state, (times[:, None] + ahead_s[None, :]).reshape(-1))[:, :3]
    return points.reshape(times.size, task.reference_lookahead, 3)


def tracking_rms_m(position_error_m: np.ndarray, control_hz: float, window_s: float = CRITERION_WINDOW_S) -> float:
    """RMS (m) of the position error norms ``position_error_m`` (``(T,)``, one per step, or ``(T, 3)``
    vectors) over the last ``window_s`` seconds (all of them if the episode is shorter)."""
    e = np.asarray(position_error_m, dtype=np.float64)
    norms = np.linalg.norm(e, axis=-1) if e.ndim == 2 else e
    if norms.size == 0:
        raise ValueError("tracking_rms_m needs at least one step's position error")
    steps = max(1, round(window_s * control_hz))
    return float(np.sqrt(np.mean(norms[-steps:] ** 2)))


def meets_tracking_criterion(position_error_m: np.ndarray, terminated: bool, control_hz: float) -> bool:
    """The tracking criterion (module docstring): not terminated and :func:`tracking_rms_m` under
    :data:`CRITERION_RMS_M` over the last :data:`CRITERION_WINDOW_S` seconds."""
    return not terminated and tracking_rms_m(position_error_m, control_hz) < CRITERION_RMS_M


# ----------------------------------------------------------------------------------------------------
# Evaluation: the tracking criterion and the suites that fly it (quadcopter_env.tasks.criteria).

#: First episode seeds of the tracking suites: held out from every training run.
TRACK_SEED = 5_000_000
TRACK_ROBUST_SEED = 6_000_000
TRACK_FAST_SEED = 8_000_000
TRACK_WAYPOINTS_SEED = 9_000_000
#: The fast suite's figure eight: 1 m half extents, the period that gives a peak speed of 3.0 m/s
#: (``w sqrt(1 + 4) = 3``).
FAST_PEAK_M_S = 3.0
FAST_PERIOD_S = 2.0 * math.pi * math.sqrt(5.0) / FAST_PEAK_M_S


@dataclasses.dataclass(frozen=True)
class TrackingEvaluation(criteria.Evaluation):
    """The tracking criterion applied to a rollout: the hover evaluation's figures (distances to the moving
    reference) and the RMS distance over the window that decides each episode."""

    ss_error_rms_mean_m: float = math.nan  #: mean over surviving episodes of their RMS distance in the window
    ss_error_rms_max_m: float = math.nan  #: largest RMS distance in the window over surviving episodes
    #: episodes not terminated whose RMS distance in the window is under the strict bound (``strict_rms_m``)
    strict_successes: int = 0
    #: (n,) RMS distance in the window (NaN: terminated)
    episode_error_rms_m: np.ndarray = dataclasses.field(default=None, repr=False)  # type: ignore[assignment]


@dataclasses.dataclass(frozen=True)
class TrackingCriterion(criteria.Criterion):
    """When an episode tracks its moving reference, and how many must (module docstring; :func:`tracking_rms_m`).

    ====================  =======================================================================  =====  ========
    attribute             meaning                                                                  unit   default
    ====================  =======================================================================  =====  ========
    ``name``              the criterion's name in ``metrics.json``                                 -      tracking
    ``window_s``          the final part of the episode that is judged                             s      5.0
    ``rms_m``             the RMS of the distance ``|p_N - p*|`` to the reference over the window  m      0.1
                          must stay under this (and the episode must not be terminated)
    ``success_fraction``  the share of episodes that must succeed (95 of 100)                      -      0.95
    ``strict_rms_m``      the stricter bound reported beside (``strict_successes``; not judged)    m      0.05
    ====================  =======================================================================  =====  ========
    """

    name: str = "tracking"
    window_s: float = CRITERION_WINDOW_S
    rms_m: float = CRITERION_RMS_M
    success_fraction: float = 0.95
    strict_rms_m: float = STRICT_RMS_M
    HEADLINE: ClassVar[str] = "ss_error_rms_mean_m"
    HEADLINE_TEXT: ClassVar[str] = "ss rms error"
    LABEL: ClassVar[str] = "track"
    EVALUATION_TYPE: ClassVar[type[criteria.Evaluation]] = TrackingEvaluation

    #: Columns of :meth:`format_table`, units in brackets.
    TABLE_HEADERS: ClassVar[tuple[str, ...]] = (
        "controller",
        LABEL,
        "pass",
        "crash",
        f"rms < {STRICT_RMS_M:g} m",
        "ss rms mean (m)",
        "ss rms max (m)",
        "ss error max (m)",
        "motor effort",
    )

    def judge(self, run: criteria.Rollout, name: str = "", seed: int = criteria.EVAL_SEED) -> TrackingEvaluation:
        """Not terminated, and the RMS distance to the reference over the last ``window_s``
        (:func:`tracking_rms_m`) under ``rms_m``, for every episode of ``run``."""
        window = criteria.window_figures(run, self.window_s)
        survived = ~run.terminated
        control_hz = 1.0 / run.dt
        rms = np.array(
            [
                tracking_rms_m(run.error_m[: run.steps_flown[i], i], control_hz, self.window_s)
                for i in range(run.error_m.shape[1])
            ]
        )
        success = survived & (rms < self.rms_m)
        base = criteria.evaluation(run, name, seed, success, self.required_successes(success.size), window)
        return TrackingEvaluation(
            **{f.name: getattr(base, f.name) for f in dataclasses.fields(criteria.Evaluation)},
            ss_error_rms_mean_m=float(rms[survived].mean()) if survived.any() else math.nan,
            ss_error_rms_max_m=float(rms[survived].max()) if survived.any() else math.nan,
            episode_error_rms_m=np.where(survived, rms, np.nan),
            strict_successes=int(np.count_nonzero(survived & (rms < self.strict_rms_m))),
        )

    def format_table(self, results: Sequence[criteria.Evaluation]) -> str:
        """A plain-text table of tracking evaluations, one row each (:data:`TABLE_HEADERS`), and a legend."""
        rows = [
            (
                r.name,
                *criteria.outcome_cells(r),
                f"{getattr(r, 'strict_successes', 0)}/{r.episodes}",
                criteria.figure(getattr(r, "ss_error_rms_mean_m", math.nan)),
                criteria.figure(getattr(r, "ss_error_rms_max_m", math.nan)),
                criteria.figure(r.ss_error_max_m),
                f"{r.motor_effort:.3g}",
            )
            for r in results
        ]
        legend = (
            f"track (the tracking criterion): not terminated, and over the last {self.window_s:g} s the RMS "
            f"distance to the moving reference under {self.rms_m} m; pass: {self.success_fraction:.0%} of "
            f"episodes. rms < {self.strict_rms_m:g} m: the episodes that meet it with the stricter bound (reported, "
            "not judged). ss: over that window, episodes not terminated. motor effort: mean |omega - omega_hover| / "
            "omega_hover."
        )
        return "\n".join([*criteria.format_columns(self.TABLE_HEADERS, rows), legend])


CRITERION = TrackingCriterion()

#: The robust suite's perturbations: the randomised vehicle, the constant and gust force and torque, the noise.
ROBUST_ENV = {"randomize": "cf2x", "disturbance": "l2f", "observation_noise": "l2f"}

#: The tracking suites (``agents.evaluate --suite``): the default figure eight on the nominal cf2x; the same
#: with the ``robust`` suite's perturbations; a figure eight at 3.0 m/s peak under them; random waypoint
#: loops under them.
SUITES: tuple[criteria.Suite, ...] = (
    criteria.Suite(
        "track",
        TRACK_SEED,
        {"model": "cf2x", "task": NAME, "reference": "figure8"},
        "cf2x nominal, tracking {task}",
        CRITERION.name,
    ),
    criteria.Suite(
        "track_robust",
        TRACK_ROBUST_SEED,
        {"model": "cf2x", "task": NAME, "reference": "figure8", **ROBUST_ENV},
        "{task}, as the track suite, with the robust suite's vehicle, force and torque, and noise",
        CRITERION.name,
    ),
    criteria.Suite(
        "track_fast",
        TRACK_FAST_SEED,
        {"model": "cf2x", "task": NAME, "reference": "figure8", "period_s": FAST_PERIOD_S, **ROBUST_ENV},
        "{task}, with the robust suite's vehicle, force and torque, and noise",
        CRITERION.name,
    ),
    criteria.Suite(
        "track_waypoints",
        TRACK_WAYPOINTS_SEED,
        {"model": "cf2x", "task": NAME, "reference": "waypoints", **ROBUST_ENV},
        "{task}, random per episode, with the robust suite's vehicle, force and torque, and noise",
        CRITERION.name,
    ),
)
#: A tracking run without ``--suite`` flies the ``track`` suite.
DEFAULT_SUITES = ("track",)
#: The baselines ``agents.train``'s final table flies beside a tracking policy.
BASELINES = ("geometric",)
#: The task's keywords that belong to the controller (what it observes): a suite keeps the run's own.
CONTROLLER_KEYWORDS = ("reference_lookahead", "reference_lookahead_spacing_s")
#: The references as the suite lines name them.
REFERENCE_NAMES = {"circle": "circle", "figure8": "figure eight", "lissajous": "Lissajous curve"}


def scene(task: TrackTask) -> Scene:
    """What the render and the replay draw: a box holding the path and its flight volume, around the path's
    centre, and the ground."""
    extent = task.waypoint_box_m if task.reference == "waypoints" else np.array([*task.size_m, 0.0])
    return Scene(task.centre_N, extent + task.max_position_error_m, task.ground_z_m)


def describe(task: TrackTask) -> str:
    """The reference in words and figures, from the task's settings: ``the figure eight (1 m, 10 s period,
    peak 1.40 m/s)``."""
    if task.reference == "waypoints":
        return f"a loop of {task.num_waypoints} waypoints at {task.speed_m_s:g} m/s"
    s_x, s_y = (float(v) for v in task.size_m)
    size = f"{s_x:g} m" if s_x == s_y else f"{s_x:g} x {s_y:g} m"
    name = REFERENCE_NAMES.get(task.reference, task.reference)
    return f"the {name} ({size}, {task.period_s:g} s period, peak {task.peak_speed_m_s():.2f} m/s)"


register_task(NAME, sys.modules[__name__])
