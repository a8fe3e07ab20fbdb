"""Every registration of the package, in one place: the env ids (run on ``import quadcopter_env``), the
tasks the ``task`` keyword names and the actuators the ``action`` keyword names."""

from __future__ import annotations

import types
from typing import Any

import gymnasium as gym

ENV_IDS: tuple[str, ...] = ("Quadcopter-v0",)
#: The task an env flies without ``task=`` (and whose criterion judges a task that declares none).
DEFAULT_TASK = "hover"

#: The tasks by the name the env's ``task`` keyword takes: modules with the compiled task interface
#: (:mod:`quadcopter_env.tasks.hover`; docs/extending.md).
TASKS: dict[str, types.ModuleType] = {}


#: Each registered task's settings class -> its module: how an env's settings find their task's component.
TASK_OF_SETTINGS: dict[type, types.ModuleType] = {}


def register_task(name: str, module: types.ModuleType) -> None:
    """Make the task ``module`` (its ``SETTINGS``, ``WEIGHTS`` and compiled interface) ``task=name``.

    ``SETTINGS`` must be a class of the module's own (a subclass of another task's settings is fine): the
    settings an env holds name their task by their class, so two tasks cannot share one.
    """
    _check_interface("task", _TASK_INTERFACE, module)
    settings = module.SETTINGS
    if isinstance(settings, type) and settings.__module__ != module.__name__:
        raise ValueError(
            f"task module {module.__name__}: SETTINGS is {settings.__module__}.{settings.__qualname__}, another "
            "module's class; define the task's own settings class in its module (a subclass is enough; "
            "docs/extending.md)"
        )
    not_callable = [hook for hook in _TASK_OPTIONAL if hasattr(module, hook) and not callable(getattr(module, hook))]
    if not_callable:
        raise ValueError(
            f"task module {module.__name__}: {', '.join(not_callable)} must be a function (docs/extending.md)"
        )
    _check_evaluation(name, module)
    TASKS[name] = module
    TASK_OF_SETTINGS[settings] = module


def _check_evaluation(name: str, module: types.ModuleType) -> None:
    """Refuse in one line a task's evaluation hooks (:mod:`quadcopter_env.tasks.criteria`) of the wrong kind, a
    suite named as another task's, or one whose seed range overlaps another suite's."""
    from quadcopter_env.tasks.criteria import MAX_SUITE_EPISODES, Criterion, Suite

    where = f"task module {module.__name__}"
    criterion = getattr(module, "CRITERION", None)
    if criterion is not None and not isinstance(criterion, Criterion):
        raise ValueError(f"{where}: CRITERION must be a quadcopter_env.tasks.criteria.Criterion (docs/extending.md)")
    own = tuple(getattr(module, "SUITES", ()))
    if not all(isinstance(suite, Suite) for suite in own):
        raise ValueError(f"{where}: SUITES must be a tuple of quadcopter_env.tasks.criteria.Suite")
    for suite in own:
        if suite.task != name:
            raise ValueError(f"{where}: suite {suite.name!r} flies task={suite.task!r}; give it task={name!r}")
        for other_task, other in registered_suites().items():
            if other_task == name:
                continue
            for taken in other:
                if taken.name == suite.name:
                    raise ValueError(f"{where}: suite name {suite.name!r} is task {other_task!r}'s; rename it")
                if abs(taken.seed - suite.seed) < MAX_SUITE_EPISODES:
                    raise ValueError(
                        f"{where}: suite {suite.name!r} seeds from {suite.seed}, within {MAX_SUITE_EPISODES} of "
                        f"{other_task!r}'s suite {taken.name!r} ({taken.seed}): give it a seed range of its own"
                    )
    names = {suite.name for suite in own}
    unknown = [s for s in getattr(module, "DEFAULT_SUITES", ()) if s not in names]
    if unknown:
        raise ValueError(f"{where}: DEFAULT_SUITES names {', '.join(unknown)}, not among its SUITES")


def registered_suites() -> dict[str, tuple]:
    """Every registered task's ``SUITES``, by task name (:mod:`quadcopter_env.tasks.criteria`)."""
    return {name: tuple(getattr(module, "SUITES", ())) for name, module in TASKS.items()}


def task_criterion(task: str) -> Any:
    """The criterion of the registered task ``task`` (the default task's for a task that declares none)."""
    module = TASKS.get(task)
    criterion = getattr(module, "CRITERION", None) if module is not None else None
    return criterion if criterion is not None else TASKS[DEFAULT_TASK].CRITERION


def task_component(task_settings: object) -> types.ModuleType:
    """The registered task module whose ``SETTINGS`` class ``task_settings`` is an instance of."""
    module = TASK_OF_SETTINGS.get(type(task_settings))
    if module is None:
        raise TypeError(
            f"{type(task_settings).__name__} is no registered task's settings (register_task; docs/extending.md)"
        )
    return module


def task_scene(task_settings: object) -> Any:
    """What the render and the replay draw for ``task_settings`` (a :class:`quadcopter_env.tasks.scene.Scene`):
    its task's ``scene(settings)``, or the default task's for a task without one."""
    module = task_component(task_settings)
    scene = getattr(module, "scene", None) or TASKS[DEFAULT_TASK].scene
    try:
        return scene(task_settings)
    except AttributeError as err:
        raise TypeError(
            f"task {module.NAME!r} has no scene(settings) and the default task's needs {err.name!r}: define "
            "scene in its module (docs/extending.md)"
        ) from None


