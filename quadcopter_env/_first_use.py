"""First use: the compiled kernels are built once and cached; say so when that happens at run time.

Numba compiles a kernel on its first call and caches the machine code next to the sources, so only the first
use on a machine (or after the sources change) waits for it: half a minute for the default task and action, then
8-15 s for each other task x action (``python benchmarks/first_use.py`` measures them), longer on a busy
machine. So that this wait is not taken for a hang, the package listens to Numba's compile events
(``numba.core.event``, which fire only when a kernel is compiled, not when it is loaded from the cache) and
prints one line to stderr when one of its kernels starts to compile after a quiet spell. ``make setup``
compiles every kernel the README's commands reach ahead of time with ``python -m quadcopter_env.first_use``
(:mod:`quadcopter_env.first_use`), which prints how long each took on this machine.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

from numba.core import event

NOTICE = (
    "compiling Quadcopter-v0 kernels: once per install or update for each task and action used, later runs load them "
    "from Numba's cache"
)
#: One notice for a burst of compilations: none if the last of the package's kernels finished compiling this
#: recently (s).
QUIET_SECONDS = 5.0


class CompileNotice(event.Listener):
    """Prints :data:`NOTICE` when one of the package's kernels starts to compile, unless another one is
    compiling or finished less than :data:`QUIET_SECONDS` ago (kernels compiled as part of others count once)."""

    def __init__(self, package: str = "quadcopter_env", stream: Any = None) -> None:
        self.package, self.stream = package, stream
        self.depth, self.last_end = 0, -math.inf
        self.notices = 0  #: how many notices were printed

    def _ours(self, ev: event.Event) -> bool:
        dispatcher = (ev.data or {}).get("dispatcher")
        module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
        return module == self.package or module.startswith(self.package + ".")

    def on_start(self, ev: event.Event) -> None:
        if not self._ours(ev):
            return
        if self.depth == 0 and time.monotonic() - self.last_end > QUIET_SECONDS:
            print(NOTICE, file=self.stream or sys.stderr, flush=True)
            self.notices += 1
        self.depth += 1

    def on_end(self, ev: event.Event) -> None:
        if not self._ours(ev):
            return
        self.depth = max(0, self.depth - 1)
        self.last_end = time.monotonic()


_notice: CompileNotice | None = None


def install_compile_notice() -> CompileNotice:
    """Listen to Numba's compile events (once per process); returns the listener."""
    global _notice
    if _notice is None:
        _notice = CompileNotice()
        event.register("numba:compile", _notice)
    return _notice


# ----------------------------------------------------------------------------------------------------
# Compiling ahead of time


def _env() -> None:
    import gymnasium as gym
    import numpy as np

    env = gym.make("Quadcopter-v0")
    env.reset(seed=0)
    env.step(np.zeros(4, dtype=np.float32))
    env.close()


def _vector_env(num_envs: int, parallel: bool, steps: int = 1) -> None:
    import gymnasium as gym
    import numpy as np

    env = gym.make_vec("Quadcopter-v0", num_envs=num_envs, parallel=parallel)
    env.reset(seed=0)
    for _ in range(steps):
        env.step(np.zeros((num_envs, 4), dtype=np.float32))
    env.close()


def parallel_vehicles() -> int:
    """The fewest vehicles for which ``parallel=True`` steps on Numba's threads here (0: never, one thread)."""
    import numba

    from quadcopter_env.envs.vector_env import PARALLEL_MIN_VEHICLES_PER_THREAD, _prefer_sleeping_threads

    _prefer_sleeping_threads()
    threads = numba.get_num_threads()
    return PARALLEL_MIN_VEHICLES_PER_THREAD * threads if threads > 1 else 0


def _parallel_vector_env() -> None:
    from quadcopter_env.envs.vector_env import FasterKernel

    n = parallel_vehicles()
    if n:
        # The threaded kernel first runs on a trial step, after FasterKernel.RETRY_FIRST serial ones.
        _vector_env(n, parallel=True, steps=2 * FasterKernel.RETRY_FIRST)


def _dynamics() -> None:
    import numpy as np

    from quadcopter_env import PRESETS
    from quadcopter_env.physics import dynamics

    p = PRESETS["cf2x"]
    x = dynamics.make_state(p_N=(0, 0, 1), euler=(0.1, 0, 0))
    omega = np.full(4, p.omega_hover)
    dynamics.state_derivative(x, omega, p)
    dynamics.rk4_step(x, omega, p, dt=0.01, substeps=4)
    dynamics.rk4_motor_step(x, omega, omega, p, dt=0.01, substeps=4)


#: What ``make setup`` compiles, in this order: each kind's name and how to reach its kernels as a user does.
KINDS: dict[str, Callable[[], None]] = {
    "env": _env,
    "vector env": lambda: _vector_env(2, parallel=False),
    "parallel vector env": _parallel_vector_env,
    "dynamics": _dynamics,
}


def compile_kernels(kinds: Sequence[str] = tuple(KINDS)) -> dict[str, float]:
    """Compile (or load from the cache) every kernel of each kind of :data:`KINDS`; returns the seconds each took."""
    import quadcopter_env  # noqa: F401 (registers the ids)

    seconds = {}
    for kind in kinds:
        start = time.perf_counter()
        KINDS[kind]()
        seconds[kind] = time.perf_counter() - start
    return seconds
