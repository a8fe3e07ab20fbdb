"""The hover task: start distribution, reference, reward terms and termination, as pure functions.

A task is a module with the compiled interface below, which the step (:mod:`quadcopter_env.engine.simulator`)
composes with an actuator; docs/extending.md shows how to write another one. The compiled scalar functions
(``*_s``) run inside the environments' step kernels; the batched wrappers at the end call the same
functions, for tests and analysis. Randomness comes only from an explicit ``np.random.Generator`` (or its
C interface inside the kernels).

=======================  =========================================================================================
name                     meaning
=======================  =========================================================================================
``NAME``                 the task's name (it names its compiled kernels)
``SETTINGS``             its frozen settings class (constructor keywords); ``WEIGHTS`` its reward weights class
``REWARD_TERMS``         names of its reward terms (``info["reward_<name>"]``), in the order of ``terms``;
                         ``NUM_TERMS`` their number
``TERMINATION_REASONS``  why an episode terminated, by code (0: it did not)
``ROW``                  layout of its env-wide row (``ROW_SIZE``); ``row(settings, weights)`` packs it
``STATE``                layout of its per-vehicle state; its first 3 columns are the reference position (m, N)
``OBSERVATION``          layout of its block of the observation, after the measurement (``OBSERVATION_SIZE``)
``initial_s``            ``(row, next_double, rng_state, x, state)``: draw the episode: its reference's draws (if
                         any) into ``state``, then a start state into ``x`` (around the reference at time 0)
``reference_s``          ``(row, t_s, state)``: write the reference at episode time ``t_s`` into ``state``
``observation_s``        ``(row, state, x, obs)``: write its observation block into ``obs``
``terminal_s``           ``(row, state, x, tilt) -> int``: the termination code of ``x``
``reward_terms_s``       ``(row, state, x, action, action_hover, terminated, terms, yaw, tilt) -> float``: write
                         the weighted terms into ``terms``, return their sum (``action_hover``: the ``(4,)``
                         action that holds the hover, the actuator's, per entry)
=======================  =========================================================================================
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
from numba import njit

from quadcopter_env._checks import real_number
from quadcopter_env.actuators.motor_speeds import (  # noqa: F401 (re-exported: the action map's old home)
    action_from_motor_speeds,
    hover_action,
    motor_speed_s,
    motor_speeds_from_action,
)
from quadcopter_env.layout import EULER_SIZE, MEASUREMENTS, Layout
from quadcopter_env.physics._batch import apply_rows
from quadcopter_env.physics.rotations import (
    quat_from_euler_s,
)
from quadcopter_env.registration import register_task
from quadcopter_env.sim.draws import next_double_s
from quadcopter_env.sim.sensing import observe_s, tilt_s
from quadcopter_env.tasks import criteria
from quadcopter_env.tasks.scene import Scene

OBS_SIZE = EULER_SIZE
#: Observation layout (index -> name, unit, frame): :data:`quadcopter_env.layout.MEASUREMENTS` ``["euler"]``.
OBS_NAMES: tuple[str, ...] = MEASUREMENTS["euler"].names()

#: Saturation of the penalty quantities (see :class:`RewardWeights`): each saturates beyond what a vehicle
#: meets on its way from the start distribution to the target, so that all penalties together stay below the
#: alive bonus.
POSITION_CAP_M = 1.0
SPEED_CAP_M_S = 2.0
YAW_CAP_RAD = 1.0
BODY_RATE_CAP_RAD_S = 5.0
EFFORT_CAP = 1.0

#: Reward terms, in the order of the compiled weight vector and the ``reward_<name>`` info keys.
REWARD_TERMS: tuple[str, ...] = (
    "alive", "position", "velocity", "attitude", "yaw", "body_rate", "effort", "crash",
)  # fmt: skip


class TermWeights:
    """The checks and conversions of a task's frozen dataclass of reward weights: one float field per name of
    its ``TERMS`` (the task's ``REWARD_TERMS``); ``OF_TASK`` names the task in an error (empty for hover)."""

    TERMS: ClassVar[tuple[str, ...]] = ()
    OF_TASK: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for name in self.TERMS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"reward weight {name!r} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))

    @classmethod
    def from_any(cls, weights: Any) -> Any:
        """Accept an instance, a mapping of some term names to weights, or None (defaults)."""
        if weights is None:
            return cls()
        if isinstance(weights, cls):
            return weights
        if not isinstance(weights, Mapping):
            raise ValueError(f"reward_weights must be a mapping of term names to numbers, got {weights!r}")
        unknown = sorted(set(weights) - set(cls.TERMS))
        if unknown:
            raise ValueError(f"unknown reward term(s) {unknown}{cls.OF_TASK}; known terms: {', '.join(cls.TERMS)}")
        return cls(**weights)

    def as_array(self) -> np.ndarray:
        """Weights in ``TERMS`` order, float64."""
        return np.array([getattr(self, name) for name in self.TERMS], dtype=np.float64)


@dataclasses.dataclass(frozen=True)
class RewardWeights(TermWeights):
    """Weights of the reward terms; each term is ``weight * quantity`` (penalties enter negated).

    ========== ============================================================= ==========
    term       quantity                                                      unit
    ========== ============================================================= ==========
    alive      1 per step survived (not terminated)                          -
    position   ``-min(|p_N - p*|, 1)``, distance to the target               m
    velocity   ``-min(|v_N|, 2)``                                            m/s
    attitude   ``-tilt``, angle between c_z and n_z                          rad
    yaw        ``-min(|c|, 1)``, yaw wrapped to (-pi, pi]                    rad
    body_rate  ``-min(|w_C|, 5)``                                            rad/s
    effort     ``-min(|action - hover_action|^2, 1)`` over the four motors  (action)^2
    crash      ``-1`` on the step that terminates                            -
    ========== ============================================================= ==========

    **Surviving always pays.** Every penalty is bounded: the tilt by ``max_tilt_rad`` while flying, the others
    by their saturation (:data:`POSITION_CAP_M`, :data:`SPEED_CAP_M_S`, :data:`YAW_CAP_RAD`,
    :data:`BODY_RATE_CAP_RAD_S`, :data:`EFFORT_CAP`). With the default weights they sum to at most 1.43
    (1.49 for any tilt limit below pi/2), less than the alive bonus of 1.5: every step alive earns at least
    0.07, whatever the state, the model or the flight volume, and the step a crash ends earns at most
    ``-crash`` (no alive bonus, the penalties still paid). A policy's return thus rises with every step it
    stays up and, at equal length, the closer it holds the target. The weights before (alive 0.6 against a
    position penalty of 1 per m, unbounded) paid a policy more than 0.6 m away for crashing at once rather than
    flying on: generic agents that start by falling learned to fall sooner.

    Norms (not squares) of the errors keep the reward sharp at the target, so precision pays until the end;
    the position term dominates the penalties, and light penalties on velocity, tilt and effort leave the
    policy free to fly to the target fast. The caps lie beyond the start distribution (0.87 m, 0.87 m/s,
    0.5 rad of yaw, 1.7 rad/s at most), so a policy on its way to the target feels every penalty in full; the
    alive bonus is kept as small as the caps allow, since a larger constant per step slows the precise
    hover the position term teaches.
    """

    alive: float = 1.5
    position: float = 1.0
    velocity: float = 0.06
    attitude: float = 0.1
    yaw: float = 0.1
    body_rate: float = 0.02
    effort: float = 0.01
    crash: float = 10.0

    TERMS: ClassVar[tuple[str, ...]] = REWARD_TERMS


def _as_axes(value: Any, name: str, unit: str, positive: bool = False) -> np.ndarray:
    """A scalar or a 3-vector of finite non-negative numbers as a float64 ``(3,)`` array."""
    try:
        array = np.broadcast_to(np.asarray(value, dtype=np.float64), (3,)).copy()
    except (ValueError, TypeError) as err:
        raise ValueError(f"{name} must be a number or 3 numbers ({unit}), got {value!r}") from err
    if not np.all(np.isfinite(array)) or np.any(array < 0) or (positive and np.any(array == 0)):
        bound = "> 0" if positive else ">= 0"
        raise ValueError(f"{name} must be finite and {bound} ({unit}), got {value!r}")
    return array


@dataclasses.dataclass(frozen=True, eq=False)
class HoverTask:
    """Hover at ``target_N`` with yaw 0: where the episode ends and where it starts.

    Attributes:
        target_N: target position (m, frame N).
        max_tilt_rad: terminate when the thrust axis tilts further than this from vertical (rad).
            Pitch never exceeds tilt, so a limit below pi/2 keeps the Euler angles away from gimbal lock (the
            env requires it with the Euler observation); pi never terminates.
        flight_half_width_m: terminate when any position axis is further than this from the target (m).
        ground_z_m: terminate when the centre of mass is at or below this height (m).
        start_position_m: start position offset from the target, uniform in +- this per axis (m).
        start_euler_rad: start roll, pitch, yaw, uniform in +- this per angle (rad).
        start_velocity_m_s: start velocity, uniform in +- this per axis (m/s, frame N).
        start_body_rate_rad_s: start body rates, uniform in +- this per axis (rad/s, frame C).
    """

    target_N: Any = (0.0, 0.0, 1.0)
    max_tilt_rad: float = 1.0
    flight_half_width_m: Any = 2.0
    ground_z_m: float = 0.0
    start_position_m: Any = 0.5
    start_euler_rad: Any = (0.35, 0.35, 0.5)
    start_velocity_m_s: Any = 0.5
    start_body_rate_rad_s: Any = 1.0

    def __post_init__(self) -> None:
        target = np.asarray(self.target_N, dtype=np.float64)
        if target.shape != (3,) or not np.all(np.isfinite(target)):
            raise ValueError(f"target_N must be 3 finite numbers (m), got {self.target_N!r}")
        object.__setattr__(self, "target_N", target)
        object.__setattr__(self, "max_tilt_rad", real_number("max_tilt_rad", self.max_tilt_rad, unit="rad"))
        object.__setattr__(self, "ground_z_m", real_number("ground_z_m", self.ground_z_m, unit="m"))
        if not (0.0 < self.max_tilt_rad <= math.pi):
            raise ValueError(f"max_tilt_rad must lie in (0, pi] (pi: no tilt termination), got {self.max_tilt_rad!r}")
        if not math.isfinite(self.ground_z_m):
            raise ValueError(f"ground_z_m must be finite (m), got {self.ground_z_m!r}")
        object.__setattr__(
            self,
            "flight_half_width_m",
            _as_axes(self.flight_half_width_m, "flight_half_width_m", "m", True),
        )
        object.__setattr__(self, "start_position_m", _as_axes(self.start_position_m, "start_position_m", "m"))
        object.__setattr__(self, "start_euler_rad", _as_axes(self.start_euler_rad, "start_euler_rad", "rad"))
        object.__setattr__(
            self,
            "start_velocity_m_s",
            _as_axes(self.start_velocity_m_s, "start_velocity_m_s", "m/s"),
        )
        object.__setattr__(
            self,
            "start_body_rate_rad_s",
            _as_axes(self.start_body_rate_rad_s, "start_body_rate_rad_s", "rad/s"),
        )
        if np.any(self.start_euler_rad[:2] >= self.max_tilt_rad):
            raise ValueError("start_euler_rad roll/pitch ranges must stay below max_tilt_rad")
        if np.any(self.start_position_m >= self.flight_half_width_m):
            raise ValueError("start_position_m must stay inside flight_half_width_m")
        if self.target_N[2] - self.start_position_m[2] <= self.ground_z_m:
            raise ValueError("the start box reaches the ground: raise target_N[2] or shrink start_position_m[2]")

    def limits(self) -> np.ndarray:
        """Packed termination limits for the compiled kernel: tilt, three half widths, ground height."""
        return np.array([self.max_tilt_rad, *self.flight_half_width_m, self.ground_z_m], dtype=np.float64)

    def start_ranges(self) -> np.ndarray:
        """Packed start ranges ``(4, 3)`` for the compiled kernels: position, Euler angles, velocity, body rates."""
        return np.array(
            [self.start_position_m, self.start_euler_rad, self.start_velocity_m_s, self.start_body_rate_rad_s],
            dtype=np.float64,
        )

    def sample_start(self, rng: np.random.Generator, state: np.ndarray | None = None) -> np.ndarray:
        """Draw one 13-value start state: one ``rng.uniform(-1, 1, 12)`` call, scaled per component (the
        compiled ``initial_s``, draw for draw). ``state``, the vehicle's task state if given, gets the
        reference at time 0: the target (hover draws no reference)."""
        if state is not None:
            state[:3] = self.target_N
        x = np.empty(13)
        start_state_s(rng.uniform(-1.0, 1.0, size=12), self.target_N, self.start_ranges(), x)
        return x


# ----------------------------------------------------------------------------------------------------
# Compiled scalar functions of one vehicle.


@njit(cache=True, inline="always")
def start_state_s(u: np.ndarray, target: np.ndarray, ranges: np.ndarray, x: np.ndarray) -> None:
    """Write the start state of 12 uniform numbers ``u`` in [-1, 1) into ``x``: the start distribution.

    ``u`` scales, in order, position (3), Euler angles (3), velocity (3) and body rates (3) by the rows of
    :meth:`HoverTask.start_ranges`; the single env draws ``u`` with ``rng.uniform``, the vector env's
    autoreset from the same generators inside the step kernel.
    """
    for j in range(3):
        x[j] = target[j] + u[j] * ranges[0, j]
        x[3 + j] = u[6 + j] * ranges[2, j]
        x[10 + j] = u[9 + j] * ranges[3, j]
    x[6], x[7], x[8], x[9] = quat_from_euler_s(u[3] * ranges[1, 0], u[4] * ranges[1, 1], u[5] * ranges[1, 2])


#: Why an episode terminated, indexed by the code of :func:`termination_code_s` (0: it did not).
TERMINATION_REASONS: tuple[str, ...] = ("", "non_finite", "ground", "flight_volume", "tilt")


@njit(cache=True, inline="always")
def termination_code_s(x: np.ndarray, target: np.ndarray, limits: np.ndarray, tilt: float) -> int:
    """0 while flying, else the index in :data:`TERMINATION_REASONS` of the first failure found.

    ``tilt`` is :func:`tilt_s` of ``x``, computed once per step for termination and reward.
    """
    for j in range(13):
        if not math.isfinite(x[j]):
            return 1
    if x[2] <= limits[4]:
        return 2
    for j in range(3):
        if abs(x[j] - target[j]) > limits[1 + j]:
            return 3
    return 4 if tilt > limits[0] else 0


@njit(cache=True, inline="always")
def reward_s(
    x: np.ndarray,
    action: np.ndarray,
    action_hover: np.ndarray,
    target: np.ndarray,
    terminated: bool,
    weights: np.ndarray,
    terms: np.ndarray,
    yaw: float,
    tilt: float,
) -> float:
    """Write each weighted reward term (order :data:`REWARD_TERMS`) into ``terms``; return their sum.

    ``yaw`` (from :func:`observe_s`) and ``tilt`` (:func:`tilt_s`) of ``x`` come from the step, which computes
    each once.
    """
    ex, ey, ez = x[0] - target[0], x[1] - target[1], x[2] - target[2]
    effort = 0.0
    for j in range(4):
        effort += (action[j] - action_hover[j]) ** 2
    terms[0] = 0.0 if terminated else weights[0]
    terms[1] = -weights[1] * min(math.sqrt(ex * ex + ey * ey + ez * ez), POSITION_CAP_M)
    terms[2] = -weights[2] * min(math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5]), SPEED_CAP_M_S)
    terms[3] = -weights[3] * tilt
    terms[4] = -weights[4] * min(abs(yaw), YAW_CAP_RAD)
    terms[5] = -weights[5] * min(math.sqrt(x[10] * x[10] + x[11] * x[11] + x[12] * x[12]), BODY_RATE_CAP_RAD_S)
    terms[6] = -weights[6] * min(effort, EFFORT_CAP)
    terms[7] = -weights[7] if terminated else 0.0
    total = 0.0
    for j in range(terms.shape[0]):
        total += terms[j]
    return total


