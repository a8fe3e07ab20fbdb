"""The landing task: descend onto a pad and touch down gently (``task="land"``).

``gym.make("Quadcopter-v0", task="land")``. The episode starts around ``target_N`` (the hover task's start
distribution). The reference then sinks straight down at ``descent_speed_m_s`` and flares: its height ``d``
above its lowest point, :data:`SINK_BELOW_CONTACT_M` below the touchdown height, falls linearly to
``D = FLARE_M + SINK_BELOW_CONTACT_M`` and from there decays as ``D exp(-v (t - t_D) / D)`` (the same speed ``v``
where the two meet). A vehicle that follows it meets the pad at about ``v SINK / D`` (0.05 m/s at the defaults).
The observation is the hover task's: the measurement, with its position error taken to the moving reference.

**Touchdown** is the first step the centre of mass is at or below ``pad_z_m + contact_height_m``:

==================  ============================================================================================
reason              when
==================  ============================================================================================
``landed``          within ``pad_radius_m`` of the pad's centre (horizontally), at most ``touchdown_speed_m_s``
                    fast and tilted at most ``touchdown_tilt_rad``: the episode's success
``hard_touchdown``  on the pad, but faster or more tilted than that
``off_pad``         outside the pad's radius
==================  ============================================================================================

Before touchdown the hover task's terminations hold (not finite, the flight volume around the reference, the
tilt). The hover task's ``ground`` cannot end an episode first: the pad lies at or above ``ground_z_m``.

**Reward**: the hover task's terms against the moving reference, and ``landed``: a bonus on the step that lands,
the larger the slower.
The alive bonus stays (every step in the air pays more than its penalties, as in hover), so the landing bonus
must outweigh the alive bonus of every step an episode could still fly: with ``gamma`` 0.99 those are worth at
most ``alive / (1 - gamma)`` = 150, below the default 300. A touchdown that does not land costs as much
(:class:`LandWeights`).

**Landing criterion** (``CRITERION``, the ``land`` suite): an episode succeeds when it ends ``landed``; 95 of
100 must. The compiled interface is the one of :mod:`quadcopter_env.tasks.hover` (docs/extending.md).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from numba import njit

from quadcopter_env._checks import real_number
from quadcopter_env.registration import register_task
from quadcopter_env.tasks import criteria, hover

NAME = "land"
#: The reference ends this far below the touchdown height (m), so the vehicle closes on the pad and meets it.
SINK_BELOW_CONTACT_M = 0.05
#: Height above the touchdown height (m) where the reference's descent turns into an exponential flare.
FLARE_M = 0.2
_FLARE_D_M = FLARE_M + SINK_BELOW_CONTACT_M

REWARD_TERMS: tuple[str, ...] = (*hover.REWARD_TERMS, "landed")
NUM_TERMS = len(REWARD_TERMS)
TERMINATION_REASONS: tuple[str, ...] = (*hover.TERMINATION_REASONS, "landed", "hard_touchdown", "off_pad")
_LANDED, _HARD, _OFF_PAD = (TERMINATION_REASONS.index(r) for r in ("landed", "hard_touchdown", "off_pad"))
_CRASH_TERM, _LANDED_TERM = REWARD_TERMS.index("crash"), REWARD_TERMS.index("landed")


@dataclasses.dataclass(frozen=True)
class LandWeights(hover.TermWeights):
    """Weights of the landing reward's terms: the hover reward's (:class:`~quadcopter_env.tasks.hover.
    RewardWeights`, against the moving reference) and the landing bonus.

    ========== ================================================================ ========== =======
    term       quantity                                                         unit       default
    ========== ================================================================ ========== =======
    alive      1 per step in the air (not terminated)                           -          1.5
    position   ``-min(|p_N - p*|, 1)``, distance to the reference               m          5.0
    velocity   ``-min(|v_N|, 2)``                                               m/s        0.06
    attitude   ``-tilt``                                                        rad        0.1
    yaw        ``-min(|c|, 1)``                                                 rad        0.1
    body_rate  ``-min(|w_C|, 5)``                                               rad/s      0.02
    effort     ``-min(|action - hover_action|^2, 1)``                           (action)^2 0.01
    crash      ``-1`` on a step that terminates without landing                 -          300.0
    landed     ``1 - 0.5 |v_N| / touchdown_speed_m_s`` on the step that lands   -          300.0
    ========== ================================================================ ========== =======

    The crash costs what a landing pays: with hover's 10, a policy learns to dive for the (discounted) bonus and
    touches down hard. The bonus falls with the touchdown speed, to half at the fastest landing: a policy that
    lands at the limit would land or crash on a small change. The position weight is the fast hover recipe's
    5: with hover's 1 the vehicle drifts off the pad on its way down (configs/ppo_land_cf2x.yaml's header).
    """

    alive: float = 1.5
    position: float = 5.0
    velocity: float = 0.06
    attitude: float = 0.1
    yaw: float = 0.1
    body_rate: float = 0.02
    effort: float = 0.01
    crash: float = 300.0
    landed: float = 300.0

    TERMS: ClassVar[tuple[str, ...]] = REWARD_TERMS
    OF_TASK: ClassVar[str] = " of task 'land'"


@dataclasses.dataclass(frozen=True, eq=False)
class LandTask(hover.HoverTask):
    """Land on a pad below ``target_N``: the hover task's start distribution and limits, and the pad.

    ========================  ========================================================================  =====  =======
    attribute                 meaning                                                                   unit   default
    ========================  ========================================================================  =====  =======
    ``target_N``              where the episode starts (the reference at time 0), above the pad         m, N   (0,0,1)
    ``pad_z_m``               height of the pad's surface (its centre is below ``target_N``)            m      0.0
    ``pad_radius_m``          horizontal radius of the pad                                              m      0.2
    ``descent_speed_m_s``     how fast the reference sinks before its flare                             m/s    0.25
    ``contact_height_m``      height of the centre of mass above the pad when the vehicle sits on it   m      0.02
    ``touchdown_speed_m_s``   the fastest touchdown that lands                                          m/s    0.3
    ``touchdown_tilt_rad``    the largest tilt at touchdown that lands                                  rad    0.35
    ``start_position_m``      start offset from ``target_N``, uniform in +- this per axis               m      0.3
    ``start_velocity_m_s``    start velocity, uniform in +- this per axis                               m/s    0.3
    ========================  ========================================================================  =====  =======

    The other attributes are the hover task's (:class:`~quadcopter_env.tasks.hover.HoverTask`).
    """

    start_position_m: Any = 0.3
    start_velocity_m_s: Any = 0.3
    pad_z_m: float = 0.0
    pad_radius_m: float = 0.2
    descent_speed_m_s: float = 0.25
    contact_height_m: float = 0.02
    touchdown_speed_m_s: float = 0.3
    touchdown_tilt_rad: float = 0.35

    def __post_init__(self) -> None:
        super().__post_init__()
        for name, unit in (("pad_z_m", "m"), ("pad_radius_m", "m"), ("descent_speed_m_s", "m/s")):
            object.__setattr__(self, name, real_number(name, getattr(self, name), unit=unit))
        for name, unit in (("contact_height_m", "m"), ("touchdown_speed_m_s", "m/s"), ("touchdown_tilt_rad", "rad")):
            object.__setattr__(self, name, real_number(name, getattr(self, name), unit=unit))
        for name in ("pad_radius_m", "descent_speed_m_s", "touchdown_speed_m_s", "touchdown_tilt_rad"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        if self.contact_height_m < 0.0:
            raise ValueError(f"contact_height_m must be at least 0 (m), got {self.contact_height_m!r}")
        if self.pad_z_m < self.ground_z_m:
            raise ValueError(f"pad_z_m ({self.pad_z_m} m) must not lie below ground_z_m ({self.ground_z_m} m)")
        touchdown_z = self.pad_z_m + self.contact_height_m
        if self.target_N[2] - self.start_position_m[2] <= touchdown_z:
            raise ValueError("the start box reaches the pad: raise target_N[2] or shrink start_position_m[2]")

    def pad(self) -> np.ndarray:
        """Packed pad for the compiled kernel: its height, radius, descent speed, contact height, touchdown
        speed and tilt (:data:`ROW` ``pad``)."""
        return np.array(
            [
                self.pad_z_m,
                self.pad_radius_m,
                self.descent_speed_m_s,
                self.contact_height_m,
                self.touchdown_speed_m_s,
                self.touchdown_tilt_rad,
            ],
            dtype=np.float64,
        )


# ----------------------------------------------------------------------------------------------------
# The compiled task interface (the step composes it; see hover's module docstring).

#: The hover task's row (hover's ``initial_s`` and terminations read it as they are), then the pad
#: (:meth:`LandTask.pad`) and the weight of the ``landed`` term (hover's row holds the other weights).
ROW = hover.ROW.then("land_row", (("pad", 6), ("landed_weight", 1)))
ROW_SIZE = ROW.size
STATE = hover.STATE
STATE_SIZE = STATE.size
OBSERVATION, OBSERVATION_SIZE = hover.OBSERVATION, hover.OBSERVATION_SIZE
SETTINGS = LandTask
WEIGHTS = LandWeights
_TARGET, _LIMITS, _WEIGHTS = (hover.ROW.offset(b) for b in ("target_N", "limits", "weights"))
_PAD, _LANDED_WEIGHT = ROW.offset("pad"), ROW.offset("landed_weight")
initial_s, observation_s = hover.initial_s, hover.observation_s


def row(task: LandTask, weights: LandWeights) -> np.ndarray:
    """The task's packed row (:data:`ROW`) for the kernels."""
    hover_row = hover.ROW.pack(
        target_N=task.target_N,
        limits=task.limits(),
        weights=weights.as_array()[: hover.NUM_TERMS],
        start_ranges=task.start_ranges().ravel(),
    )
    return ROW.pack(np.concatenate([hover_row, np.zeros(ROW.size - hover.ROW.size)]), pad=task.pad(),
                    landed_weight=weights.landed)  # fmt: skip


