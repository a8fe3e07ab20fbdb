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

**The tracking criterion** (``TrackingCriterion``, the ``track`` suites; :mod:`quadcopter_env.tasks.track`). An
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
folder's task (its ``DEFAULT_SUITES``, :func:`task_default_suites`: ``nominal`` for hover, ``track`` for
tracking; ``nominal`` for baselines alone). A run refused for its task is told which shipped training config
trains the suite's task (``--config configs/ppo_track_cf2x.yaml``): ``--set env.task`` alone would keep the
other task's reward weights. The suites and criteria are the tasks' own (:mod:`quadcopter_env.tasks.criteria`):
a registered task's ``SUITES`` are ``--suite`` names here.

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
from quadcopter_env.registration import DEFAULT_TASK, TASKS, registered_suites, task_criterion
from quadcopter_env.tasks.criteria import (  # noqa: F401 (EVAL_SEED and the rest are this module's public names)
    EVAL_SEED,
    MAX_SUITE_EPISODES,
    VALIDATION_SEED,
    Criterion,
    Evaluation,
    Rollout,
    Suite,
    format_columns,
)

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
    *sorted({k for module in TASKS.values() for k in getattr(module, "CONTROLLER_KEYWORDS", ())}),
)
#: Env keywords the ``nominal`` suite leaves out of a run's config: it flies the nominal vehicle.
PERTURBATION_KEYWORDS: tuple[str, ...] = ("randomize", "disturbance", "observation_noise")


class SuiteMismatchError(ValueError):
    """A controller the suite cannot fly (its task, observation or airframe differs); ``--suite all`` skips it."""


def all_suites() -> dict[str, Suite]:
    """Every registered task's suites by name (:mod:`quadcopter_env.tasks.criteria`), the default task's first:
    the names ``--suite`` takes, including a task's registered by ``--import``."""
    by_task = registered_suites()
    ordered = [DEFAULT_TASK, *(task for task in by_task if task != DEFAULT_TASK)]
    return {suite.name: suite for task in ordered for suite in by_task.get(task, ())}


#: The suites of the shipped tasks at import (module docstring); :func:`all_suites` has later registrations too.
SUITES: dict[str, Suite] = all_suites()
SUITE_NAMES: tuple[str, ...] = tuple(SUITES)


def task_default_suites() -> dict[str, tuple[str, ...]]:
    """The suites a run of each task flies when ``--suite`` is not given (its task's ``DEFAULT_SUITES``)."""
    return {name: tuple(getattr(module, "DEFAULT_SUITES", ())) for name, module in TASKS.items()}


def default_suites(sources: Sequence[str]) -> list[str]:
    """The suites of a command without ``--suite``: the ``DEFAULT_SUITES`` of the first run folder's task."""
    from agents.policies import read_run_config

    runs = [s for s in sources if Path(s).is_dir() and (Path(s) / "config.yaml").is_file()]
    if not runs:
        return ["nominal"]
    task = str((read_run_config(runs[0]).get("env") or {}).get("task", DEFAULT_TASK))
    return list(task_default_suites().get(task) or ("nominal",))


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
    """The suite's line, from the keywords flown: the task's settings in words (:meth:`Suite.describe`) and the
    keywords ``--set`` changed."""
    description = suite.describe(env_kwargs)
    changed = suite_overrides(suite, overrides)
    if changed:
        description += f"; --set {' '.join(f'{k}={_value_text(v)}' for k, v in changed.items())}"
    return description


def suite_env_kwargs(
    suite: Suite, own: Mapping[str, Any], who: str = "the controller", adapts: bool = False
) -> dict[str, Any]:
    """The env keywords ``who`` flies in ``suite``, given its own (a run's ``config.yaml`` ``env``).

    Raises :class:`SuiteMismatchError` (one line) when the suite flies another task than the controller's own
    (its observation has other blocks) or fixes a controller keyword to another value than its own, unless the
    controller ``adapts`` (a baseline, built for the suite's env).
    """
    own = dict(own)
    own_task = str(own.get("task", DEFAULT_TASK))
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
        return str(load_config(path).get("env", {}).get("task", DEFAULT_TASK))
    except (ValueError, TypeError, FileNotFoundError):
        return None