# ----------------------------------------------------------------------------------------------------
# Batched wrappers (tests, notebooks, analysis).


@njit(cache=True)
def _observe_rows(x: np.ndarray, target: np.ndarray, obs: np.ndarray) -> None:
    for i in range(x.shape[0]):
        observe_s(x[i], target[i], obs[i])


@njit(cache=True)
def _termination_rows(x: np.ndarray, target: np.ndarray, limits: np.ndarray, out: np.ndarray) -> None:
    for i in range(x.shape[0]):
        out[i, 0] = termination_code_s(x[i], target[i], limits, tilt_s(x[i]))


def termination_reason(x: np.ndarray, task: HoverTask) -> np.ndarray:
    """Termination reason (:data:`TERMINATION_REASONS`) of states ``(..., 13)``, as a string array."""
    limits = task.limits()
    codes = apply_rows(lambda xs, t, out: _termination_rows(xs, t, limits, out), 1, x, task.target_N)
    return np.asarray(TERMINATION_REASONS)[codes[..., 0].astype(np.int64)]


def observe(x: np.ndarray, target_N: np.ndarray) -> np.ndarray:
    """Observations ``(..., 12)`` float64 of states ``(..., 13)`` relative to ``target_N`` ``(..., 3)``."""
    return apply_rows(_observe_rows, OBS_SIZE, x, target_N)