@njit(cache=True, inline="always")
def descent_s(start_z_m: float, lowest_z_m: float, speed_m_s: float, t_s: float) -> tuple[float, float]:
    """Height (m) and vertical speed (m/s) of the reference at ``t_s``: linear, then the flare (module docstring)."""
    d0 = start_z_m - lowest_z_m
    t_flare = max(0.0, (d0 - _FLARE_D_M) / speed_m_s)
    if t_s < t_flare:
        return start_z_m - speed_m_s * t_s, -speed_m_s
    d = min(d0, _FLARE_D_M) * math.exp(-speed_m_s * (t_s - t_flare) / _FLARE_D_M)
    return lowest_z_m + d, -speed_m_s * d / _FLARE_D_M


@njit(cache=True, _nrt=False)
def reference_s(row: np.ndarray, t_s: float, state: np.ndarray) -> None:
    """The reference at episode time ``t_s``: above the pad, descending from ``target_N`` (:func:`descent_s`)."""
    lowest = row[_PAD] + row[_PAD + 3] - SINK_BELOW_CONTACT_M
    state[0], state[1] = row[_TARGET], row[_TARGET + 1]
    state[2] = descent_s(row[_TARGET + 2], lowest, row[_PAD + 2], t_s)[0]


@njit(cache=True, inline="always")
def touchdown_s(row: np.ndarray, x: np.ndarray, tilt: float) -> int:
    """0 above the touchdown height, else ``landed``, ``hard_touchdown`` or ``off_pad`` (module docstring)."""
    if x[2] > row[_PAD] + row[_PAD + 3]:
        return 0
    dx, dy = x[0] - row[_TARGET], x[1] - row[_TARGET + 1]
    if dx * dx + dy * dy > row[_PAD + 1] * row[_PAD + 1]:
        return _OFF_PAD
    speed = math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5])
    return _LANDED if speed <= row[_PAD + 4] and tilt <= row[_PAD + 5] else _HARD


