"""Evaluate a trained run or a baseline on the hover (or the tracking) criterion, 100 episodes at once.

    python -m agents.evaluate runs/ppo_hover-seed0 lqr balanced    # table; into the run's metrics.json
    python -m agents.evaluate lqr -o lqr.json                       # a baseline writes metrics only if asked
    python -m agents.evaluate lqr --plot lqr.png                    # ... and a PNG of a few episodes
    python -m agents.evaluate lqr --set start_position_m=1.0        # env keywords, as for gym.make
    python -m agents.evaluate runs/ppo_hover_cf2x-seed0 lqr_lag --suite nominal robust   # or nominal,robust
    python -m agents.evaluate runs/ppo_hover_cf2x-seed0 lqr lqr_lag --suite all   # every suite each one can fly
    python -m agents.evaluate lqr_lag geometric --suite track track_robust --set model=cf2x   # the tracking suites
    python -m agents.evaluate runs/ppo_track_cf2x-seed0 geometric  # a tracking run: the track suite by default

**A run folder is code.** Loading one unpickles its ``vecnormalize.pkl`` and ``model.zip``, which runs whatever
its author put there, as running their script would: evaluate only run folders you made or trust.

**The hover criterion.** The default ``Quadcopter-v0`` (or the run's env keywords), 10 s episodes from the
seeded start distribution, the deterministic policy. An episode succeeds if it is not terminated and, over
its last 5 s, the distance to the target stays under 0.10 m with a mean under 0.05 m and the tilt stays under
10 degrees. A controller passes with at least 95 successes of 100 episodes.

**The tracking criterion** (:class:`TrackingCriterion`, the ``track`` suites; :mod:`quadcopter_env.tasks.track`). An
episode succeeds if it is not terminated and the RMS distance ``|p_N - p*|`` to the moving reference (the task
state's ``reference_N`` after each step) over its last 5 s is under 0.1 m; 95 of 100 episodes must succeed.

**Suites** (``--suite``). Each is a fixed set of env keywords, a criterion and its own held-out first seed:

================  =====================  ======================================================================
suite             first seed             env keywords (criterion: hover, unless said)
================  =====================  ======================================================================
``nominal``       ``EVAL_SEED``          the controller's own env (a run's ``config.yaml``; for a baseline the
                                         first run's vehicle, or the default env) without ``randomize``,
                                         ``disturbance``, ``observation_noise``: the default, today's criterion
``robust``        ``ROBUST_SEED``        ``model="cf2x"`` (motor lag on), ``randomize="cf2x"`` (a new vehicle
                                         every episode), ``disturbance="l2f"`` (constant force, sigma 5 % of the
                                         weight, and torque, sigma 2.65e-5 N m, per episode),
                                         ``observation_noise="l2f"``
``thrown``        ``THROWN_SEED``        ``model="cf2x"`` nominal, ``observation="rotation_matrix"``,
                                         ``max_tilt_rad=pi`` (no tilt termination; ground and flight volume
                                         still end it), ``target_N=(0, 0, 1.5)``, roll and pitch uniform in
                                         +-90 deg (tilt up to 90 deg), yaw in +-180 deg, body rates +-4 rad/s
                                         and velocity +-1 m/s per axis
``track``         ``TRACK_SEED``         ``model="cf2x"`` nominal, ``task="track"``, ``reference="figure8"``
                                         (the task's defaults: size, period and a random phase per episode;
                                         the suite's line gives the peak speed); the tracking criterion
``track_robust``  ``TRACK_ROBUST_SEED``  ``track``'s keywords and ``robust``'s perturbations:
                                         ``randomize="cf2x"``, ``disturbance="l2f"``,
                                         ``observation_noise="l2f"``; the tracking criterion
================  =====================  ======================================================================

In every suite but ``nominal`` a run keeps its own controller keywords (:data:`CONTROLLER_KEYWORDS`: the action,
observation mode, action history, position error integral, delay, control rate) unless the suite fixes one. A run
the suite cannot fly is refused with one line: it was trained on another task than the suite's (a hover run's
observation lacks the tracking task's velocity error; a tracking run is not judged on hover), its observation
differs from the suite's, or the suite's model has another airframe layout than the run's (a '+' policy's four
actions would drive other motors of the X-layout cf2x; it is not remapped, since its observation, yaw and body
frame are the '+' frame's). Baselines are built for the suite's env (``lqr`` and ``lqr_lag`` read either
observation mode, and of a task's observation the hover blocks: they regulate to the moving reference without its
velocity; ``geometric`` reads the tracking task's velocity error block). ``--suite`` takes several names (``nominal
robust`` or ``nominal,robust``); ``all`` flies every suite, skipping with a one-line note each suite a controller
cannot fly, and ends with a table of successes per suite. Without ``--suite`` the suites follow the first run
folder's task (:data:`DEFAULT_SUITES`: ``nominal`` for hover, ``track`` for tracking; ``nominal`` for baselines
alone). A run refused for its task is told which shipped training config trains the suite's task
(``--config configs/ppo_track_cf2x.yaml``): ``--set env.task`` alone would keep the other task's reward weights.

**Overridden suites.** ``--set`` goes on top of every suite's keywords. A ``--set`` that changes what defines a
suite (one of its own keywords, its task's keywords or a perturbation: :func:`suite_overrides`) makes another
suite: its line says what was flown (the reference path described from the flown keywords, and the changed
keywords) and its results are printed and stored under a name that carries the change,
``track[reference=circle]`` (:func:`suite_label`), never under the suite's own name. Other keywords
(``episode_seconds``) keep the name; ``nominal`` is the controller's own env, so it keeps its name, and its
``env`` in ``metrics.json`` says what ``--set`` made of it.

**Where results go.** Into the first run folder's ``metrics.json`` (or ``--output``), section ``suites``: one
entry per suite, under its name or its overridden name (criterion, env keywords, results by controller,
skipped controllers), the suite's latest evaluation. The other sections are kept, ``evaluation`` (the final
evaluation of ``agents.train``) among them.

Episodes are seeded ``seed, seed + 1, ...``. The suites' seed ranges (:data:`MAX_SUITE_EPISODES` each) are
never used by training: training envs are seeded from the training seed (small numbers; ``agents.train``
refuses an overlap) and its periodic evaluation from :data:`VALIDATION_SEED`. All episodes fly in one
:class:`~quadcopter_env.envs.vector_env.QuadcopterVectorEnv`, so a controller sees one batch of observations per
control step.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.cli import OneLineParser, import_task_modules
from agents.common import atomic_write_text, parse_env_overrides, read_json_document
from agents.policies import (
    TRUST_NOTICE,
    Controller,
    baseline_names,
    check_layout,
    check_source,
    env_layout,
    load_controller,
)
from agents.rollout import Flight
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
from quadcopter_env.physics.dynamics import P_N, Q_NC
from quadcopter_env.physics.params import MOTOR_ORDER
from quadcopter_env.physics.rotations import euler_from_quat, tilt_angle
from quadcopter_env.tasks import track

#: First episode seed of the final evaluation (``seed, seed + 1, ...``); no training run uses this range.
EVAL_SEED = 1_000_000
#: First episode seed of the periodic evaluation during training (used to stop at the criterion).
VALIDATION_SEED = 2_000_000
#: First episode seeds of the ``robust`` and ``thrown`` suites: held out from every training run.
ROBUST_SEED = 3_000_000
THROWN_SEED = 4_000_000
#: First episode seeds of the ``track`` and ``track_robust`` suites: held out from every training run.
TRACK_SEED = 5_000_000
TRACK_ROBUST_SEED = 6_000_000
#: Episodes a suite can fly (``--episodes``, in every suite); training keeps its seeds clear of this many from
#: each suite seed.
MAX_SUITE_EPISODES = 1000

#: Env keywords that belong to the controller (how it observes and how often it acts): a suite takes them
#: from the run's ``config.yaml``; a suite that fixes one of them refuses a controller that differs.
CONTROLLER_KEYWORDS: tuple[str, ...] = (
    "action",
    "observation",
    "action_history",
    "position_error_integral",
    "position_error_integral_radius_m",
    "observation_delay_steps",
    "imu",
    "control_hz",
    "substeps",
    "allow_coarse_rk4",
    "reward_weights",
)
#: Env keywords the ``nominal`` suite leaves out of a run's config: it flies the nominal vehicle.
PERTURBATION_KEYWORDS: tuple[str, ...] = ("randomize", "disturbance", "observation_noise")


class SuiteMismatchError(ValueError):
    """A controller the suite cannot fly (its task, observation or airframe differs); ``--suite all`` skips it."""


@dataclasses.dataclass(frozen=True)
class Suite:
    """A fixed set of env keywords and held-out episode seeds that a controller is judged on.

    Attributes:
        name: the ``--suite`` name.
        seed: first episode seed (``seed, seed + 1, ...``).
        env: the suite's env keywords; they replace the controller's own, except :data:`CONTROLLER_KEYWORDS`
            that the suite does not fix.
        description: one line for the table; ``{reference}`` in it stands for the flown reference path
            (:func:`describe_suite`).
        criterion: what an episode must do: ``"hover"`` (:class:`HoverCriterion`) or ``"tracking"``
            (:class:`TrackingCriterion`), a key of :data:`CRITERIA`.
    """

    name: str
    seed: int
    env: Mapping[str, Any]
    description: str
    criterion: str = "hover"

    @property
    def task(self) -> str:
        """The task the suite flies (``env["task"]``, default ``"hover"``)."""
        return str(self.env.get("task", "hover"))

    @property
    def line(self) -> str:
        """The suite's line as the tables print it, from its own keywords (:func:`describe_suite`)."""
        return describe_suite(self, self.env, {})