# ----------------------------------------------------------------------------------------------------
# The compiled task interface (the step composes it; see the module docstring).

NAME = "hover"
#: The task's env-wide row: target (m, N), termination limits (:meth:`HoverTask.limits`), reward weights
#: (REWARD_TERMS order), start ranges (:meth:`HoverTask.start_ranges`, 4 x 3 row-major).
ROW = Layout("hover_row", (("target_N", 3), ("limits", 5), ("weights", len(REWARD_TERMS)), ("start_ranges", 12)))
ROW_SIZE = ROW.size
#: Per vehicle: the reference position (m, N), here the target at every time.
STATE = Layout("hover_state", (("reference_N", 3),))
STATE_SIZE = STATE.size
#: Hover adds nothing to the observation (the measurement holds the position error to the reference).
OBSERVATION = Layout("hover_observation", ())
OBSERVATION_SIZE = OBSERVATION.size
SETTINGS = HoverTask
WEIGHTS = RewardWeights
NUM_TERMS = len(REWARD_TERMS)
_TARGET, _LIMITS, _WEIGHTS, _RANGES = (ROW.offset(b) for b in ("target_N", "limits", "weights", "start_ranges"))


def row(task: HoverTask, weights: RewardWeights) -> np.ndarray:
    """The task's packed row (:data:`ROW`) for the kernels."""
    return ROW.pack(
        target_N=task.target_N,
        limits=task.limits(),
        weights=weights.as_array(),
        start_ranges=task.start_ranges().ravel(),
    )