@njit(cache=True, _nrt=False)
def terminal_s(row: np.ndarray, state: np.ndarray, x: np.ndarray, tilt: float) -> int:
    """Not finite first, then touchdown, then the hover task's flight volume and tilt (the reference's)."""
    for j in range(13):
        if not math.isfinite(x[j]):
            return 1
    code = touchdown_s(row, x, tilt)
    return code if code else hover.termination_code_s(x, state, row[_LIMITS : _LIMITS + 5], tilt)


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
    """The hover terms against the reference, with the landing bonus in place of the crash on a landing."""
    landed = terminated and math.isfinite(x[2]) and touchdown_s(row, x, tilt) == _LANDED
    # hover's terms fill the first hover.NUM_TERMS (its reward_s sums what it is given); the bonus is the last.
    hover_weights = row[_WEIGHTS : _WEIGHTS + hover.NUM_TERMS]
    hover.reward_s(x, action, action_hover, state, terminated, hover_weights, terms[: hover.NUM_TERMS], yaw, tilt)
    terms[_LANDED_TERM] = 0.0
    if landed:
        terms[_CRASH_TERM] = 0.0  # a landing is no crash
        speed = math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5])
        terms[_LANDED_TERM] = row[_LANDED_WEIGHT] * (1.0 - 0.5 * speed / row[_PAD + 4])
    total = 0.0
    for j in range(NUM_TERMS):
        total += terms[j]
    return total


def reference_path(task: LandTask, task_state: np.ndarray, times_s: np.ndarray) -> np.ndarray:
    """``(T, 9)`` the reference at episode times ``times_s``: position (m), velocity (m/s), acceleration
    (m/s^2), frame N (the closed form of :func:`reference_s`; the replay draws it)."""
    times = np.asarray(times_s, dtype=np.float64).reshape(-1)
    out = np.zeros((times.size, 9))
    lowest = task.pad_z_m + task.contact_height_m - SINK_BELOW_CONTACT_M
    out[:, 0:2] = task.target_N[:2]
    for i, t in enumerate(times):
        out[i, 2], out[i, 5] = descent_s(float(task.target_N[2]), lowest, task.descent_speed_m_s, float(t))
    flare = out[:, 2] - lowest < _FLARE_D_M - 1e-12
    out[:, 8] = np.where(flare, task.descent_speed_m_s**2 * (out[:, 2] - lowest) / _FLARE_D_M**2, 0.0)
    return out


