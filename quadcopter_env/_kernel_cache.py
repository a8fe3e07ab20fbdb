"""Keep Numba's on-disk kernel cache in step with the package's sources.

Numba keys a cached kernel on the source file of the function it compiled, but the step kernels inline
functions from other modules (``tasks.reward_s``, ``dynamics.rk4_s``, ...). After an edit or an update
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


def sources_digest(package_dir: Path = PACKAGE_DIR) -> str:
    """SHA-256 over the names and bytes of every ``.py`` file of the package."""
    digest = hashlib.sha256()
    for path in sorted(package_dir.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def cache_dirs(package_dir: Path = PACKAGE_DIR) -> list[Path]:
    """Where Numba keeps this package's kernels: ``__pycache__`` beside the sources, or below NUMBA_CACHE_DIR."""
    dirs = [package_dir / "__pycache__"]
    user_dir = os.environ.get("NUMBA_CACHE_DIR")
    if user_dir:  # Numba's user-provided locator mirrors the source folder's absolute path below it
        dirs.append(Path(user_dir) / str(package_dir).lstrip(os.sep))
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
            folder.mkdir(parents=True, exist_ok=True)  # a fresh checkout: stamp it before Numba caches anything
            for path in folder.iterdir():
                if path.suffix in CACHE_SUFFIXES:
                    path.unlink(missing_ok=True)
                    removed = True
            stamp.write_text(digest)
        except OSError:
            continue
    return removed