@njit(cache=True, _nrt=False)
def initial_s(row: np.ndarray, next_double: Any, rng_state: Any, x: np.ndarray, state: np.ndarray) -> None:
    """Draw a start state into ``x``: :meth:`HoverTask.sample_start`, bit for bit (its 12 uniform draws in
    order: position, Euler angles, velocity, body rates, each ``-1 + 2 * next_double()``). Hover draws no
    reference: ``state`` is left as it is (the step sets the target into it)."""
    r = row[_RANGES : _RANGES + 12]
    for j in range(3):
        x[j] = row[_TARGET + j] + (-1.0 + 2.0 * next_double_s(next_double, rng_state)) * r[j]
    e0 = (-1.0 + 2.0 * next_double_s(next_double, rng_state)) * r[3]
    e1 = (-1.0 + 2.0 * next_double_s(next_double, rng_state)) * r[4]
    e2 = (-1.0 + 2.0 * next_double_s(next_double, rng_state)) * r[5]
    for j in range(3):
        x[3 + j] = (-1.0 + 2.0 * next_double_s(next_double, rng_state)) * r[6 + j]
    for j in range(3):
        x[10 + j] = (-1.0 + 2.0 * next_double_s(next_double, rng_state)) * r[9 + j]
    x[6], x[7], x[8], x[9] = quat_from_euler_s(e0, e1, e2)