_TASK_INTERFACE = (
    "NAME", "SETTINGS", "WEIGHTS", "REWARD_TERMS", "NUM_TERMS", "TERMINATION_REASONS", "ROW_SIZE", "STATE_SIZE",
    "OBSERVATION", "OBSERVATION_SIZE", "row", "initial_s", "reference_s", "observation_s", "terminal_s",
    "reward_terms_s",
)  # fmt: skip


#: The optional hooks of a task: ``reference_path(settings, task_state, times_s) -> (T, 9)``, the reference
#: position (m), velocity (m/s) and acceleration (m/s^2), frame N, at episode times ``times_s`` from the task
#: state at the reset, for a task whose reference moves with episode time (the replay draws it;
#: :func:`quadcopter_env.viz.trajectory.has_moving_reference`); ``describe(settings) -> str``, the settings in
#: words for a suite's line; ``observation_layout(settings) -> Layout``, the task's observation block for
#: settings whose block grows with an option (else ``OBSERVATION``; ``observation_s`` writes that many
#: entries, the kernels read the size from the options row). The evaluation's names (``CRITERION``,
#: ``SUITES``, ``DEFAULT_SUITES``, ``BASELINES``) are checked by :func:`_check_evaluation`;
#: ``lookahead_path(settings, task_state, times_s) -> (T, K, 3)``, points ahead on the reference the policy
#: observes (m, N), which the replay draws. ``CONTROLLER_KEYWORDS``, a tuple of the task's keywords that belong
#: to the controller (what it observes), is kept from a run's config in every evaluation suite.
#: ``scene(settings) -> Scene``: what the render and the replay draw (:func:`task_scene`).
_TASK_OPTIONAL = ("reference_path", "describe", "observation_layout", "lookahead_path", "scene")


#: The actuators by the name the env's ``action`` keyword takes (``EnvSettings.actuator``): modules with the
#: compiled actuator interface (:mod:`quadcopter_env.actuators.motor_speeds`; docs/extending.md).
ACTUATORS: dict[str, types.ModuleType] = {}


def register_actuator(name: str, module: types.ModuleType) -> None:
    """Make the actuator ``module`` (its layouts and compiled interface) ``EnvSettings(actuator=name)``."""
    not_callable = [
        hook for hook in _ACTUATOR_OPTIONAL if hasattr(module, hook) and not callable(getattr(module, hook))
    ]
    if not_callable:
        raise ValueError(
            f"actuator module {module.__name__}: {', '.join(not_callable)} must be a function (docs/extending.md)"
        )
    _check_interface("actuator", _ACTUATOR_INTERFACE, module)
    if hasattr(module, "COMMAND"):
        from quadcopter_env.actuators.command import check_command_table

        check_command_table(module.__name__, module.COMMAND, module.ACTION_SIZE)
        if module.COMMAND.actuator != name:
            raise ValueError(
                f"actuator module {module.__name__}: COMMAND is for actuator={module.COMMAND.actuator!r}; give it "
                f"actuator={name!r}"
            )
    ACTUATORS[name] = module


def command_table(name: str) -> Any:
    """The registered actuator ``name``'s command table (its ``COMMAND``), None if it declares none."""
    return getattr(ACTUATORS[name], "COMMAND", None)


def _check_interface(kind: str, interface: tuple[str, ...], module: types.ModuleType) -> None:
    """Refuse ``module`` in one line, naming what it lacks, unless it has every name of ``interface``."""
    missing = [attr for attr in interface if not hasattr(module, attr)]
    if missing:
        raise ValueError(f"{kind} module {module.__name__} lacks {', '.join(missing)} (see docs/extending.md)")


#: The optional hooks of an actuator: ``row(params, realism) -> (ROW_SIZE,)``, its env-wide row of the nominal model
#: and the realism settings (``ValueError`` for what it cannot fly); without it the row is zeros. Its optional
#: ``COMMAND`` (a :class:`~quadcopter_env.actuators.command.CommandTable` of ``ACTION_SIZE`` entries, checked at
#: :func:`register_actuator`) is what the exports compute from the action; ``agents.export`` refuses an actuator
#: without one.
_ACTUATOR_OPTIONAL = ("row",)

_ACTUATOR_INTERFACE = (
    "NAME", "ACTION_SIZE", "ROW", "ROW_SIZE", "STATE", "STATE_SIZE", "LOOP_HZ", "check_model", "command_s",
    "substep_s", "begin_s", "hover_action_s",
)  # fmt: skip


def register_envs() -> None:
    """Register ``Quadcopter-v0`` with both entry points; calling it again changes nothing."""
    if "Quadcopter-v0" in gym.registry:
        return
    gym.register(
        id="Quadcopter-v0",
        entry_point="quadcopter_env.envs.env:QuadcopterEnv",
        vector_entry_point="quadcopter_env.envs.vector_env:QuadcopterVectorEnv",
        # The env truncates itself after episode_seconds, so it needs no TimeLimit wrapper.
        max_episode_steps=None,
    )
