"""The agents' import paths before ``agents/`` split into ``train/``, ``evaluate/``, ``export/`` and ``sweep/``, kept
working, as :mod:`quadcopter_env._moved` keeps the package's.

``import agents.export_c`` (or any old path in :data:`MOVED`) gives the module at its new path, the same object,
with a :class:`DeprecationWarning` naming the new path; ``agents.common``, split by concern, finds each of its old
names where it lives now (:func:`moved_names`). The subpackages' ``__init__`` re-export their public names on
first use (:func:`lazy_names`), so that ``import agents.train`` loads no library until a name is used.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings
from collections.abc import Callable, Mapping
from typing import Any

#: Old module path -> the module's path now.
MOVED: dict[str, str] = {
    "agents.callbacks": "agents.train.callbacks",
    "agents.run_folder": "agents.train.run_folder",
    "agents.training_setup": "agents.train.setup",
    "agents.mixed_starts": "agents.train.mixed_starts",
    "agents.export_policy": "agents.export.policy",
    "agents.export_c": "agents.export.c_export",
    "agents.export_onnx": "agents.export.onnx_export",
    "agents.sweep_plan": "agents.sweep.plan",
    "agents.sweep_tables": "agents.sweep.tables",
    "agents.sweep_trial": "agents.sweep.trial",
    "agents.sweep_tune": "agents.sweep.tune",
}


def _warn(old: str, new: str) -> None:
    warnings.warn(f"{old} moved to {new}: import it from there", DeprecationWarning, stacklevel=3)


# quadcopter_env._moved has the same finder; importing it would load numpy and gymnasium before the commands
# set up their Ctrl-C handling (agents/signals.py), so ``import agents`` keeps its own.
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
    """Put the old paths' finder first on ``sys.meta_path`` (once): an old path is the new module even where a
    stale file of the old layout is still on the path."""
    if not any(isinstance(finder, _OldPaths) for finder in sys.meta_path):
        sys.meta_path.insert(0, _OldPaths())


def moved_names(old_module: str, homes: Mapping[str, str]) -> Callable[[str], Any]:
    """A module ``__getattr__`` for the old module ``old_module`` that finds each name of ``homes`` (name -> the
    module it lives in now) there, with a warning; any other name is an AttributeError as usual."""

    def __getattr__(name: str) -> Any:  # noqa: N807 (a module __getattr__, returned to be bound as one)
        if name not in homes:
            raise AttributeError(f"module {old_module!r} has no attribute {name!r}")
        _warn(f"{old_module}.{name}", f"{homes[name]}.{name}")
        return getattr(importlib.import_module(homes[name]), name)

    return __getattr__


def lazy_names(package: str, homes: Mapping[str, str]) -> Callable[[str], Any]:
    """A package ``__getattr__`` that imports each public name of ``homes`` (name -> its module) when first used,
    and keeps it in the package, without a warning: the package's own names."""

    def __getattr__(name: str) -> Any:  # noqa: N807 (a module __getattr__, returned to be bound as one)
        if name not in homes:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(homes[name]), name)
        setattr(sys.modules[package], name, value)
        return value

    return __getattr__