#: The suites (module docstring). ``nominal`` is the controller's own env (its run's ``config.yaml``, or
#: the default env for a baseline) without randomisation, disturbance or noise.
SUITES: dict[str, Suite] = {
    "nominal": Suite("nominal", EVAL_SEED, {}, "the run's own env, nominal vehicle (no randomize/disturbance/noise)"),
    "robust": Suite(
        "robust",
        ROBUST_SEED,
        {"model": "cf2x", "randomize": "cf2x", "disturbance": "l2f", "observation_noise": "l2f"},
        "cf2x with motor lag, a randomised vehicle, a constant force and torque, and noise every episode",
    ),
    "thrown": Suite(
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
    ),
    "track": Suite(
        "track",
        TRACK_SEED,
        {"model": "cf2x", "task": "track", "reference": "figure8"},
        "cf2x nominal, tracking {reference}",
        criterion="tracking",
    ),
    "track_robust": Suite(
        "track_robust",
        TRACK_ROBUST_SEED,
        {
            "model": "cf2x",
            "task": "track",
            "reference": "figure8",
            "randomize": "cf2x",
            "disturbance": "l2f",
            "observation_noise": "l2f",
        },
        "{reference}, as the track suite, with the robust suite's vehicle, force and torque, and noise",
        criterion="tracking",
    ),
}
SUITE_NAMES: tuple[str, ...] = tuple(SUITES)
#: The suites a run of each task flies when ``--suite`` is not given: its task's nominal suite (another task's
#: run, or baselines alone: ``nominal``).
DEFAULT_SUITES: dict[str, tuple[str, ...]] = {"hover": ("nominal",), "track": ("track",)}


def default_suites(sources: Sequence[str]) -> list[str]:
    """The suites of a command without ``--suite``: :data:`DEFAULT_SUITES` of the first run folder's task."""
    from agents.policies import read_run_config

    runs = [s for s in sources if Path(s).is_dir() and (Path(s) / "config.yaml").is_file()]
    if not runs:
        return ["nominal"]
    task = str((read_run_config(runs[0]).get("env") or {}).get("task", "hover"))
    return list(DEFAULT_SUITES.get(task, ("nominal",)))


#: The tracking task's references as the suite lines name them.
REFERENCE_NAMES = {"circle": "circle", "figure8": "figure eight", "lissajous": "Lissajous curve"}


def suite_overrides(suite: Suite, overrides: Mapping[str, Any]) -> dict[str, Any]:
    """The ``--set`` keywords that change what defines ``suite``: its own keywords, its task's keywords and the
    perturbations, each set to another value than the suite's (or the task's default). None for ``nominal``,
    which is the controller's own env whatever ``--set`` gives (its ``env`` in ``metrics.json`` says it)."""
    if suite.name == "nominal":
        return {}
    from quadcopter_env.registration import TASKS

    settings = TASKS[suite.task].SETTINGS if suite.task in TASKS else None
    fields = {f.name: f for f in dataclasses.fields(settings)} if settings else {}

    def defined(key: str) -> Any:
        if key in suite.env:
            return suite.env[key]
        field = fields.get(key)
        if field is not None and field.default is not dataclasses.MISSING:
            return field.default
        return None  # a perturbation the suite leaves off

    defining = {*suite.env, *fields, *PERTURBATION_KEYWORDS}
    return {key: value for key, value in overrides.items() if key in defining and value != defined(key)}