@njit(cache=True, _nrt=False)
def reference_s(row: np.ndarray, t_s: float, state: np.ndarray) -> None:
    """The reference at episode time ``t_s``: the target, always."""
    for j in range(3):
        state[j] = row[_TARGET + j]


@njit(cache=True, _nrt=False)
def observation_s(row: np.ndarray, state: np.ndarray, x: np.ndarray, obs: np.ndarray) -> None:
    """Hover observes nothing beyond the measurement."""


@njit(cache=True, _nrt=False)
def terminal_s(row: np.ndarray, state: np.ndarray, x: np.ndarray, tilt: float) -> int:
    """:func:`termination_code_s` against the reference."""
    return termination_code_s(x, state, row[_LIMITS : _LIMITS + 5], tilt)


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
    """:func:`reward_s` against the reference, with the row's weights."""
    return reward_s(x, action, action_hover, state, terminated, row[_WEIGHTS : _WEIGHTS + NUM_TERMS], terms, yaw, tilt)


def scene(task: HoverTask) -> Scene:
    """What the render and the replay draw: the flight volume around the target, and the ground."""
    return Scene(task.target_N, task.flight_half_width_m, task.ground_z_m)


# ----------------------------------------------------------------------------------------------------
# Evaluation: the hover criterion and the suites that fly it (quadcopter_env.tasks.criteria).

#: First episode seeds of the ``robust`` and ``thrown`` suites: held out from every training run.
ROBUST_SEED = 3_000_000
THROWN_SEED = 4_000_000


