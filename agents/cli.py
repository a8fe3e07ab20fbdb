"""The argument parser of every ``python -m agents.X`` command: an error is one line on stderr, exit status 2.

argparse prints the usage (5-8 lines) before its one line that matters; :class:`OneLineParser` prints only
that line. Two ways to fail, both ``"<prog>: error: <message>"``:

=====================  ==========================================================================================
method                 for
=====================  ==========================================================================================
``error(message)``     argparse's own errors (an unknown option, a missing or malformed value): the message names
                       the option, and ``(see --help)`` is the fix
``fail(message)``      the command's own checks, whose message already names the thing and the fix
=====================  ==========================================================================================

Importing task modules (``--import MODULE``) also lives here: every command that builds an env of a task
registered from Python (docs/extending.md) imports its module the same way.
"""

from __future__ import annotations

import argparse
import importlib
import types
from collections.abc import Iterable
from typing import NoReturn

#: The exit status of a usage error (argparse's).
USAGE_ERROR = 2
#: Modules :func:`import_task_modules` has accepted (each registered a task, or is one).
_ACCEPTED: set[str] = set()


class OneLineParser(argparse.ArgumentParser):
    """An ``argparse.ArgumentParser`` whose errors are one line (module docstring)."""

    def error(self, message: str) -> NoReturn:
        self.fail(f"{message} (see --help)")

    def fail(self, message: str) -> NoReturn:
        """Exit with status 2 after ``"<prog>: error: <message>"`` on stderr, one line."""
        line = " ".join(str(message).split())  # a message is one line, however it was built
        self.exit(USAGE_ERROR, f"{self.prog}: error: {line}\n")

    def add_import_option(self, help_text: str) -> None:
        """``--import MODULE`` (repeatable, into ``args.imports``): a module that registers a task, or is one."""
        self.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE", help=help_text)


def import_task_modules(names: Iterable[str], where: str = "--import") -> list[types.ModuleType]:
    """Import each module of ``names``, so the tasks it registers are ``task=<name>``.

    A module that does not register itself but has the task interface (docs/extending.md) is registered
    under its ``NAME``. ``ValueError`` (one line) for a name that is not a string, a module that cannot be
    imported, or one that neither registers a task nor is one.
    """
    from quadcopter_env.registration import _TASK_INTERFACE, TASKS, register_task

    modules = []
    for name in names:
        if not isinstance(name, str) or not name:
            raise ValueError(f"{where} takes module names (such as my_tasks.hover_yaw), got {name!r}")
        before = dict(TASKS)
        try:
            module = importlib.import_module(name)
        except ImportError as err:
            raise ValueError(
                f"{where} {name}: cannot import it ({err}): put its folder on PYTHONPATH (or give its dotted name "
                "from the current folder)"
            ) from None
        defines = all(hasattr(module, attr) for attr in _TASK_INTERFACE)
        if defines and not any(task is module for task in TASKS.values()):
            register_task(str(module.NAME), module)  # a task module that leaves its registration to the caller
        elif not defines and before == TASKS and name not in _ACCEPTED:
            raise ValueError(
                f"{where} {name}: the module registers no task and is none (it lacks the task interface of "
                "docs/extending.md): give a module that calls register_task or defines a task"
            )
        _ACCEPTED.add(name)  # imported again, it registers nothing new, and need not
        modules.append(module)
    return modules


def unknown_task_hint(env_kwargs: object) -> str:
    """The fix to add to the env's "task must be one of ..." error when ``env_kwargs`` name a task that is not
    registered: name its module (``""`` when the task is registered, or none is named)."""
    from quadcopter_env.registration import DEFAULT_TASK, TASKS

    task = env_kwargs.get("task", DEFAULT_TASK) if isinstance(env_kwargs, dict) else DEFAULT_TASK
    if not isinstance(task, str) or task in TASKS:
        return ""
    return (
        f": a task registered from Python needs its module imported, --import MODULE (a module that calls "
        f"register_task({task!r}, ...) or defines the task; docs/extending.md)"
    )