def suite_label(suite: Suite, overrides: Mapping[str, Any]) -> str:
    """The name a suite's results are printed and stored under (``metrics.json`` ``suites``): its name, or,
    when ``--set`` changes what defines it (:func:`suite_overrides`), its name and those keywords, as
    ``track[reference=circle]``, so the suite's own entry keeps only evaluations on its own definition."""
    changed = suite_overrides(suite, overrides)
    if not changed:
        return suite.name
    return f"{suite.name}[{','.join(f'{k}={_value_text(v)}' for k, v in changed.items())}]"


def _value_text(value: Any) -> str:
    """A keyword's value as ``--set`` writes it (a string bare, anything else as JSON)."""
    return value if isinstance(value, str) else json.dumps(value)


def describe_suite(suite: Suite, env_kwargs: Mapping[str, Any], overrides: Mapping[str, Any]) -> str:
    """The suite's line, from the keywords flown: the reference path the env builds from them (shape, size,
    period and peak speed of the task's settings) and the keywords ``--set`` changed."""
    description = suite.description
    if "{reference}" in description:
        from quadcopter_env.envs.env import EnvSettings

        description = description.format(reference=describe_reference(EnvSettings.from_kwargs(**env_kwargs).task))
    changed = suite_overrides(suite, overrides)
    if changed:
        description += f"; --set {' '.join(f'{k}={_value_text(v)}' for k, v in changed.items())}"
    return description


def describe_reference(task: Any) -> str:
    """The tracking task's reference in words and figures, from its settings (:class:`~quadcopter_env.tasks.
    track.TrackTask`): ``the figure eight (1 m, 10 s period, peak 1.40 m/s)``."""
    if task.reference == "waypoints":
        return f"a loop of {task.num_waypoints} waypoints at {task.speed_m_s:g} m/s"
    s_x, s_y = (float(v) for v in task.size_m)
    size = f"{s_x:g} m" if s_x == s_y else f"{s_x:g} x {s_y:g} m"
    name = REFERENCE_NAMES.get(task.reference, task.reference)
    return f"the {name} ({size}, {task.period_s:g} s period, peak {task.peak_speed_m_s():.2f} m/s)"


def suite_env_kwargs(
    suite: Suite, own: Mapping[str, Any], who: str = "the controller", adapts: bool = False
) -> dict[str, Any]:
    """The env keywords ``who`` flies in ``suite``, given its own (a run's ``config.yaml`` ``env``).

    Raises :class:`SuiteMismatchError` (one line) when the suite flies another task than the controller's own
    (its observation has other blocks) or fixes a controller keyword to another value than its own, unless the
    controller ``adapts`` (a baseline, built for the suite's env).
    """
    own = dict(own)
    own_task = str(own.get("task", "hover"))
    if not adapts and own_task != suite.task:
        raise SuiteMismatchError(_task_mismatch(who, own_task, suite, own))
    if suite.name == "nominal":
        return {k: v for k, v in own.items() if k not in PERTURBATION_KEYWORDS}
    defaults = {
        "observation": "euler",
        "action_history": 0,
        "position_error_integral": None,
        "position_error_integral_radius_m": None,
        "observation_delay_steps": 0,
    }
    for key, value in suite.env.items():
        if not adapts and key in CONTROLLER_KEYWORDS and own.get(key, defaults.get(key)) != value:
            raise SuiteMismatchError(
                f"{who} was made for {key}={own.get(key, defaults.get(key))!r}, but the {suite.name} suite flies "
                f"{key}={value!r}: train with --set env.{key}={value} (or leave the {suite.name} suite out)"
            )
    kwargs = {k: v for k, v in own.items() if k in CONTROLLER_KEYWORDS}
    kwargs.update(suite.env)
    return kwargs


def _task_mismatch(who: str, own_task: str, suite: Suite, own: Mapping[str, Any] | None = None) -> str:
    """The one line refusing ``who``, made for ``own_task``, in ``suite`` (another task): the observation
    blocks one task has and the other lacks, by name, and a training that makes a run the suite flies
    (:func:`task_training_hint`)."""
    from quadcopter_env.registration import TASKS

    own_blocks = {b for b, width in TASKS[own_task].OBSERVATION.blocks if width} if own_task in TASKS else set()
    suite_blocks = {b for b, width in TASKS[suite.task].OBSERVATION.blocks if width}
    lacks = sorted(suite_blocks - own_blocks)
    extra = sorted(own_blocks - suite_blocks)
    why = (
        f" (its observation lacks the {suite.task} task's {', '.join(lacks)})"
        if lacks
        else f" (its observation has the {own_task} task's {', '.join(extra)})"
        if extra
        else ""
    )
    return (
        f"{who} was made for task={own_task!r}{why}, but the {suite.name} suite flies task={suite.task!r}: "
        f"{task_training_hint(suite.task, own or {})} (or leave the {suite.name} suite out)"
    )


def task_training_hint(task: str, own: Mapping[str, Any]) -> str:
    """How to train a run of ``task``: a shipped training config of that task (the one nearest the run's
    ``action``, ``model`` and ``observation``), since ``--set env.task`` alone keeps the config's reward weights,
    whose terms are the other task's; without such a config, ``--set`` of the task and its default weights."""
    from agents.common import CONFIG_DIR, load_config

    def distance(path: Path) -> tuple[int, int]:
        env = load_config(path).get("env", {})
        keys = ("action", "model", "observation")
        defaults = {"action": "motor_speeds", "model": "crazyflie", "observation": "euler"}
        return sum(env.get(k, defaults[k]) != own.get(k, defaults[k]) for k in keys), len(path.name)

    shipped = [p for p in sorted(CONFIG_DIR.glob("ppo_*.yaml")) if _config_task(p) == task]
    if not shipped:
        return f"train with --set env.task={task} --set env.reward_weights=null (the task's own reward weights)"
    path = min(shipped, key=distance)
    return f"train with --config {_shown_path(path)}, a {task} config"


