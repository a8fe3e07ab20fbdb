"""Keep Numba's on-disk kernel cache in step with the package's sources.

Numba keys a cached kernel on the source file of the function it compiled, but a kernel carries the machine code
of the functions it calls from other modules (``tasks.reward_s``, ``dynamics.rk4_s``, ...). After an edit or an update
that changes only such a module, Numba would load the old machine code and run the old physics or reward
without a word. So the package records a hash of all its sources beside the cache and, when the sources
differ from it, removes the package's cached kernels before any is loaded; they compile afresh on first use.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
STAMP_NAME = "quadcopter_env-kernels.sha256"
CACHE_SUFFIXES = (".nbi", ".nbc")


def source_folders(package_dir: Path = PACKAGE_DIR) -> list[Path]:
    """The package's folder and each of its subpackages' (every folder below it that holds ``.py`` files)."""
    folders = {path.parent for path in package_dir.rglob("*.py") if "__pycache__" not in path.parts}
    return sorted(folders | {package_dir})


def sources_digest(package_dir: Path = PACKAGE_DIR) -> str:
    """SHA-256 over the paths (relative to the package) and bytes of every ``.py`` file of the package and its
    subpackages."""
    digest = hashlib.sha256()
    for folder in source_folders(package_dir):
        for path in sorted(folder.glob("*.py")):
            digest.update(path.relative_to(package_dir).as_posix().encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


def cache_dirs(package_dir: Path = PACKAGE_DIR) -> list[Path]:
    """Where Numba may keep this package's kernels: ``__pycache__`` beside the sources of each folder, and
    each folder's place under NUMBA_CACHE_DIR and under Numba's user-wide cache (used where ``__pycache__``
    cannot be written); Numba names the latter two after the source folder, as here."""
    folders = source_folders(package_dir)
    dirs = [folder / "__pycache__" for folder in folders]
    try:
        from numba.core.caching import _CacheLocator
        from numba.misc.appdirs import AppDirs

        roots = [os.environ.get("NUMBA_CACHE_DIR", ""), AppDirs(appname="numba", appauthor=False).user_cache_dir]
        for folder in folders:
            subpath = _CacheLocator.get_suitable_cache_subpath(str(folder / "__init__.py"))
            dirs += [Path(root) / subpath for root in roots if root]
    except (ImportError, AttributeError):  # another Numba: the in-tree cache, where it caches by default
        pass
    return dirs


def drop_stale_kernels(package_dir: Path = PACKAGE_DIR) -> bool:
    """Remove the cached kernels of ``package_dir`` if its sources changed since they were cached.

    Returns whether anything was removed. A folder that cannot be written is left alone (Numba then falls
    back to a cache of its own elsewhere, keyed the same way).
    """
    digest = sources_digest(package_dir)
    removed = False
    for folder in cache_dirs(package_dir):
        stamp = folder / STAMP_NAME
        try:
            if stamp.read_text() == digest:
                continue
        except OSError:
            pass
        try:
            # A new folder is stamped before Numba caches anything in it, so its first kernels are kept.
            folder.mkdir(parents=True, exist_ok=True)
            for path in folder.iterdir():
                if path.suffix in CACHE_SUFFIXES:
                    path.unlink(missing_ok=True)
                    removed = True
            stamp.write_text(digest)
        except OSError:
            continue
    return removed
