"""Numba's kernel cache follows every source of the package, not only the file of each kernel."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from quadcopter_env import _kernel_cache
from quadcopter_env._kernel_cache import PACKAGE_DIR, STAMP_NAME, drop_stale_kernels, sources_digest


def copy_package(tmp_path: Path) -> Path:
    package = tmp_path / "pkg"
    shutil.copytree(PACKAGE_DIR, package, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return package


def test_cached_kernels_survive_while_the_sources_stay_the_same(tmp_path, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "user-cache"))  # Numba's user-wide cache, here
    package = copy_package(tmp_path)
    assert not drop_stale_kernels(package)  # a fresh checkout: nothing to remove, the stamp is written
    cache = package / "__pycache__"
    assert (cache / STAMP_NAME).read_text() == sources_digest(package)
    kernel = package / "engine" / "__pycache__" / "simulator.step_kernel-1.py311.nbi"
    kernel.write_bytes(b"index")
    assert not drop_stale_kernels(package)
    assert kernel.exists()


def test_an_edit_of_any_module_drops_every_cached_kernel(tmp_path, monkeypatch):
    user_cache = tmp_path / "numba-cache"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(user_cache))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "user-cache"))  # Numba's user-wide cache, here
    package = copy_package(tmp_path)
    drop_stale_kernels(package)
    engine = package / "engine"
    dirs = _kernel_cache.cache_dirs(package)
    # The folder Numba's own locator picks for a kernel of the engine subpackage under NUMBA_CACHE_DIR.
    from numba.core.caching import _CacheLocator

    under_numba = user_cache / _CacheLocator.get_suitable_cache_subpath(str(engine / "simulator.py"))
    folders = [engine / "__pycache__", under_numba]
    assert all(folder in dirs for folder in folders)
    assert under_numba.is_dir()  # made and stamped before Numba caches anything in it
    kept = folders[0] / "simulator.cpython-311.pyc"  # not a kernel: stays
    kept.write_bytes(b"bytecode")
    kernels = [folder / f"simulator.step_kernel-1.py311.{ext}" for folder in folders for ext in ("nbi", "nbc")]
    for path in kernels:
        path.write_bytes(b"machine code")
    tasks = package / "tasks" / "hover.py"  # the kernels inline its reward; another folder, simulator.py unchanged
    tasks.write_text(tasks.read_text() + "\n# edited\n")
    assert drop_stale_kernels(package)
    assert not any(path.exists() for path in kernels) and kept.exists()
    assert all((folder / STAMP_NAME).read_text() == sources_digest(package) for folder in folders)
    assert (package / "tasks" / "__pycache__" / STAMP_NAME).read_text() == sources_digest(package)


def test_importing_the_package_stamps_its_cache():
    code = "import quadcopter_env, quadcopter_env._kernel_cache as c; print(c.sources_digest())"
    digest = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout.strip()
    assert (PACKAGE_DIR / "__pycache__" / STAMP_NAME).read_text() == digest