def _config_task(path: Path) -> str | None:
    """The task a training config trains (None: not a training config this command can read)."""
    from agents.common import load_config

    try:
        return str(load_config(path).get("env", {}).get("task", "hover"))
    except (ValueError, TypeError, FileNotFoundError):
        return None


def _shown_path(path: Path) -> str:
    """``path`` relative to the current folder when it lies below it (``configs/ppo_track_cf2x.yaml``)."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


@dataclasses.dataclass(frozen=True)
class HoverCriterion:
    """When an episode hovers, and how many must (the project's definition; see the module docstring).

    Attributes:
        name: the criterion's name in ``metrics.json``.
        window_s: the final part of the episode that is judged (s).
        max_error_m: the distance to the target must stay under this over the window (m).
        mean_error_m: the mean distance over the window must stay under this (m).
        max_tilt_deg: the tilt must stay under this over the window (degrees).
        success_fraction: the share of episodes that must succeed (95 of 100).
    """

    name: str = "hover"
    window_s: float = 5.0
    max_error_m: float = 0.10
    mean_error_m: float = 0.05
    max_tilt_deg: float = 10.0
    success_fraction: float = 0.95

    def required_successes(self, episodes: int) -> int:
        """Successes needed to pass with ``episodes`` episodes (95 of 100)."""
        return math.ceil(self.success_fraction * episodes - 1e-9)


@dataclasses.dataclass(frozen=True)
class TrackingCriterion:
    """When an episode tracks its moving reference, and how many must: the tracking task's criterion
    (:mod:`quadcopter_env.tasks.track`: :data:`~quadcopter_env.tasks.track.CRITERION_RMS_M`,
    :data:`~quadcopter_env.tasks.track.CRITERION_WINDOW_S`, :func:`~quadcopter_env.tasks.track.tracking_rms_m`).

    ================  =======================================================================  =====  ========
    attribute         meaning                                                                  unit   default
    ================  =======================================================================  =====  ========
    name              the criterion's name in ``metrics.json``                                 -      tracking
    window_s          the final part of the episode that is judged                             s      5.0
    rms_m             the RMS of the distance ``|p_N - p*|`` to the reference over the window  m      0.1
                      must stay under this (and the episode must not be terminated)
    success_fraction  the share of episodes that must succeed (95 of 100)                      -      0.95
    ================  =======================================================================  =====  ========
    """

    name: str = "tracking"
    window_s: float = track.CRITERION_WINDOW_S
    rms_m: float = track.CRITERION_RMS_M
    success_fraction: float = 0.95

    def required_successes(self, episodes: int) -> int:
        """Successes needed to pass with ``episodes`` episodes (95 of 100)."""
        return math.ceil(self.success_fraction * episodes - 1e-9)


#: The criteria a :class:`Suite` names.
CRITERIA: dict[str, HoverCriterion | TrackingCriterion] = {"hover": HoverCriterion(), "tracking": TrackingCriterion()}


def criterion_for(env_kwargs: Mapping[str, Any]) -> HoverCriterion | TrackingCriterion:
    """The criterion of the task ``env_kwargs`` fly: tracking for ``task="track"``, else hover."""
    return CRITERIA["tracking" if env_kwargs.get("task", "hover") == track.NAME else "hover"]


@dataclasses.dataclass(frozen=True)
class Rollout:
    """What ``n`` lockstep episodes of ``T`` control steps recorded (time-major arrays, SI units).

    ``error_m`` is the distance to the reference position (the task state's ``reference_N`` after each step:
    the moving reference of the tracking task, the target of hover), ``tilt_rad`` the angle of c_z from n_z,
    ``euler_rad`` the paper's roll, pitch, yaw of the true state (in every observation mode), ``omega_rad_s``
    the applied motor speeds, ``reward`` the per-step reward. Rows after an episode's end (``steps_flown``)
    belong to no episode and are zero. ``layout`` is the airframe's (:data:`~quadcopter_env.physics.params.MOTOR_ORDER`
    names the motors of ``omega_rad_s``).
    """

    dt: float
    omega_hover: float
    error_m: np.ndarray  #: (T, n)
    tilt_rad: np.ndarray  #: (T, n)
    euler_rad: np.ndarray  #: (T, n, 3)
    omega_rad_s: np.ndarray  #: (T, n, 4)
    reward: np.ndarray  #: (T, n)
    steps_flown: np.ndarray  #: (n,) int, the episode's length in control steps
    terminated: np.ndarray  #: (n,) bool
    termination: np.ndarray  #: (n,) str, the reason ("" when not terminated)
    layout: str = "plus"

    @property
    def num_steps(self) -> int:
        return self.error_m.shape[0]

    @property
    def time_s(self) -> np.ndarray:
        """Time (s) at the end of each control step."""
        return self.dt * np.arange(1, self.num_steps + 1)


def rollout(
    controller: Controller, env_kwargs: Mapping[str, Any] | None = None, episodes: int = 100, seed: int = EVAL_SEED
) -> Rollout:
    """Fly ``episodes`` full episodes of ``Quadcopter-v0`` at once (episode ``i`` seeded ``seed + i``).

    The controller gets the observations of the episodes still flying, ``(n_flying, obs_size)`` float32, and
    returns actions ``(n_flying, 4)``; a controller with state gets every episode's row (:mod:`agents.rollout`).
    The attitude is read from the true state, whatever the observation mode; the distance is to the task
    state's ``reference_N`` block after the step (the task's ``STATE`` layout).
    """
    flight = Flight(controller, env_kwargs, episodes, seed)
    settings, steps = flight.settings, flight.max_steps
    p = settings.params
    reference = settings.task_component.STATE["reference_N"]

    error = np.zeros((steps, episodes))
    tilt = np.zeros((steps, episodes))
    euler = np.zeros((steps, episodes, 3))
    omega = np.zeros((steps, episodes, 4))
    reward = np.zeros((steps, episodes))
    steps_flown = np.full(episodes, steps)
    code = np.zeros(episodes, dtype=np.int64)
    for step in flight:
        t, rows, out = step.t, step.rows, step.out
        state = out.state[rows]
        error[t, rows] = np.linalg.norm(state[:, P_N] - step.task_states[rows][:, reference], axis=1)
        tilt[t, rows] = tilt_angle(state[:, Q_NC])
        euler[t, rows] = euler_from_quat(state[:, Q_NC])
        omega[t, rows] = out.omega[rows]
        reward[t, rows] = out.reward[rows]
        ended = rows[out.terminated[rows]]
        steps_flown[ended] = t + 1
        code[ended] = out.termination[ended]
    return Rollout(
        dt=settings.dt,
        omega_hover=float(p.omega_hover),
        error_m=error,
        tilt_rad=tilt,
        euler_rad=euler,
        omega_rad_s=omega,
        reward=reward,
        steps_flown=steps_flown,
        terminated=code != 0,
        termination=np.asarray(settings.task_component.TERMINATION_REASONS)[code],
        layout=str(p.layout),
    )


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """The hover criterion applied to a :class:`Rollout`, per episode and in summary.

    Steady-state figures are over the criterion's final window of the episodes that were not terminated
    (NaN if none was). Motor effort is the mean over the steps flown, motors and episodes of
    ``|omega - omega_hover| / omega_hover``: 0 for a vehicle that holds the hover speed.
    """

    name: str
    episodes: int
    seed: int
    successes: int
    required: int
    passed: bool
    crash_rate: float
    ss_error_mean_m: float  #: mean over surviving episodes of their mean distance in the window
    ss_error_max_m: float  #: largest distance in the window over surviving episodes
    ss_tilt_max_deg: float  #: largest tilt in the window over surviving episodes
    motor_effort: float
    mean_return: float
    terminations: dict[str, int]
    success: np.ndarray = dataclasses.field(repr=False)  #: (n,) bool, per episode
    episode_error_mean_m: np.ndarray = dataclasses.field(repr=False)  #: (n,) mean distance in the window

    def to_dict(self) -> dict[str, Any]:
        """The summary as plain JSON-ready values (per-episode arrays left out)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.repr}
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in out.items()}