@dataclasses.dataclass(frozen=True)
class HoverCriterion(criteria.Criterion):
    """When an episode hovers, and how many must (the project's definition).

    ====================  ==================================================================  =======  =======
    attribute             meaning                                                             unit     default
    ====================  ==================================================================  =======  =======
    ``name``              the criterion's name in ``metrics.json``                            -        hover
    ``window_s``          the final part of the episode that is judged                        s        5.0
    ``max_error_m``       the distance to the target must stay under this over the window     m        0.10
    ``mean_error_m``      the mean distance over the window must stay under this              m        0.05
    ``max_tilt_deg``      the tilt must stay under this over the window                       degrees  10.0
    ``success_fraction``  the share of episodes that must succeed                             -        0.95
    ====================  ==================================================================  =======  =======
    """

    name: str = "hover"
    window_s: float = 5.0
    max_error_m: float = 0.10
    mean_error_m: float = 0.05
    max_tilt_deg: float = 10.0
    success_fraction: float = 0.95

    #: Columns of :meth:`format_table`, units in brackets.
    TABLE_HEADERS: ClassVar[tuple[str, ...]] = (
        "controller",
        criteria.Criterion.LABEL,
        "pass",
        "crash",
        "ss error mean (m)",
        "ss error max (m)",
        "ss tilt max (deg)",
        "motor effort",
    )

    def judge(self, run: criteria.Rollout, name: str = "", seed: int = criteria.EVAL_SEED) -> criteria.Evaluation:
        """Not terminated, and over the last ``window_s`` within ``max_error_m`` of the target (mean under
        ``mean_error_m``) and ``max_tilt_deg`` of level, for every episode of ``run``."""
        window = criteria.window_figures(run, self.window_s)
        success = (
            ~run.terminated
            & (window["error_max_m"] < self.max_error_m)
            & (window["error_mean_m"] < self.mean_error_m)
            & (window["tilt_max_deg"] < self.max_tilt_deg)
        )
        return criteria.evaluation(run, name, seed, success, self.required_successes(success.size), window)

    def format_table(self, results: Sequence[criteria.Evaluation]) -> str:
        """A plain-text table of evaluations, one row each (:data:`TABLE_HEADERS`), and what its columns mean."""
        rows = [
            (
                r.name,
                *criteria.outcome_cells(r),
                criteria.figure(r.ss_error_mean_m),
                criteria.figure(r.ss_error_max_m),
                criteria.figure(r.ss_tilt_max_deg),
                f"{r.motor_effort:.3g}",
            )
            for r in results
        ]
        legend = (
            f"hover: not terminated, and over the last {self.window_s:g} s within {self.max_error_m} m of "
            f"the target (mean {self.mean_error_m} m) and {self.max_tilt_deg:g} deg of level; pass: "
            f"{self.success_fraction:.0%} of episodes. ss: over that window, episodes not terminated. "
            "motor effort: mean |omega - omega_hover| / omega_hover."
        )
        return "\n".join([*criteria.format_columns(self.TABLE_HEADERS, rows), legend])


CRITERION = HoverCriterion()

#: The hover suites (``agents.evaluate --suite``). ``nominal`` is the controller's own env (its run's
#: ``config.yaml``, or the default env for a baseline) without randomisation, disturbance or noise.
SUITES: tuple[criteria.Suite, ...] = (
    criteria.Suite(
        "nominal",
        criteria.EVAL_SEED,
        {},
        "the run's own env, nominal vehicle (no randomize/disturbance/noise)",
        CRITERION.name,
    ),
    criteria.Suite(
        "robust",
        ROBUST_SEED,
        {"model": "cf2x", "randomize": "cf2x", "disturbance": "l2f", "observation_noise": "l2f"},
        "cf2x with motor lag, a randomised vehicle, a constant force and torque, and noise every episode",
        CRITERION.name,
    ),
    criteria.Suite(
        "thrown",
        THROWN_SEED,
        {
            "model": "cf2x",
            "observation": "rotation_matrix",
            "max_tilt_rad": math.pi,
            "target_N": (0.0, 0.0, 1.5),
            "start_euler_rad": (math.pi / 2, math.pi / 2, math.pi),
            "start_velocity_m_s": 1.0,
            "start_body_rate_rad_s": 4.0,
        },
        "cf2x nominal, thrown: tilt to 90 deg, any yaw, 4 rad/s, 1 m/s; no tilt termination",
        CRITERION.name,
    ),
)
#: A hover run without ``--suite`` flies its nominal suite.
DEFAULT_SUITES = ("nominal",)
#: The baselines ``agents.train``'s final table flies beside a hover policy.
BASELINES = ("lqr", "balanced")


register_task(NAME, sys.modules[__name__])