# ----------------------------------------------------------------------------------------------------
# Evaluation: the landing criterion and its suite (quadcopter_env.tasks.criteria).

#: First episode seed of the ``land`` suite: held out from every training run.
LAND_SEED = 7_000_000


@dataclasses.dataclass(frozen=True)
class LandingEvaluation(criteria.Evaluation):
    """The landing criterion applied to a rollout. ``crash_rate`` counts the episodes that ended without
    landing (a landing ends an episode too); the window's figures are over episodes still flying at the end."""

    landed_rate: float = math.nan  #: share of episodes that landed
    landing_time_mean_s: float = math.nan  #: mean episode time of the landings (s)
    landing_time_max_s: float = math.nan  #: latest landing (s)


@dataclasses.dataclass(frozen=True)
class LandingCriterion(criteria.Criterion):
    """When an episode lands, and how many must (module docstring).

    ====================  ===========================================================  =====  =======
    attribute             meaning                                                      unit   default
    ====================  ===========================================================  =====  =======
    ``name``              the criterion's name in ``metrics.json``                     -      landing
    ``window_s``          the end of the episode whose figures the table gives         s      1.0
                          for episodes still flying
    ``success_fraction``  the share of episodes that must land                         -      0.95
    ====================  ===========================================================  =====  =======
    """

    name: str = "landing"
    window_s: float = 1.0
    success_fraction: float = 0.95
    HEADLINE: ClassVar[str] = "landing_time_mean_s"
    HEADLINE_TEXT: ClassVar[str] = "landing time"
    HEADLINE_UNIT: ClassVar[str] = "s"
    LABEL: ClassVar[str] = "land"
    EVALUATION_TYPE: ClassVar[type[criteria.Evaluation]] = LandingEvaluation

    #: Columns of :meth:`format_table`, units in brackets.
    TABLE_HEADERS: ClassVar[tuple[str, ...]] = (
        "controller",
        LABEL,
        "pass",
        "crash",
        "landing time mean (s)",
        "landing time max (s)",
        "motor effort",
    )

    def judge(self, run: criteria.Rollout, name: str = "", seed: int = criteria.EVAL_SEED) -> LandingEvaluation:
        """An episode succeeds when it ended ``landed`` (its touchdown on the pad, slow and level enough)."""
        window = criteria.window_figures(run, self.window_s)
        success = run.termination == "landed"
        base = criteria.evaluation(run, name, seed, success, self.required_successes(success.size), window)
        times = run.steps_flown[success] * run.dt
        return LandingEvaluation(
            **{f.name: getattr(base, f.name) for f in dataclasses.fields(criteria.Evaluation)}
            | {"crash_rate": float((run.terminated & ~success).mean())},
            landed_rate=float(success.mean()),
            landing_time_mean_s=float(times.mean()) if times.size else math.nan,
            landing_time_max_s=float(times.max()) if times.size else math.nan,
        )

    def format_table(self, results: Sequence[criteria.Evaluation]) -> str:
        """A plain-text table of landing evaluations, one row each (:data:`TABLE_HEADERS`), and a legend."""
        rows = [
            (
                r.name,
                *criteria.outcome_cells(r),
                criteria.figure(getattr(r, "landing_time_mean_s", math.nan)),
                criteria.figure(getattr(r, "landing_time_max_s", math.nan)),
                f"{r.motor_effort:.3g}",
            )
            for r in results
        ]
        legend = (
            "land (the landing criterion): the episode ends landed, on the pad, slow and level enough; pass: "
            f"{self.success_fraction:.0%} of episodes. crash: ended without landing. motor effort: mean "
            "|omega - omega_hover| / omega_hover."
        )
        return "\n".join([*criteria.format_columns(self.TABLE_HEADERS, rows), legend])


CRITERION = LandingCriterion()
SUITES: tuple[criteria.Suite, ...] = (
    criteria.Suite("land", LAND_SEED, {"model": "cf2x", "task": NAME}, "cf2x nominal, {task}", CRITERION.name),
)
DEFAULT_SUITES = ("land",)
#: The LQR with the motor lag follows the sinking reference onto the pad (cf2x's motors lag).
BASELINES = ("lqr_lag",)


def describe(task: LandTask) -> str:
    """The landing in words: ``landing from 1 m at 0.25 m/s on a 0.2 m pad, touchdown under 0.3 m/s``."""
    height = float(task.target_N[2]) - task.pad_z_m
    return (
        f"landing from {height:g} m at {task.descent_speed_m_s:g} m/s on a {task.pad_radius_m:g} m pad, "
        f"touchdown under {task.touchdown_speed_m_s:g} m/s"
    )


register_task(NAME, sys.modules[__name__])