@dataclasses.dataclass(frozen=True)
class TrackingEvaluation(Evaluation):
    """The tracking criterion applied to a :class:`Rollout`: the hover evaluation's figures (distances to the
    moving reference) and the RMS distance over the window that decides each episode."""

    ss_error_rms_mean_m: float = math.nan  #: mean over surviving episodes of their RMS distance in the window
    ss_error_rms_max_m: float = math.nan  #: largest RMS distance in the window over surviving episodes
    #: (n,) RMS distance in the window (NaN: terminated)
    episode_error_rms_m: np.ndarray = dataclasses.field(default=None, repr=False)  # type: ignore[assignment]


def judge(
    run: Rollout,
    name: str = "",
    seed: int = EVAL_SEED,
    criterion: HoverCriterion | TrackingCriterion | None = None,
) -> Evaluation:
    """Apply the hover criterion (default) or the tracking criterion (a :class:`TrackingEvaluation`) to every
    episode of ``run``."""
    if isinstance(criterion, TrackingCriterion):
        return _judge_tracking(run, name, seed, criterion)
    criterion = criterion or HoverCriterion()
    window = round(criterion.window_s / run.dt)
    if window < 1 or window > run.num_steps:
        raise ValueError(
            f"the criterion judges the last {criterion.window_s} s, but the episodes last "
            f"{run.num_steps * run.dt:g} s: set episode_seconds to at least {criterion.window_s}"
        )
    last = slice(run.num_steps - window, run.num_steps)
    survived = ~run.terminated
    err_max = run.error_m[last].max(axis=0)
    err_mean = run.error_m[last].mean(axis=0)
    tilt_max_deg = np.degrees(run.tilt_rad[last].max(axis=0))
    success = (
        survived
        & (err_max < criterion.max_error_m)
        & (err_mean < criterion.mean_error_m)
        & (tilt_max_deg < criterion.max_tilt_deg)
    )
    episodes = run.error_m.shape[1]
    flown = np.arange(run.num_steps)[:, None] < run.steps_flown[None, :]
    deviation = np.abs(run.omega_rad_s / run.omega_hover - 1.0).mean(axis=2)
    effort = float(deviation[flown].mean())
    reasons, counts = np.unique(run.termination[run.terminated], return_counts=True)
    required = criterion.required_successes(episodes)

    def over_survivors(values: np.ndarray, reduce: Any) -> float:
        return float(reduce(values[survived])) if survived.any() else math.nan

    return Evaluation(
        name=name,
        episodes=episodes,
        seed=seed,
        successes=int(success.sum()),
        required=required,
        passed=bool(success.sum() >= required),
        crash_rate=float(run.terminated.mean()),
        ss_error_mean_m=over_survivors(err_mean, np.mean),
        ss_error_max_m=over_survivors(err_max, np.max),
        ss_tilt_max_deg=over_survivors(tilt_max_deg, np.max),
        motor_effort=effort,
        mean_return=float(run.reward.sum(axis=0).mean()),
        terminations={str(r): int(c) for r, c in zip(reasons, counts, strict=True)},
        success=success,
        episode_error_mean_m=np.where(survived, err_mean, np.nan),
    )


def _judge_tracking(run: Rollout, name: str, seed: int, criterion: TrackingCriterion) -> TrackingEvaluation:
    """The tracking criterion on every episode of ``run``: not terminated, and the RMS distance to the
    reference over the last ``window_s`` (:func:`quadcopter_env.tasks.track.tracking_rms_m`) under ``rms_m``."""
    hover = judge(run, name, seed, HoverCriterion(window_s=criterion.window_s))  # the window's figures
    survived = ~run.terminated
    control_hz = 1.0 / run.dt
    rms = np.array(
        [
            track.tracking_rms_m(run.error_m[: run.steps_flown[i], i], control_hz, criterion.window_s)
            for i in range(run.error_m.shape[1])
        ]
    )
    success = survived & (rms < criterion.rms_m)
    required = criterion.required_successes(success.size)
    fields = {f.name: getattr(hover, f.name) for f in dataclasses.fields(Evaluation)}
    fields.update(
        successes=int(success.sum()), required=required, passed=bool(success.sum() >= required), success=success
    )
    return TrackingEvaluation(
        **fields,
        ss_error_rms_mean_m=float(rms[survived].mean()) if survived.any() else math.nan,
        ss_error_rms_max_m=float(rms[survived].max()) if survived.any() else math.nan,
        episode_error_rms_m=np.where(survived, rms, np.nan),
    )


def evaluate_controller(
    controller: Controller,
    env_kwargs: Mapping[str, Any] | None = None,
    *,
    name: str = "",
    episodes: int = 100,
    seed: int = EVAL_SEED,
    criterion: HoverCriterion | TrackingCriterion | None = None,
) -> Evaluation:
    """Roll out ``episodes`` episodes under ``controller`` and judge them on ``criterion`` (default hover)."""
    return judge(rollout(controller, env_kwargs, episodes, seed), name=name, seed=seed, criterion=criterion)