def _shown_path(path: Path) -> str:
    """``path`` relative to the current folder when it lies below it (``configs/ppo_track_cf2x.yaml``)."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def criterion_for(env_kwargs: Mapping[str, Any]) -> Criterion:
    """The criterion of the task ``env_kwargs`` fly (its ``CRITERION``; the default task's if it declares none)."""
    return task_criterion(str(env_kwargs.get("task", DEFAULT_TASK)))


def criteria() -> dict[str, Criterion]:
    """The registered tasks' criteria by name (a :class:`Suite`'s ``criterion``)."""
    return {c.name: c for c in (task_criterion(task) for task in TASKS)}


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


def judge(run: Rollout, name: str = "", seed: int = EVAL_SEED, criterion: Criterion | None = None) -> Evaluation:
    """Apply ``criterion`` (default: the default task's) to every episode of ``run``."""
    return (criterion or task_criterion(DEFAULT_TASK)).judge(run, name, seed)


def evaluate_controller(
    controller: Controller,
    env_kwargs: Mapping[str, Any] | None = None,
    *,
    name: str = "",
    episodes: int = 100,
    seed: int = EVAL_SEED,
    criterion: Criterion | None = None,
) -> Evaluation:
    """Roll out ``episodes`` episodes under ``controller`` and judge them on ``criterion`` (default: the default
    task's)."""
    return judge(rollout(controller, env_kwargs, episodes, seed), name=name, seed=seed, criterion=criterion)


# ----------------------------------------------------------------------------------------------------
# Reporting


def format_table(results: Sequence[Evaluation], criterion: Criterion | None = None) -> str:
    """A plain-text table of evaluations on one criterion, one row each, and what its columns mean: the table of
    ``criterion``, by default of the registered criterion whose ``EVALUATION_TYPE`` the results are."""
    return (criterion or _criterion_of(results)).format_table(results)


def _criterion_of(results: Sequence[Evaluation]) -> Criterion:
    """The registered criterion whose ``judge`` gives the type of every one of ``results`` (else the default
    task's)."""
    kinds = {type(r) for r in results}
    return next(
        (c for c in criteria().values() if kinds == {c.EVALUATION_TYPE}),
        task_criterion(DEFAULT_TASK),
    )


def metrics_document(
    results: Sequence[Evaluation],
    env_kwargs: Mapping[str, Any],
    criterion: Criterion | None = None,
) -> dict[str, Any]:
    """The ``evaluation`` section of ``metrics.json``: criterion (default: the default task's; each names
    itself), env keywords, seeds, one entry per controller."""
    return {
        "criterion": dataclasses.asdict(criterion or task_criterion(DEFAULT_TASK)),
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
        axes[0, col].axhline(task_criterion(DEFAULT_TASK).max_error_m, color="k", lw=0.6, ls="--")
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
        + ", ".join(f"{task}: {' '.join(names)}" for task, names in task_default_suites().items() if names)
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
    judges = criteria()
    results: dict[str, list[Evaluation]] = {}
    rollouts, env_used = {}, {}
    for suite, name, controller, env_kwargs in plan:
        seed = suite.seed if args.seed is None else args.seed
        run = rollout(controller, env_kwargs, args.episodes, seed)
        results.setdefault(suite.name, []).append(judge(run, name=name, seed=seed, criterion=judges[suite.criterion]))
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
            criterion = judges[suite.criterion]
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
    known = all_suites()
    names = [name.strip() for item in items for name in item.split(",") if name.strip()]
    for name in names:
        if name != "all" and name not in known:
            try:
                check_source(name)
                hint = ": give the run folders and baselines before --suite"
            except (ValueError, FileNotFoundError):
                hint = ""
            raise ValueError(f"--suite must be one of {', '.join(known)} or all, got {name!r}{hint}")
    if not names:
        raise ValueError(f"--suite needs a name: {', '.join(known)} or all")
    strict = {name for name in names if name != "all"}
    chosen = set(known) if "all" in names else strict
    return [suite for name, suite in known.items() if name in chosen], strict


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


#: Names that lived in this module before the tasks owned their criteria and suites (each task module's now).
_TASK_NAMES = frozenset(
    {"HoverCriterion", "TrackingCriterion", "TrackingEvaluation", "ROBUST_SEED", "THROWN_SEED", "TRACK_SEED"}
    | {"TRACK_ROBUST_SEED", "REFERENCE_NAMES"}
)


def __getattr__(name: str) -> Any:
    """The criteria, evaluations and seeds a task module defines, found by name among the registered tasks."""
    if name in _TASK_NAMES:
        for module in TASKS.values():
            if hasattr(module, name):
                return getattr(module, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


if __name__ == "__main__":
    main()
