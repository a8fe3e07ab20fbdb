"""The agents' subpackages: every old module path and name still imports, with a warning naming its new path;
the subpackages' names are found on first use, and importing a command's package loads no library."""

from __future__ import annotations

import importlib
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from agents import _moved

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("agents.train", "agents.evaluate", "agents.export", "agents.sweep")


@pytest.mark.parametrize("old", sorted(_moved.MOVED))
def test_an_old_module_path_is_the_new_module_with_a_warning_naming_it(old):
    new = _moved.MOVED[old]
    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=f"^{old} moved to {new}: import it from there$"):
        module = importlib.import_module(old)
    assert module is importlib.import_module(new)
    assert not Path(ROOT, *old.split(".")).with_suffix(".py").exists()  # the old file is gone: nothing to drift


def test_the_names_of_agents_common_are_found_where_they_live_now():
    import agents.common
    from agents.config import load_config
    from agents.files import atomic_write_text
    from agents.hover_policy import hover_policy_class

    with pytest.warns(DeprecationWarning, match="agents.common.load_config moved to agents.config.load_config"):
        assert agents.common.load_config is load_config
    with pytest.warns(DeprecationWarning, match=r"moved to agents\.files\.atomic_write_text"):
        assert agents.common.atomic_write_text is atomic_write_text
    with pytest.warns(DeprecationWarning, match="agents.common.HoverPolicy moved to agents.hover_policy.HoverPolicy"):
        assert agents.common.HoverPolicy is hover_policy_class()  # the name models saved before refer to
    with pytest.raises(AttributeError, match=r"module 'agents\.common' has no attribute 'no_such_name'"):
        agents.common.no_such_name  # noqa: B018


@pytest.mark.parametrize("package", PACKAGES)
def test_every_name_a_subpackage_offers_is_found_without_a_warning(package):
    module = importlib.import_module(package)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in module.__all__:
            assert getattr(module, name) is getattr(importlib.import_module(module._HOMES[name]), name)
    with pytest.raises(AttributeError, match=f"module '{package}' has no attribute 'no_such_name'"):
        module.no_such_name  # noqa: B018


def test_importing_the_commands_packages_loads_neither_torch_nor_sb3():
    code = (
        "import sys, agents.train, agents.evaluate, agents.export, agents.sweep; "
        "print(sorted({'torch', 'stable_baselines3'} & set(sys.modules)))"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"
