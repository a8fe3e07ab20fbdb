"""The evaluation suites as ``agents.evaluate`` flies them: which suites a command flies, each suite's env keywords
for a controller (its own keywords kept, a mismatch refused in one line), overridden suites' names, the criteria."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from quadcopter_env.registration import DEFAULT_TASK, TASKS, registered_suites, task_criterion
from quadcopter_env.tasks.criteria import (
    Criterion,
    Suite,
)

#: The env's own keywords that belong to the controller (how it observes and how often it acts); with every
#: registered task's, :func:`controller_keywords`.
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


def controller_keywords() -> tuple[str, ...]:
    """Env keywords that belong to the controller: a suite takes them from the run's ``config.yaml``, and a suite
    that fixes one of them refuses a controller that differs. :data:`CONTROLLER_KEYWORDS`, then each registered
    task's ``CONTROLLER_KEYWORDS`` (read now, so a task registered later counts too)."""
    tasks = {k for module in TASKS.values() for k in getattr(module, "CONTROLLER_KEYWORDS", ())}
    return (*CONTROLLER_KEYWORDS, *sorted(tasks - set(CONTROLLER_KEYWORDS)))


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


#: The suites of the shipped tasks at import (``--list-suites`` prints them); :func:`all_suites` has later
#: registrations too.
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
    controller = controller_keywords()
    for key, value in suite.env.items():
        if not adapts and key in controller and own.get(key, defaults.get(key)) != value:
            raise SuiteMismatchError(
                f"{who} was made for {key}={own.get(key, defaults.get(key))!r}, but the {suite.name} suite flies "
                f"{key}={value!r}: train with --set env.{key}={value} (or leave the {suite.name} suite out)"
            )
    kwargs = {k: v for k, v in own.items() if k in controller}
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
    from agents.config import CONFIG_DIR, load_config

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
    from agents.config import load_config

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
