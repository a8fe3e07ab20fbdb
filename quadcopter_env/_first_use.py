"""First use: the compiled kernels are built once and cached; say so when that happens at run time.

Numba compiles the step kernels on their first call and caches the machine code next to the sources, so only
the first use on a machine (or after the sources change) waits for it. The envs print one line to stderr
before that wait, so it is not taken for a hang. ``make setup`` compiles them ahead with
``python -m quadcopter_env.first_use`` (:mod:`quadcopter_env.first_use`).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any

#: Seconds the first use takes to compile each env's kernels (rounded up), measured on the 2-core development
#: machine, shared (load 5 to 8), with an empty cache: ``NUMBA_CACHE_DIR=<new folder> python -m
#: quadcopter_env.first_use`` printed 9.2 s for the single env, then 10.2 s for the serial vector env and
#: 28.6 s for the parallel one; the serial vector env alone, first, took 15.7 s.
COMPILE_SECONDS = {"env": 10, "vector env": 16, "parallel vector env": 30}

_announced: set[str] = set()


def kernels_of(kind: str) -> tuple[Any, ...]:
    """The compiled functions an env of ``kind`` (a key of :data:`COMPILE_SECONDS`) calls from Python."""
    from quadcopter_env import simulator

    common = (simulator.observe_kernel,)
    if kind == "env":
        return (simulator.single_step_kernel, simulator.single_reset_kernel)
    if kind == "vector env":
        return (simulator.vector_step_kernel, simulator.draw_start_kernel, *common)
    return (simulator.vector_step_kernel_parallel, simulator.draw_start_kernel, *common)


def announce_compilation(kind: str) -> None:
    """Print, once per process and kind, that the kernels will now compile, unless they are in the cache."""
    if kind in _announced:
        return
    _announced.add(kind)
    if all(_is_compiled_or_cached(kernel) for kernel in kernels_of(kind)):
        return
    print(
        f"compiling Quadcopter-v0 kernels, first use only, about {COMPILE_SECONDS[kind]} s",
        file=sys.stderr,
        flush=True,
    )


def _is_compiled_or_cached(dispatcher: Any) -> bool:
    """Whether calling ``dispatcher`` will not compile: compiled in this process, or in Numba's cache.

    Numba has no public query for its cache; its index file lists the cached signatures and is empty when the
    source changed. Should that private interface change, this says "cached", so nothing misleading is printed.
    """
    if dispatcher.signatures:
        return True
    try:
        cache = dispatcher._cache
        # Index keys are (signature, machine, (bytecode hash, closure hash)); kernels made by one factory
        # share an index file and differ in the closure hash.
        _, machine, code = cache._index_key(None, dispatcher.targetctx.codegen())
        return any(key[1] == machine and key[2] == code for key in cache._cache_file._load_index())
    except Exception:  # a different Numba: stay silent rather than announce a compilation that may not come
        return True


def compile_kernels(kinds: Sequence[str] = tuple(COMPILE_SECONDS)) -> dict[str, float]:
    """Compile (or load from the cache) every kernel of each env kind; returns the seconds each took."""
    import gymnasium as gym
    import numpy as np

    import quadcopter_env  # noqa: F401 (registers the ids)

    seconds = {}
    for kind in kinds:
        start = time.perf_counter()
        if kind == "env":
            env = gym.make("Quadcopter-v0")
            env.reset(seed=0)
            env.step(np.zeros(4, dtype=np.float32))
        else:
            env = gym.make_vec("Quadcopter-v0", num_envs=2, parallel=kind == "parallel vector env")
            env.reset(seed=0)
            env.step(np.zeros((2, 4), dtype=np.float32))
        env.close()
        seconds[kind] = time.perf_counter() - start
    return seconds