# ----------------------------------------------------------------------------------------------------
# Reporting


def format_columns(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """Lines of a plain-text table: the header, a rule under each column, the rows; two spaces between columns.

    The first column is aligned left (names), the others right (figures).
    """
    widths = [max(len(h), *(len(row[k]) for row in rows)) for k, h in enumerate(headers)]

    def line(cells: Sequence[str]) -> str:
        first, *rest = cells
        return "  ".join([f"{first:<{widths[0]}}", *(f"{c:>{w}}" for c, w in zip(rest, widths[1:], strict=True))])

    return [line(headers), "  ".join("-" * w for w in widths), *(line(row) for row in rows)]


#: Columns of :func:`format_table`, units in brackets.
TABLE_HEADERS: tuple[str, ...] = (
    "controller",
    "hover",
    "pass",
    "crash",
    "ss error mean (m)",
    "ss error max (m)",
    "ss tilt max (deg)",
    "motor effort",
)


#: Columns of :func:`format_table` for evaluations on the tracking criterion.
TRACKING_TABLE_HEADERS: tuple[str, ...] = (
    "controller",
    "track",
    "pass",
    "crash",
    "ss rms mean (m)",
    "ss rms max (m)",
    "ss error max (m)",
    "motor effort",
)


def _figure(v: float) -> str:
    return "-" if math.isnan(v) else f"{v:.3g}"


def format_table(results: Sequence[Evaluation]) -> str:
    """A plain-text table of evaluations, one row each (:data:`TABLE_HEADERS`, or :data:`TRACKING_TABLE_HEADERS`
    for evaluations on the tracking criterion), and what its columns mean."""
    if results and all(isinstance(r, TrackingEvaluation) for r in results):
        return _format_tracking_table(results)  # type: ignore[arg-type]
    figure = _figure

    rows = [
        (
            r.name,
            f"{r.successes}/{r.episodes}",
            "yes" if r.passed else "no",
            f"{r.crash_rate:.0%}",
            figure(r.ss_error_mean_m),
            figure(r.ss_error_max_m),
            figure(r.ss_tilt_max_deg),
            f"{r.motor_effort:.3g}",
        )
        for r in results
    ]
    criterion = HoverCriterion()
    legend = (
        f"hover: not terminated, and over the last {criterion.window_s:g} s within {criterion.max_error_m} m of "
        f"the target (mean {criterion.mean_error_m} m) and {criterion.max_tilt_deg:g} deg of level; pass: "
        f"{criterion.success_fraction:.0%} of episodes. ss: over that window, episodes not terminated. "
        "motor effort: mean |omega - omega_hover| / omega_hover."
    )
    return "\n".join([*format_columns(TABLE_HEADERS, rows), legend])


def _format_tracking_table(results: Sequence[TrackingEvaluation]) -> str:
    """:func:`format_table` for evaluations on the tracking criterion."""
    rows = [
        (
            r.name,
            f"{r.successes}/{r.episodes}",
            "yes" if r.passed else "no",
            f"{r.crash_rate:.0%}",
            _figure(r.ss_error_rms_mean_m),
            _figure(r.ss_error_rms_max_m),
            _figure(r.ss_error_max_m),
            f"{r.motor_effort:.3g}",
        )
        for r in results
    ]
    criterion = TrackingCriterion()
    legend = (
        f"track (the tracking criterion): not terminated, and over the last {criterion.window_s:g} s the RMS "
        f"distance to the moving reference under {criterion.rms_m} m; pass: {criterion.success_fraction:.0%} of "
        "episodes. ss: over that window, episodes not terminated. motor effort: mean |omega - omega_hover| / "
        "omega_hover."
    )
    return "\n".join([*format_columns(TRACKING_TABLE_HEADERS, rows), legend])


def metrics_document(
    results: Sequence[Evaluation],
    env_kwargs: Mapping[str, Any],
    criterion: HoverCriterion | TrackingCriterion | None = None,
) -> dict[str, Any]:
    """The ``evaluation`` section of ``metrics.json``: criterion (default hover; the tracking criterion names
    itself), env keywords, seeds, one entry per controller."""
    return {
        "criterion": dataclasses.asdict(criterion or HoverCriterion()),
        "env": dict(env_kwargs),
        "results": {r.name: r.to_dict() for r in results},
    }


def write_metrics(path: str | Path, evaluation: Mapping[str, Any], **sections: Any) -> Path:
    """Write ``metrics.json`` atomically: its ``evaluation`` section and any other sections given.

    Sections already in the file and not given (such as ``training``, written by ``agents.train``) are kept.
    """
    path = Path(path)
    document = read_json_document(path)
    document.update(sections)
    document["evaluation"] = dict(evaluation)
    return atomic_write_text(path, json.dumps(document, indent=2) + "\n")


def write_suite_metrics(path: str | Path, suites: Mapping[str, Mapping[str, Any]]) -> Path:
    """Merge suites' evaluations into the ``suites`` section of ``metrics.json``, atomically.

    ``suites`` maps a suite name to its :func:`metrics_document`; it replaces that suite's entry. The other
    suites' entries and every other section (``training``, and ``evaluation``: the final evaluation of
    ``agents.train``) are kept.
    """
    path = Path(path)
    document = read_json_document(path)
    kept = document.get("suites")
    document["suites"] = {**(kept if isinstance(kept, dict) else {}), **{k: dict(v) for k, v in suites.items()}}
    return atomic_write_text(path, json.dumps(document, indent=2) + "\n")


def plot_rollouts(rollouts: Mapping[str, Rollout], path: str | Path, episodes: int = 4) -> Path:
    """A PNG with one column per controller: distance to the target, attitude and motor speeds over time."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:  # pragma: no cover - depends on the installed extras
        raise ImportError("--plot needs matplotlib: pip install 'quadcopter_env[dev]' (or matplotlib)") from err
    names = list(rollouts)
    fig, axes = plt.subplots(3, len(names), figsize=(4.5 * len(names), 8), sharex=True, squeeze=False)
    for col, name in enumerate(names):
        run = rollouts[name]
        t = run.time_s
        for i in range(min(episodes, run.error_m.shape[1])):
            flown = slice(0, run.steps_flown[i])
            color = f"C{i}"
            axes[0, col].semilogy(t[flown], np.maximum(run.error_m[flown, i], 1e-9), color=color, label=f"ep {i}")
            for j, style in enumerate(("-", "--", ":")):
                axes[1, col].plot(t[flown], np.degrees(run.euler_rad[flown, i, j]), style, color=color, lw=0.9)
            for j, style in enumerate(("-", "--", ":", "-.")):
                axes[2, col].plot(t[flown], run.omega_rad_s[flown, i, j], style, color=color, lw=0.8)
        axes[0, col].set_title(name)
        axes[0, col].axhline(HoverCriterion().max_error_m, color="k", lw=0.6, ls="--")
        axes[2, col].axhline(run.omega_hover, color="k", lw=0.6, ls="--")
        axes[2, col].set_xlabel("time (s)")
    axes[0, 0].set_ylabel("distance to target (m)")
    axes[1, 0].set_ylabel("roll -, pitch --, yaw : (deg)")
    for col, name in enumerate(names):  # each airframe's own motor names, on the first column of each layout
        layout = rollouts[name].layout
        if col == 0 or layout != rollouts[names[col - 1]].layout:
            styles = zip(MOTOR_ORDER[layout], ("-", "--", ":", "-."), strict=True)
            motors = ", ".join(f"{motor.split()[0]} {style}" for motor, style in styles)  # "front", "M1", ...
            axes[2, col].set_ylabel(f"motor speed (rad/s)\n{motors}")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ----------------------------------------------------------------------------------------------------
# Command line


def main(argv: Sequence[str] | None = None) -> dict[str, Evaluation]:
    """Run the command line; returns the evaluations by controller name (``suite/name`` for several suites)."""
    parser = OneLineParser(prog="python -m agents.evaluate", description=__doc__.split("\n\n")[0], epilog=TRUST_NOTICE)
    parser.add_argument(
        "sources", nargs="*", help=f"run folders (from agents.train) and/or baselines: {', '.join(baseline_names())}"
    )
    parser.add_argument(
        "--suite",
        nargs="+",
        metavar="SUITE",
        help=f"one or more of {', '.join(SUITE_NAMES)} (space- or comma-separated), or all: every suite, each "
        "controller skipped with a note where it cannot fly (default: the first run folder's task's, "
        + ", ".join(f"{task}: {' '.join(names)}" for task, names in DEFAULT_SUITES.items())
        + "; nominal without a run folder)",
    )
    parser.add_argument(
        "--episodes",
        "-n",
        type=int,
        default=100,
        help=f"episodes per controller and suite (default 100, at most {MAX_SUITE_EPISODES})",
    )
    parser.add_argument("--seed", type=int, help=f"first episode seed (default: the suite's; nominal {EVAL_SEED})")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="env keyword override")
    parser.add_import_option(
        "import a module that registers a task (or is one), for --set task=NAME (a run imports its own)"
    )
    parser.add_argument(
        "--output",
        "-o",
        type=Path,
        help="metrics file to write, section suites (default: the first run folder's metrics.json; none)",
    )
    parser.add_argument("--plot", type=Path, metavar="PNG", help="also plot a few episodes of each controller")
    parser.add_argument("--plot-episodes", type=int, default=4, help="episodes per controller in the plot")
    args = parser.parse_args(argv)

    try:
        import_task_modules(args.imports)
        suites, strict = parse_suites(default_suites(args.sources) if args.suite is None else args.suite)
        check_episodes(args.episodes)
        if not args.sources:
            raise ValueError(f"give at least one run folder or baseline ({', '.join(baseline_names())})")
        output = _check_outputs(args)
        overrides = parse_env_overrides(args.set)
        for source in args.sources:
            check_source(source)
        # Every controller and env, checked before any episode flies.
        plan, skipped = _plan(args.sources, suites, overrides, strict=strict)
        if not plan:
            reasons = "; ".join(skipped.values())
            raise ValueError(f"no controller can fly {', '.join(s.name for s in suites)}: {reasons}")
    except (ValueError, TypeError, FileNotFoundError, ImportError) as err:
        parser.fail(str(err))
    for (suite_name, name), reason in skipped.items():
        print(f"skipped {name} in suite {suite_name}: {reason}")

    labels = {suite.name: suite_label(suite, overrides) for suite in suites}
    results: dict[str, list[Evaluation]] = {}
    rollouts, env_used = {}, {}
    for suite, name, controller, env_kwargs in plan:
        seed = suite.seed if args.seed is None else args.seed
        run = rollout(controller, env_kwargs, args.episodes, seed)
        results.setdefault(suite.name, []).append(judge(run, name=name, seed=seed, criterion=CRITERIA[suite.criterion]))
        rollouts[name if len(suites) == 1 else f"{labels[suite.name]}/{name}"] = run
        env_used.setdefault(suite.name, env_kwargs)
    flown = [suite for suite in suites if suite.name in results]
    for suite in flown:
        if len(suites) > 1 or suite.name != "nominal":
            first = suite.seed if args.seed is None else args.seed
            description = describe_suite(suite, env_used[suite.name], overrides)
            print(f"\nsuite {labels[suite.name]}: {description}; {suite.criterion} criterion; seeds from {first}")
        print(format_table(results[suite.name]))
    if len(suites) > 1:
        print("\n" + format_suite_summary({labels[s.name]: results.get(s.name, []) for s in suites}))
    if output is not None:
        documents = {}
        for suite in flown:
            criterion = CRITERIA[suite.criterion]
            label = labels[suite.name]
            documents[label] = metrics_document(results[suite.name], env_used[suite.name], criterion)
            documents[label]["skipped"] = {n: why for (s, n), why in skipped.items() if s == suite.name}
        print(f"wrote {write_suite_metrics(output, documents)} (section suites: {', '.join(documents)})")
    if args.plot:
        print(f"wrote {plot_rollouts(rollouts, args.plot, args.plot_episodes)}")
    if len(suites) == 1:
        return {r.name: r for r in results[suites[0].name]}
    return {f"{labels[suite]}/{r.name}": r for suite, rows in results.items() for r in rows}


def format_suite_summary(results: Mapping[str, Sequence[Evaluation]]) -> str:
    """Successes of every controller (rows) on every suite (columns), ``*`` where it passes, ``-`` not flown."""
    suites = list(results)
    names = list(dict.fromkeys(r.name for rows in results.values() for r in rows))
    rows = []
    for name in names:
        cells = [name]
        for suite in suites:
            r = next((r for r in results[suite] if r.name == name), None)
            cells.append("-" if r is None else f"{r.successes}/{r.episodes}{'*' if r.passed else ' '}")
        rows.append(cells)
    legend = "successes per suite; * passes (95%); - not flown (skipped)"
    return "\n".join([*format_columns(["controller", *suites], rows), legend])


def parse_suites(items: Sequence[str]) -> tuple[list[Suite], set[str]]:
    """The suites of ``--suite`` (names, space- or comma-separated, or ``all``), and those named explicitly.

    A suite named explicitly refuses a controller that cannot fly it; one that only ``all`` brings in skips it.
    """
    names = [name.strip() for item in items for name in item.split(",") if name.strip()]
    for name in names:
        if name != "all" and name not in SUITES:
            try:
                check_source(name)
                hint = ": give the run folders and baselines before --suite"
            except (ValueError, FileNotFoundError):
                hint = ""
            raise ValueError(f"--suite must be one of {', '.join(SUITE_NAMES)} or all, got {name!r}{hint}")
    if not names:
        raise ValueError(f"--suite needs a name: {', '.join(SUITE_NAMES)} or all")
    strict = {name for name in names if name != "all"}
    chosen = set(SUITE_NAMES) if "all" in names else strict
    return [SUITES[name] for name in SUITE_NAMES if name in chosen], strict


def check_episodes(episodes: int) -> None:
    """``--episodes``: from 1 to :data:`MAX_SUITE_EPISODES` in every suite (each holds that many held-out seeds)."""
    if episodes < 1:
        raise ValueError(f"--episodes must be at least 1, got {episodes}")
    if episodes > MAX_SUITE_EPISODES:
        raise ValueError(
            f"--episodes: a suite holds {MAX_SUITE_EPISODES} held-out episodes, got {episodes}: "
            f"give at most {MAX_SUITE_EPISODES}"
        )


def _plan(
    sources: Sequence[str], suites: Sequence[Suite], overrides: Mapping[str, Any], strict: set[str] | None = None
) -> tuple[list[tuple[Suite, str, Controller, dict[str, Any]]], dict[tuple[str, str], str]]:
    """``(suite, name, controller, env keywords)`` for every suite and source, each env built once to check it.

    A run flies its own controller keywords (its ``config.yaml``); a baseline flies the vehicle of the first
    run folder given (or the default env), observing what the suite observes. ``--set`` goes on top. A run a
    suite cannot fly (:class:`SuiteMismatchError`) is refused in the suites named in ``strict`` (default: every
    suite) and skipped in the others; the second result gives the reason of each skip by ``(suite, name)``.
    """
    from agents.policies import PPOController, read_run_config

    strict = {s.name for s in suites} if strict is None else strict
    runs = [s for s in sources if Path(s).is_dir()]
    run_env = {k: v for k, v in (read_run_config(runs[0]).get("env") or {}).items()} if runs else {}
    loaded: dict[str, Any] = {}
    plan, skipped = [], {}
    for suite in suites:
        for source in sources:
            is_run = Path(source).is_dir()
            name = Path(source).name if is_run else str(source)
            try:
                if is_run:
                    own = dict(read_run_config(source).get("env") or {})
                    kwargs = suite_env_kwargs(suite, own, who=str(source))
                    kwargs.update(overrides)
                    _check_run_layout(str(source), own, kwargs, suite, overrides)
                    if source not in loaded:
                        loaded[source] = PPOController(source)
                    controller = loaded[source]
                else:
                    own = {k: v for k, v in run_env.items() if k not in CONTROLLER_KEYWORDS or k == "control_hz"}
                    kwargs = suite_env_kwargs(suite, own, who=name, adapts=True)
                    kwargs.update(overrides)
                    controller, _ = load_controller(source, kwargs)
            except SuiteMismatchError as err:
                if suite.name in strict:
                    raise
                skipped[(suite.name, name)] = str(err)
                continue
            env = QuadcopterVectorEnv(1, **kwargs)
            size = env.single_observation_space.shape[0]
            env.close()
            expected = getattr(controller, "observation_size", size)
            if expected != size:
                raise ValueError(
                    f"{source} takes {expected}-value observations, but the {suite.name} suite's env gives {size}: "
                    "its observation keywords differ from its training (check --set)"
                )
            plan.append((suite, name, controller, kwargs))
    return plan, skipped


def _check_run_layout(
    source: str, own: Mapping[str, Any], kwargs: Mapping[str, Any], suite: Suite, overrides: Mapping[str, Any]
) -> None:
    """Refuse a run whose airframe layout differs from the one it would fly in ``suite``.

    Through ``--set model=...``: a ``ValueError``, never skipped; through the suite's model:
    :class:`SuiteMismatchError`.
    """
    trained, flown = env_layout(own), env_layout(kwargs)
    where = f"the {suite.name} suite"
    if "model" in overrides:
        check_layout(source, trained, flown, f"{where} with model={overrides['model']!r}", "leave model out of --set")
    fix = f"train it on that airframe (--set env.model={kwargs.get('model')}) or leave the {suite.name} suite out"
    try:
        check_layout(source, trained, flown, where, fix)
    except ValueError as err:
        raise SuiteMismatchError(str(err)) from None


def _check_outputs(args: argparse.Namespace) -> Path | None:
    """The metrics file to write (None: none), after checking every output path, before any work."""
    if args.plot_episodes < 1:
        raise ValueError(f"--plot-episodes must be at least 1, got {args.plot_episodes}")
    run_dirs = [Path(s) for s in args.sources if Path(s).is_dir()]
    output = args.output or (run_dirs[0] / "metrics.json" if run_dirs else None)
    for option, path in (("--output", output), ("--plot", args.plot)):
        if path is not None and not path.parent.is_dir():
            raise FileNotFoundError(f"{option} {path}: the folder {path.parent} does not exist")
        if path is not None and path.is_dir():
            raise ValueError(f"{option} {path} is a folder: give a file name")
    if args.plot is not None and args.plot.suffix.lower() not in (".png", ".pdf", ".svg"):
        raise ValueError(f"--plot {args.plot}: give a .png (or .pdf, .svg) file")
    if output is not None:
        read_json_document(output)  # a damaged metrics file is reported now, not after the episodes
    return output


if __name__ == "__main__":
    main()
