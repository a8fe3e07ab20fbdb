"""The package's import paths before its modules moved into subpackages, kept working.

``import quadcopter_env.env`` (or any old path in :data:`MOVED`) gives the module at its new path, the same
object, with a :class:`DeprecationWarning` that names the new path. Names that lived in ``quadcopter_env.tasks``
and ``quadcopter_env.actuators`` (then modules, now packages) are found the same way through
:func:`forward_names`.

The README's "Package layout" table says what each subpackage holds.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings
from collections.abc import Callable
from typing import Any

#: Old module path -> the module's path now.
MOVED: dict[str, str] = {
    f"quadcopter_env.{old}": f"quadcopter_env.{new}"
    for old, new in {
        "dynamics": "physics.dynamics",
        "params": "physics.params",
        "rotations": "physics.rotations",
        "_batch": "physics._batch",
        "sensing": "sim.sensing",
        "sensors": "sim.sensors",
        "realism": "sim.realism",
        "draws": "sim.draws",
        "episode": "sim.episode",
        "actuator_ctbr": "actuators.ctbr",
        "actuator_pwm": "actuators.pwm",
        "crazyflie_firmware": "actuators.crazyflie_firmware",
        "track": "tasks.track",
        "core": "engine.core",
        "simulator": "engine.simulator",
        "settings": "engine.settings",
        "env": "envs.env",
        "vector_env": "envs.vector_env",
        "sb3": "envs.sb3",
        "controllers": "control.lqr",
        "geometric": "control.geometric",
        "render": "viz.render",
        "replay": "viz.replay",
        "record_replay": "viz.record_replay",
        "trajectory": "viz.trajectory",
    }.items()
}


def _warn(old: str, new: str) -> None:
    warnings.warn(f"{old} moved to {new}: import it from there", DeprecationWarning, stacklevel=3)


class _OldPaths(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds each old path of :data:`MOVED` and loads it as the module at its new path."""

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> importlib.machinery.ModuleSpec | None:
        if fullname not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(fullname, self)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> None:
        return None  # a placeholder; exec_module puts the real module in its place

    def exec_module(self, module: Any) -> None:
        new = MOVED[module.__name__]
        _warn(module.__name__, new)
        # The import system returns whatever sys.modules holds under the old name once this returns.
        sys.modules[module.__name__] = importlib.import_module(new)


def install() -> None:
    """Put the old paths' finder on ``sys.meta_path`` (once)."""
    if not any(isinstance(finder, _OldPaths) for finder in sys.meta_path):
        sys.meta_path.append(_OldPaths())


def forward_names(package: str, old_module: str, new_module: str) -> Callable[[str], Any]:
    """A module ``__getattr__`` for ``package`` (once the module ``old_module``) that finds a name of
    ``new_module``, where it lives now, with a warning; any other name is an AttributeError as usual."""

    def __getattr__(name: str) -> Any:  # noqa: N807 (a module __getattr__, returned to be bound as one)
        if name.startswith("__"):
            raise AttributeError(name)
        module = importlib.import_module(new_module)
        if not hasattr(module, name):
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        _warn(f"{old_module}.{name}", f"{new_module}.{name}")
        return getattr(module, name)

    return __getattr__
