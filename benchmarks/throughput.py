"""Throughput of Quadcopter-v0, each figure also as a ratio to the C limit at the same N, measured in one run.

Prints a Markdown table (``--json PATH`` also writes every figure as JSON), medians over repeated runs:

- ``c_limit``: ``benchmarks/c_limit.c`` (the same model and classical RK4 in plain C, one thread, held motor
  speeds, no observation, reward, checks or resets), built here with the system C compiler into
  ``benchmarks/_build/`` and called through ctypes; N vehicles, the env's substep count (and 1). It is built
  without floating-point contraction (``-ffp-contract=off``), so that it computes the env's arithmetic: the
  same states as ``dynamics.rk4_step`` to rounding (tests/test_c_limit.py; bit for bit where GCC's vectorizer
  fuses nothing, as for the Intel machines here, not for AMD's ``znver1``). GCC's default fuses multiplies
  and adds into FMA instructions where the CPU has them: other numbers, which depend on the machine, and
  which the env cannot compute without changing its trajectories (``--c-flags '-O3 -march=native'`` builds
  that variant, about 8% faster);
- ``single_env``: ``gym.make("Quadcopter-v0")`` with its default wrappers, steps/s, beside a trivial Gymnasium
  env through ``gym.make`` (a float32 Box observation, an info dict, same wrappers): the wrapper ceiling;
- ``vector_env``: ``gym.make_vec("Quadcopter-v0", num_envs=N)``, serial, ``step`` (infos included) and
  ``step_arrays`` (the SB3 adapter's path), agent-steps/s;
- ``substeps_1``: the same with one RK4 step per 10 ms control period (what Learning-to-Fly's simulator
  integrates), against the C limit at one substep;
- ``rk4_step``: the public batched ``dynamics.rk4_step`` (one control period), agent-steps/s;
- ``threads``: serial against ``parallel=True`` (as shipped: threads only for batches that pay for them) and
  the threaded kernel itself, at N = 128, 1024, 4096, on the machine as it is and beside a CPU hog
  (``python -c 'while 1: pass'``, started and ended here);
- ``sb3_ppo``: SB3 PPO's whole loop (rollouts and updates) through the adapter, env-steps/s;
- ``realism_options``: the serial vector env at N = 1, 128, 4096 with every realism option off and on
  (:data:`REALISM_ALL_ON`), and their ratio.

Every env figure does all the work the env promises: substeps, observation, reward terms, termination checks,
autoreset (same-step, as SB3 uses) and infos. Actions are uniform random in [-1, 1] (drawn before timing), so
episodes end often, as early in training. Absolute times drift on a shared machine; the ratios drift less,
since every section measures the C limit interleaved with its own figures.

    python benchmarks/throughput.py            # about 4 min on a busy 2-core machine
    python benchmarks/throughput.py --quick    # about 1 min
    python benchmarks/throughput.py --quick --cpu-time   # on a busy machine: process CPU time, not wall time

With ``--cpu-time`` every figure but the threads section is timed in this process's CPU time: on a machine
whose cores other processes share, wall-clock figures swing with their load (the C limit itself by 40%),
CPU-time ones do not; they show what the code costs on a core of its own.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import quadcopter_env  # noqa: F401 (registers the ids)
from quadcopter_env.envs.env import DEFAULT_SUBSTEPS
from quadcopter_env.envs.vector_env import FasterKernel
from quadcopter_env.physics import dynamics
from quadcopter_env.physics.params import PRESETS

ROOT = Path(__file__).resolve().parents[1]
C_SOURCE = ROOT / "benchmarks" / "c_limit.c"
BUILD_DIR = ROOT / "benchmarks" / "_build"
#: The C limit's compiler flags, the first set that builds: no contraction of ``a * b + c`` into FMA, so that
#: it rounds (nearly) as the env does (``-march=native`` where the compiler takes it).
C_FLAG_SETS = [["-O3", "-march=native", "-ffp-contract=off"], ["-O3", "-ffp-contract=off"]]
PPO_CONFIG = ROOT / "configs" / "ppo_hover.yaml"
SIZES = (1, 16, 128, 1024, 4096)
THREAD_SIZES = (128, 1024, 4096)
DT = 0.01  # s, the env's default 100 Hz control period
ACTION_BATCHES = 64  # distinct pre-drawn action batches, cycled
SAME_STEP = "SameStep"  # gymnasium.vector.AutoresetMode.SAME_STEP: what SB3 steps with
# One RK4 step per 10 ms, as Learning-to-Fly integrates: beyond the accuracy study's bound, so opted into.
COARSE_RK4 = {"substeps": 1, "allow_coarse_rk4": True}


def main() -> None:
    args = parse_args()
    run = Run(seconds=0.1 if args.quick else 0.3, repeats=args.repeats or (3 if args.quick else 5))
    c = CLimit.build(flag_sets=[shlex.split(args.c_flags)] if args.c_flags is not None else C_FLAG_SETS)
    sections: dict[str, Callable[[], Any]] = {
        "single_env": lambda: single_env_figures(run, c),
        "vector_env": lambda: vector_env_figures(run, c, DEFAULT_SUBSTEPS),
        "substeps_1": lambda: substeps_1_figures(run, c),
        "rk4_step": lambda: rk4_step_figures(run, c),
        "threads": lambda: thread_figures(run, c),
        "sb3_ppo": lambda: ppo_figures(args, run, c),
        "realism_options": lambda: realism_option_figures(run, c),
    }
    chosen = args.only or [name for name in sections if not (name == "sb3_ppo" and args.skip_ppo)]
    unknown = sorted(set(chosen) - set(sections))
    if unknown:
        sys.exit(f"--only: unknown section(s) {', '.join(unknown)}; choose from {', '.join(sections)}")
    with clock("cpu" if args.cpu_time else "wall"):
        figures = {name: measure() for name, measure in sections.items() if name in chosen}
    report = {
        "command": "python benchmarks/throughput.py"
        + (" --quick" if args.quick else "")
        + (" --cpu-time" if args.cpu_time else "")
        + (f" --c-flags {shlex.quote(args.c_flags)}" if args.c_flags is not None else ""),
        "clock": "process CPU time (threads section: wall time)" if args.cpu_time else "wall time",
        "machine": machine_info(),
        "repeats": run.repeats,
        "c_limit": c.table(),
        **resolve(figures, c),
    }
    print_table(report)
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + "\n")
        print(f"\nwrote {args.json}")


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs and fewer repeats")
    parser.add_argument("--repeats", type=int, default=None, help="timed runs per figure (default 5, quick 3)")
    parser.add_argument("--json", type=Path, default=None, help="also write every figure as JSON to this file")
    parser.add_argument("--skip-ppo", action="store_true", help="leave out the SB3 PPO figure")
    parser.add_argument(
        "--cpu-time",
        action="store_true",
        help="time in this process's CPU time, so other processes' load drops out (threads section: wall time)",
    )
    parser.add_argument("--only", action="append", metavar="SECTION", help="measure only this section (repeatable)")
    parser.add_argument(
        "--c-flags", default=None, help="build the C limit with these compiler flags instead (default: the first of "
        + " or ".join(f"'{' '.join(flags)}'" for flags in C_FLAG_SETS) + " that builds)",
    )  # fmt: skip
    parser.add_argument(
        "--ppo-config", type=Path, default=PPO_CONFIG, help="YAML with n_envs, n_steps, batch_size, n_epochs"
    )
    args = parser.parse_args()
    if args.repeats is not None and args.repeats < 1:
        parser.error(f"--repeats must be a positive integer, got {args.repeats}")
    if args.json is not None and not args.json.parent.is_dir():
        parser.error(f"--json: folder {args.json.parent} does not exist")
    return args


# ----------------------------------------------------------------------------------------------------
# Timing


@dataclass
class Run:
    """How long each timed run lasts and how many of each figure are taken (their median is reported)."""

    seconds: float
    repeats: int


@dataclass
class Rate:
    """Measured rates of one figure, and the C limit figure it is set against."""

    n: int  #: vehicles, for the C limit at the same N
    substeps: int  #: RK4 steps per control period, for the C limit
    unit: str = "agent_steps_per_s"
    rates: list[float] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)


#: The clock every figure is timed with: wall time, or with ``--cpu-time`` this process's CPU time.
CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}
_clock = CLOCKS["wall"]


@contextmanager
def clock(name: str) -> Iterator[None]:
    """Time the figures measured inside with the clock ``name`` (a key of :data:`CLOCKS`)."""
    global _clock
    before, _clock = _clock, CLOCKS[name]
    try:
        yield
    finally:
        _clock = before


def timed(run: Callable[[int], None], count_per_call: int, seconds: float) -> float:
    """Rate (counts/s) of ``run(calls)``: calibrated to last about ``seconds``, after a warm-up call."""
    run(1)
    calls = 1
    while True:
        start = _clock()
        run(calls)
        elapsed = _clock() - start
        if elapsed >= seconds / 4 or calls >= 1 << 22:
            break
        calls *= 4
    calls = max(1, round(calls * seconds / elapsed))
    start = _clock()
    run(calls)
    return calls * count_per_call / (_clock() - start)


def median(values: list[float]) -> float:
    return float(np.median(values))


def random_actions(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1.0, 1.0, (n, 4)).astype(np.float32) for _ in range(ACTION_BATCHES)]


# ----------------------------------------------------------------------------------------------------
# The C limit


class CLimit:
    """``c_limit.c`` built as a shared library; collects its rates at each (N, substeps) over the run."""

    def __init__(self, library: ctypes.CDLL | None, compiler: str) -> None:
        self.library, self.compiler = library, compiler
        self.samples: dict[tuple[int, int], list[float]] = {}
        if library is not None:
            run = library.c_limit_run
            run.restype = None
            run.argtypes = [ctypes.c_long, *[ctypes.c_void_p] * 3, ctypes.c_double, ctypes.c_int, ctypes.c_long]
            self.params = PRESETS["crazyflie"].as_array()[0]

    @classmethod
    def build(
        cls, source: Path = C_SOURCE, build_dir: Path = BUILD_DIR, flag_sets: list[list[str]] = C_FLAG_SETS
    ) -> CLimit:
        """Compile ``source`` with the first C compiler found ($CC, cc, gcc, clang); without one, say so."""
        library, how = build_c_library(source, build_dir, flag_sets)
        if library is None:
            print(f"C limit not built: {how}; the figures below have no ratio to it", file=sys.stderr)
            return cls(None, how)
        return cls(ctypes.CDLL(str(library)), how)

    def run(self, x: np.ndarray, omega: np.ndarray, h: float, substeps: int, steps: int) -> None:
        """Advance the ``(n, 13)`` states ``x`` in place by ``steps`` control periods under ``omega``."""
        assert x.flags.c_contiguous and omega.flags.c_contiguous and x.dtype == omega.dtype == np.float64
        self.library.c_limit_run(
            x.shape[0], x.ctypes.data, omega.ctypes.data, self.params.ctypes.data, h, substeps, steps
        )

    def sample(self, n: int, substeps: int, seconds: float) -> None:
        """Time ``n`` vehicles once (agent-steps/s), interleaved by callers with the figures set against it."""
        if self.library is None:
            return
        rng = np.random.default_rng(n)
        # Hovering vehicles, slightly tilted and spinning, each with its own held speed near hover: a bounded
        # flight (no torque, |w_C| constant), so no value grows to inf within a timed run.
        start = dynamics.make_state(
            p_N=(0.0, 0.0, 1.0), euler=rng.uniform(-0.2, 0.2, (n, 3)), w_C=rng.uniform(-1.0, 1.0, (n, 3))
        )
        p = PRESETS["crazyflie"]
        omega = np.repeat(p.omega_hover * (1.0 + rng.uniform(-0.01, 0.01, (n, 1))), 4, axis=1)
        x = start.copy()

        def run(steps: int) -> None:
            np.copyto(x, start)
            self.run(x, omega, DT / substeps, substeps, steps)

        self.samples.setdefault((n, substeps), []).append(timed(run, n, seconds))

    def rate(self, n: int, substeps: int) -> float | None:
        samples = self.samples.get((n, substeps))
        return median(samples) if samples else None

    def table(self) -> dict[str, Any]:
        rates = {f"N={n}, substeps={s}": round(median(r)) for (n, s), r in sorted(self.samples.items())}
        return {"compiler": self.compiler, "agent_steps_per_s": rates}


def build_c_library(source: Path, build_dir: Path, flag_sets: list[list[str]] = C_FLAG_SETS) -> tuple[Path | None, str]:
    """``(library, "command")`` built from ``source`` with the first of ``flag_sets`` that works, or
    ``(None, reason)``."""
    names = [os.environ.get("CC"), "cc", "gcc", "clang"]
    compilers = [path for name in names if name and (path := shutil.which(name))]
    if not compilers:
        return None, "no C compiler found (set CC, or install one: e.g. apt-get install gcc)"
    build_dir.mkdir(parents=True, exist_ok=True)
    library = build_dir / "c_limit.so"
    errors = []
    for compiler in dict.fromkeys(compilers):
        for flags in flag_sets:
            cmd = [compiler, *flags, "-shared", "-fPIC", str(source), "-o", str(library), "-lm"]
            result = subprocess.run(cmd, capture_output=True, text=True)
            if result.returncode == 0:
                return library, " ".join([Path(compiler).name, *flags])
            errors.append(f"{Path(compiler).name} {' '.join(flags)}: {result.stderr.strip().splitlines()[-1:]}")
    return None, "the C compiler failed (" + "; ".join(errors) + ")"


def resolve(tree: Any, c: CLimit) -> Any:
    """Replace every :class:`Rate` in ``tree`` by its median and its ratio to the C limit at the same N."""
    if isinstance(tree, dict):
        return {key: resolve(value, c) for key, value in tree.items()}
    if not isinstance(tree, Rate):
        return tree
    rate, c_rate = median(tree.rates), c.rate(tree.n, tree.substeps)
    ratio = round(rate / c_rate, 4) if c_rate else None
    return {tree.unit: round(rate), "ratio_to_c_limit": ratio, "n": tree.n, "substeps": tree.substeps, **tree.extra}


# ----------------------------------------------------------------------------------------------------
# The single env


class TrivialEnv(gym.Env):
    """The least a Gymnasium env can do per step: a float32 Box observation and an info dict.

    Its episodes last :attr:`EPISODE_STEPS` steps, about as long as Quadcopter-v0's under uniform random
    actions (the benchmark prints those), so both reset about as often.
    """

    EPISODE_STEPS = 25
    observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(12,), dtype=np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._steps = 0
        return np.zeros(12, dtype=np.float32), {}

    def step(self, action: np.ndarray):
        self._steps += 1
        obs = np.zeros(12, dtype=np.float32)
        return obs, 0.0, False, self._steps >= self.EPISODE_STEPS, {"steps": self._steps}


TRIVIAL_ENV_ID = "TrivialBenchmark-v0"


def make_trivial_env() -> gym.Env:
    if TRIVIAL_ENV_ID not in gym.registry:
        # No TimeLimit, as Quadcopter-v0 (which truncates itself): the same default wrappers for both.
        gym.register(id=TRIVIAL_ENV_ID, entry_point=TrivialEnv, max_episode_steps=None)
    return gym.make(TRIVIAL_ENV_ID)


def time_single_env(env: gym.Env, seconds: float) -> tuple[float, float]:
    """steps/s with random actions and resets, and episode ends per step."""
    actions = [a[0] for a in random_actions(1)]
    env.reset(seed=0)
    ends = [0, 0]

    def run(calls: int) -> None:
        for k in range(calls):
            _, _, terminated, truncated, _ = env.step(actions[k % ACTION_BATCHES])
            if terminated or truncated:
                env.reset()
                ends[0] += 1
        ends[1] += calls

    return timed(run, 1, seconds), ends[0] / ends[1]


def single_env_figures(run: Run, c: CLimit) -> dict[str, Any]:
    """``gym.make("Quadcopter-v0")`` (4 substeps and 1) beside the trivial env, all through ``gym.make``."""
    envs = {
        "trivial_env": (make_trivial_env(), DEFAULT_SUBSTEPS),
        "quadcopter": (gym.make("Quadcopter-v0"), DEFAULT_SUBSTEPS),
        "quadcopter_substeps_1": (gym.make("Quadcopter-v0", **COARSE_RK4), 1),
    }
    rates = {name: Rate(1, substeps, unit="steps_per_s") for name, (_, substeps) in envs.items()}
    ends: dict[str, list[float]] = {name: [] for name in envs}
    for _ in range(run.repeats):
        for substeps in (DEFAULT_SUBSTEPS, 1):
            c.sample(1, substeps, run.seconds)
        for name, (env, _) in envs.items():
            rate, end = time_single_env(env, run.seconds)
            rates[name].rates.append(rate)
            ends[name].append(end)
    trivial = median(rates["trivial_env"].rates)
    for name, figure in rates.items():
        figure.extra = {"ratio_to_trivial_env": round(median(figure.rates) / trivial, 4)}
        figure.extra["episode_ends_per_step"] = round(median(ends[name]), 3)
    return rates


# ----------------------------------------------------------------------------------------------------
# The vector env


def make_vec(n: int, parallel: bool = False, **kwargs: Any) -> gym.vector.VectorEnv:
    """A vector env past its first episodes: ends spread over steps, buffers and allocator warm."""
    env = gym.make_vec("Quadcopter-v0", num_envs=n, parallel=parallel, autoreset_mode=SAME_STEP, **kwargs)
    env.reset(seed=0)
    for actions in random_actions(n, seed=1):
        env.step(actions)
    return env


def time_vector_env(env: gym.vector.VectorEnv, seconds: float, method: str = "step") -> tuple[float, float]:
    """agent-steps/s of ``env.step`` (or ``env.step_arrays``), and episodes ended per step."""
    n = env.num_envs
    actions = random_actions(n)
    step = getattr(env, method)
    ends = [0, 0]

    def run(calls: int) -> None:
        for k in range(calls):
            result = step(actions[k % ACTION_BATCHES])
            terminated, truncated = (result.out.terminated, result.out.truncated) if method != "step" else result[2:4]
            ends[0] += int(np.count_nonzero(terminated | truncated))
        ends[1] += calls

    rate = timed(run, n, seconds)
    return rate, ends[0] / ends[1]


def vector_env_figures(run: Run, c: CLimit, substeps: int) -> dict[str, Any]:
    """Serial ``step`` and ``step_arrays`` at every N in :data:`SIZES`, with ``substeps`` RK4 steps."""
    kwargs = {} if substeps == DEFAULT_SUBSTEPS else {"substeps": substeps, "allow_coarse_rk4": True}
    methods = ("step", "step_arrays")
    envs = {n: make_vec(n, **kwargs) for n in SIZES}
    rates = {m: {n: Rate(n, substeps) for n in SIZES} for m in methods}
    ends: dict[int, list[float]] = {n: [] for n in SIZES}
    for _ in range(run.repeats):
        for n in SIZES:
            c.sample(n, substeps, run.seconds)
            for method in methods:
                rate, end = time_vector_env(envs[n], run.seconds, method)
                rates[method][n].rates.append(rate)
                if method == "step":
                    ends[n].append(end)
    for n in SIZES:
        rates["step"][n].extra = {"episode_ends_per_step": round(median(ends[n]), 2)}
    return {method: {f"N={n}": r for n, r in by_n.items()} for method, by_n in rates.items()}


def substeps_1_figures(run: Run, c: CLimit) -> dict[str, Any]:
    """The vector env with one RK4 step per control period (the single env's is in ``single_env``)."""
    return vector_env_figures(run, c, substeps=1)


def rk4_step_figures(run: Run, c: CLimit) -> dict[str, Any]:
    """``dynamics.rk4_step`` over one control period at every N: the physics alone, through the public API."""
    params = PRESETS["crazyflie"]
    rates = {n: Rate(n, DEFAULT_SUBSTEPS) for n in SIZES}
    for _ in range(run.repeats):
        for n in SIZES:
            c.sample(n, DEFAULT_SUBSTEPS, run.seconds)
            x = np.tile(dynamics.make_state(p_N=(0.0, 0.0, 1.0)), (n, 1))
            omega = np.full((n, 4), params.omega_hover)

            def steps(calls: int, x: np.ndarray = x, omega: np.ndarray = omega) -> None:
                for _ in range(calls):
                    x = dynamics.rk4_step(x, omega, params, DT, DEFAULT_SUBSTEPS)

            rates[n].rates.append(timed(steps, n, run.seconds))
    return {f"N={n}": r for n, r in rates.items()}


# ----------------------------------------------------------------------------------------------------
# Threads


@contextmanager
def cpu_hog(active: bool) -> Iterator[None]:
    """One busy process (``python -c 'while 1: pass'``) for the duration, if ``active``."""
    hog = subprocess.Popen([sys.executable, "-c", "while 1: pass"]) if active else None
    try:
        time.sleep(0.2 if active else 0.0)  # let it take its core
        yield
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()


def thread_figures(run: Run, c: CLimit) -> dict[str, Any]:
    """Serial, ``parallel=True`` and the threaded kernel itself at :data:`THREAD_SIZES`, idle and beside a hog.

    ``parallel=True`` steps batches below ``PARALLEL_MIN_VEHICLES_PER_THREAD`` per thread on one thread, and
    larger ones with whichever kernel measured faster ("threaded_share": how often that was the threaded
    one); "threaded_kernel" forces Numba's threads at every N, to show what those choices avoid.
    """
    variants = ("serial", "parallel", "threaded_kernel")
    envs: dict[tuple[str, int], gym.vector.VectorEnv] = {}
    for n in THREAD_SIZES:
        for variant in variants:
            env = gym.make_vec("Quadcopter-v0", num_envs=n, parallel=variant != "serial", autoreset_mode=SAME_STEP)
            if variant == "threaded_kernel":
                env.unwrapped._kernels = FasterKernel(candidates=(1,))
            envs[variant, n] = env
    for env in envs.values():  # the first steps after construction: the passive wait policy is in place
        env.reset(seed=0)
        for actions in random_actions(env.num_envs, seed=1)[:8]:
            env.step(actions)
    figures: dict[str, Any] = {}
    # Wall time always: the CPU time of a process sums its threads, which would hide what threads gain.
    for condition in ("machine_as_is", "with_cpu_hog"):
        rates = {v: {n: Rate(n, DEFAULT_SUBSTEPS) for n in THREAD_SIZES} for v in variants}
        with cpu_hog(condition == "with_cpu_hog"), clock("wall"):
            loads = [os.getloadavg()[0]]
            for _ in range(run.repeats):
                for n in THREAD_SIZES:
                    c.sample(n, DEFAULT_SUBSTEPS, run.seconds)
                    for variant in variants:
                        rates[variant][n].rates.append(time_vector_env(envs[variant, n], run.seconds)[0])
            loads.append(os.getloadavg()[0])
        for n in THREAD_SIZES:
            serial = np.array(rates["serial"][n].rates)
            for variant in ("parallel", "threaded_kernel"):
                # Median of the ratios within each repeat, whose runs were adjacent in time: less noisy.
                ratio = median(list(np.array(rates[variant][n].rates) / serial))
                rates[variant][n].extra = {"ratio_to_serial": round(ratio, 3)}
            choice = envs["parallel", n].unwrapped._kernels
            threaded = 0.0 if choice is None else choice.calls[1] / sum(choice.calls)
            rates["parallel"][n].extra["threaded_share"] = round(threaded, 3)  # of all its steps so far
        figures[condition] = {
            "load_average_1min": [round(v, 2) for v in loads],
            **{v: {f"N={n}": r for n, r in by_n.items()} for v, by_n in rates.items()},
        }
    return figures


# ----------------------------------------------------------------------------------------------------
# Realism options: every option on against every option off


#: Every realism option on (docs/model.md section 11): the cf2x airframe with motor lag, a constant and a
#: gust disturbance, rotation-matrix observations with noise, a 2-step delay, a 32-action history and
#: per-episode randomisation.
REALISM_ALL_ON: dict[str, Any] = {
    "model": "cf2x",
    "disturbance": {"force_sigma_N": 0.0132, "torque_sigma_Nm": 2.65e-5, "gust_sigma_N": 0.005, "gust_tau_s": 0.3},
    "observation": "rotation_matrix",
    "action_history": 32,
    "observation_noise": "l2f",
    "observation_delay_steps": 2,
    "randomize": "cf2x",
}


def realism_option_figures(run: Run, c: CLimit, sizes: tuple[int, ...] = (1, 128, 4096)) -> dict[str, Any]:
    """Serial vector env ``step`` with every realism option off (the defaults) and on, interleaved per repeat
    so both see the same load; the "on" rows note their ratio to "off" at the same N."""
    envs = {(mode, n): make_vec(n, **kwargs) for mode, kwargs in (("off", {}), ("on", REALISM_ALL_ON)) for n in sizes}
    rates = {key: Rate(key[1], DEFAULT_SUBSTEPS) for key in envs}
    for _ in range(run.repeats):
        for n in sizes:
            c.sample(n, DEFAULT_SUBSTEPS, run.seconds)
            for mode in ("off", "on"):
                rates[(mode, n)].rates.append(time_vector_env(envs[(mode, n)], run.seconds)[0])
    for n in sizes:
        on, off = rates[("on", n)], rates[("off", n)]
        on.extra = {"on_over_off": round(median(on.rates) / median(off.rates), 3)}
    return {mode: {f"N={n}": rates[(mode, n)] for n in sizes} for mode in ("off", "on")}


# ----------------------------------------------------------------------------------------------------
# SB3 PPO


def ppo_settings(path: Path) -> dict[str, int]:
    """Batch sizes of the training config (n_envs, n_steps, batch_size, n_epochs), or defaults."""
    settings = {"n_envs": 256, "n_steps": 64, "batch_size": 4096, "n_epochs": 4}
    aliases = {"n_envs": ("n_envs", "num_envs")}
    if path.is_file():
        import yaml

        def find(tree: Any, key: str) -> Any:
            if isinstance(tree, dict):
                if key in tree:
                    return tree[key]
                for value in tree.values():
                    found = find(value, key)
                    if found is not None:
                        return found
            return None

        config = yaml.safe_load(path.read_text())
        for key in settings:
            value = next((v for k in aliases.get(key, (key,)) if (v := find(config, k)) is not None), None)
            if isinstance(value, int) and not isinstance(value, bool):
                settings[key] = value
    return settings


def ppo_figures(args: argparse.Namespace, run: Run, c: CLimit) -> Rate:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from quadcopter_env.envs.sb3 import make_sb3_vec_env

    torch.set_num_threads(1)  # two threads ran PPO 2.5-4x slower on a 2-core machine
    settings = ppo_settings(args.ppo_config)
    rollout = settings["n_envs"] * settings["n_steps"]
    total = rollout * (2 if args.quick else 4)
    figure = Rate(min(SIZES, key=lambda n: abs(n - settings["n_envs"])), DEFAULT_SUBSTEPS, unit="env_steps_per_s")
    for r in range(1 if args.quick else 3):
        c.sample(figure.n, DEFAULT_SUBSTEPS, run.seconds)
        env = VecNormalize(VecMonitor(make_sb3_vec_env(settings["n_envs"], seed=r)))
        model = PPO(
            "MlpPolicy", env, n_steps=settings["n_steps"], batch_size=settings["batch_size"],
            n_epochs=settings["n_epochs"], seed=r, device="cpu", verbose=0,
        )  # fmt: skip
        start = _clock()
        model.learn(total_timesteps=total)
        figure.rates.append(model.num_timesteps / (_clock() - start))
        env.close()
    figure.extra = {
        **settings,
        "config": str(args.ppo_config.relative_to(ROOT) if args.ppo_config.is_relative_to(ROOT) else args.ppo_config),
        "wrappers": "VecNormalize(VecMonitor(QuadcopterSB3VecEnv))",
        "total_timesteps": total,
    }
    return figure


# ----------------------------------------------------------------------------------------------------
# Output


def machine_info() -> dict[str, Any]:
    import numba

    info: dict[str, Any] = {
        "cpu": None,
        "cpus": os.cpu_count(),
        "load_average_1min": round(os.getloadavg()[0], 2),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "numba_threads": numba.get_num_threads(),
        "numba_threading_layer": numba.threading_layer(),
        "OMP_WAIT_POLICY": os.environ.get("OMP_WAIT_POLICY"),
    }
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        names = [line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines() if "model name" in line]
        info["cpu"] = names[0] if names else None
    return info


NOTE_KEYS = ("ratio_to_trivial_env", "ratio_to_serial", "threaded_share", "episode_ends_per_step", "on_over_off")


def print_table(report: dict[str, Any]) -> None:
    """Every figure as one Markdown row: where it comes from, steps/s, ratio to the C limit, notes."""
    m = report["machine"]
    print(f"{report['command']}: {m['cpu']}, {m['cpus']} cpus, load {m['load_average_1min']} at the end, "
          f"median of {report['repeats']}, {report['clock']}; "
          f"C limit built with {report['c_limit']['compiler']}")  # fmt: skip
    print()
    print("| figure | steps/s | of the C limit | notes |")
    print("|---|---:|---:|---|")
    for key, rate in report["c_limit"]["agent_steps_per_s"].items():
        print(f"| c_limit {key} | {rate:,} | 1 | |")

    def rows(tree: dict[str, Any], path: str) -> None:
        for key, value in tree.items():
            if isinstance(value, dict) and "ratio_to_c_limit" in value:
                unit = next(k for k in value if k.endswith("_per_s"))
                ratio = "-" if value["ratio_to_c_limit"] is None else f"{value['ratio_to_c_limit']:.1%}"
                notes = ", ".join(f"{k} {v}" for k, v in value.items() if k in NOTE_KEYS)
                print(f"| {path}{key} (substeps {value['substeps']}) | {value[unit]:,} | {ratio} | {notes} |")
            elif isinstance(value, dict):
                rows(value, f"{path}{key} ")
            elif key == "load_average_1min":
                print(f"| {path}load average (start, end) | {value} | | |")

    rows({k: v for k, v in report.items() if k not in ("command", "machine", "repeats", "clock", "c_limit")}, "")


if __name__ == "__main__":
    main()
