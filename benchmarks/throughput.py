"""Throughput of Quadcopter-v0, each figure also as a ratio to the C limit measured in the same run.

Prints one JSON object of medians over repeated runs:

- ``c_limit``: ``limit_rk4.c`` (the same model and RK4 integrator in plain C, one thread, no observation,
  reward or checks), built here with ``gcc -O3 -march=native`` and run with the env's substep count;
- ``single_env``: ``gym.make("Quadcopter-v0")`` with its default wrappers, steps/s;
- ``rk4_step``: the public batched ``dynamics.rk4_step`` (one control period), agent-steps/s;
- ``vector_env``: ``gym.make_vec("Quadcopter-v0", num_envs=N)`` (serial, and ``parallel=True``), agent-steps/s;
- ``sb3_ppo``: SB3 PPO's whole loop (rollouts and updates) through the adapter, env-steps/s.

Every env figure does all the work the env promises: substeps, observation, reward terms, termination
checks, autoreset and infos. Actions are uniform random in [-1, 1] (drawn before timing), so episodes end
often, as early in training. Absolute times drift on a shared machine; the ratios drift less, since the C
limit runs interleaved with the env in the same process lifetime.

    python benchmarks/throughput.py            # about 90 s on 2 cores
    python benchmarks/throughput.py --quick    # about 30 s
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

# Numba's OpenMP workers spin while they wait; on a shared machine that starves them (see the vector env's
# ``parallel`` keyword). Must be set before the OpenMP runtime loads; recorded in the output.
os.environ.setdefault("OMP_WAIT_POLICY", "passive")

import gymnasium as gym
import numpy as np

import quadcopter_env  # noqa: F401 (registers the ids)
from quadcopter_env import dynamics
from quadcopter_env.env import DEFAULT_SUBSTEPS
from quadcopter_env.params import PRESETS

ROOT = Path(__file__).resolve().parents[1]
C_SOURCE = ROOT.parent / "shared" / "bench" / "limit_rk4.c"
BUILD_DIR = ROOT / "benchmarks" / "_build"
PPO_CONFIG = ROOT / "configs" / "ppo_hover.yaml"
SIZES = (1, 16, 256, 4096, 65536)
ACTION_BATCHES = 64  # distinct pre-drawn action batches, cycled


def main() -> None:
    args = parse_args()
    seconds = 0.15 if args.quick else 0.4  # target length of one timed run
    repeats = args.repeats or (3 if args.quick else 5)
    limit = build_c_limit(args.c_source)
    substeps = DEFAULT_SUBSTEPS

    c_rates: dict[int, list[float]] = {n: [] for n in SIZES}
    # "step_arrays": the same step without building Gymnasium's infos dict (the SB3 adapter's path).
    vec_rates: dict[str, dict[int, list[float]]] = {
        "serial": {n: [] for n in SIZES},
        "parallel": {n: [] for n in SIZES if n >= 256},
        "step_arrays": {n: [] for n in SIZES if n >= 4096},
    }
    rk4_rates: dict[int, list[float]] = {n: [] for n in SIZES if n != 16}
    single_rates: list[float] = []
    ends_per_step: dict[int, list[float]] = {n: [] for n in SIZES}

    vec_envs = {(mode, n): make_vec(n, parallel=(mode == "parallel")) for mode in vec_rates for n in vec_rates[mode]}
    step_functions = {mode: "step_arrays" if mode == "step_arrays" else "step" for mode in vec_rates}
    single = make_single()
    for _ in range(repeats):
        # Interleave the C limit with the env figures so both see the same machine load.
        for n in SIZES:
            c_rates[n].append(run_c_limit(limit, n, substeps, seconds))
            for mode in vec_rates:
                if n in vec_rates[mode]:
                    rate, ends = time_vector_env(vec_envs[(mode, n)], seconds, step_functions[mode])
                    vec_rates[mode][n].append(rate)
                    if mode == "serial":
                        ends_per_step[n].append(ends)
            if n in rk4_rates:
                rk4_rates[n].append(time_rk4_step(n, substeps, seconds))
        single_rates.append(time_single_env(single, seconds))

    c = {n: median(c_rates[n]) for n in SIZES}
    result: dict[str, Any] = {
        "command": "python benchmarks/throughput.py" + (" --quick" if args.quick else ""),
        "machine": machine_info(),
        "repeats": repeats,
        "substeps": substeps,
        "c_limit": {str(n): {"agent_steps_per_s": round(c[n])} for n in SIZES},
        "single_env": figure(median(single_rates), c[1], "steps_per_s"),
        "rk4_step": {str(n): figure(median(r), c[n]) for n, r in rk4_rates.items()},
        "vector_env": {
            mode: {str(n): figure(median(r), c[n]) for n, r in rates.items()} for mode, rates in vec_rates.items()
        },
        "vector_env_episode_ends_per_step": {str(n): round(median(e), 2) for n, e in ends_per_step.items()},
    }
    if not args.skip_ppo:
        result["sb3_ppo"] = time_ppo(args, repeats=1 if args.quick else 3, c_rates=c)
    print(json.dumps(result, indent=2))


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs and fewer repeats")
    parser.add_argument("--repeats", type=int, default=None, help="timed runs per figure (default 5, quick 3)")
    parser.add_argument("--c-source", type=Path, default=C_SOURCE, help="limit_rk4.c")
    parser.add_argument("--skip-ppo", action="store_true", help="leave out the SB3 PPO figure")
    parser.add_argument(
        "--ppo-config", type=Path, default=PPO_CONFIG, help="YAML with n_envs, n_steps, batch_size, n_epochs"
    )
    return parser.parse_args()


def median(values: list[float]) -> float:
    return float(np.median(values))


def figure(rate: float, c_rate: float, key: str = "agent_steps_per_s") -> dict[str, float]:
    return {key: round(rate), "ratio_to_c_limit": round(rate / c_rate, 4)}


def machine_info() -> dict[str, Any]:
    import numba

    info: dict[str, Any] = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "numba_threads": numba.get_num_threads(),
        "OMP_WAIT_POLICY": os.environ.get("OMP_WAIT_POLICY"),
        "cpus": os.cpu_count(),
        "load_average_1min": round(os.getloadavg()[0], 2),
    }
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        names = [line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines() if "model name" in line]
        info["cpu"] = names[0] if names else None
    return info


def timed(run: Callable[[int], None], count_per_call: int, seconds: float) -> float:
    """Rate (counts/s) of ``run(calls)``: calibrated to last about ``seconds``, after a warm-up call."""
    run(1)
    calls = 1
    while True:
        start = time.perf_counter()
        run(calls)
        elapsed = time.perf_counter() - start
        if elapsed >= seconds / 4 or calls >= 1 << 22:
            break
        calls *= 4
    calls = max(1, round(calls * seconds / elapsed))
    start = time.perf_counter()
    run(calls)
    return calls * count_per_call / (time.perf_counter() - start)


# ----------------------------------------------------------------------------------------------------
# The C limit


def build_c_limit(source: Path) -> Path:
    if not source.is_file():
        sys.exit(f"C limit source not found: {source} (pass --c-source PATH to limit_rk4.c)")
    if shutil.which("gcc") is None:
        sys.exit("gcc not found: it builds the C limit (install gcc, e.g. apt-get install gcc)")
    BUILD_DIR.mkdir(parents=True, exist_ok=True)
    binary = BUILD_DIR / "limit_rk4"
    cmd = ["gcc", "-O3", "-march=native", str(source), "-o", str(binary), "-lm"]
    subprocess.run(cmd, check=True)
    return binary


def run_c_limit(binary: Path, n: int, substeps: int, seconds: float) -> float:
    """agent-steps/s of the C limit for ``n`` vehicles; the step count is calibrated like :func:`timed`."""

    def run(steps: int) -> dict[str, Any]:
        stdout = subprocess.run([str(binary), str(n), str(substeps), str(steps)], capture_output=True, text=True,
                                check=True).stdout  # fmt: skip
        # Its checksum prints as nan once an uncontrolled vehicle has tumbled long enough: not JSON.
        return json.loads(re.sub(r"-?\b(nan|inf)\b", "null", stdout))

    steps = max(4, round(20_000 / n))
    while (out := run(steps))["seconds"] < seconds / 4:
        steps *= 4
    return float(run(max(4, round(steps * seconds / out["seconds"])))["agent_steps_per_s"])


# ----------------------------------------------------------------------------------------------------
# The environment figures


def random_actions(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1.0, 1.0, (n, 4)).astype(np.float32) for _ in range(ACTION_BATCHES)]


def make_single() -> gym.Env:
    env = gym.make("Quadcopter-v0")
    env.reset(seed=0)
    return env


def time_single_env(env: gym.Env, seconds: float) -> float:
    actions = [a[0] for a in random_actions(1)]

    def run(calls: int) -> None:
        for k in range(calls):
            _, _, terminated, truncated, _ = env.step(actions[k % ACTION_BATCHES])
            if terminated or truncated:
                env.reset()

    return timed(run, 1, seconds)


def make_vec(n: int, parallel: bool) -> gym.vector.VectorEnv:
    """A vector env past its first episodes: ends spread over steps, buffers and allocator warm."""
    env = gym.make_vec("Quadcopter-v0", num_envs=n, parallel=parallel, autoreset_mode="SameStep")
    env.reset(seed=0)
    for actions in random_actions(n, seed=1):
        env.step(actions)
    return env


def time_vector_env(env: gym.vector.VectorEnv, seconds: float, method: str = "step") -> tuple[float, float]:
    """agent-steps/s of ``env.step`` (or ``env.step_arrays``), same-step autoreset, and episodes ended per step."""
    n = env.num_envs
    actions = random_actions(n)
    step = getattr(env, method)
    ends = [0, 0]

    def run(calls: int) -> None:
        for k in range(calls):
            result = step(actions[k % ACTION_BATCHES])
            out = result.out if method == "step_arrays" else None
            terminated, truncated = (out.terminated, out.truncated) if out is not None else result[2:4]
            ends[0] += int(np.count_nonzero(terminated | truncated))
        ends[1] += calls

    rate = timed(run, n, seconds)
    return rate, ends[0] / ends[1]


def time_rk4_step(n: int, substeps: int, seconds: float) -> float:
    params = PRESETS["crazyflie"]
    x = np.tile(dynamics.make_state(p_N=(0.0, 0.0, 1.0)), (n, 1))
    omega = np.full((n, 4), params.omega_hover)
    dt = 0.01

    def run(calls: int) -> None:
        nonlocal x
        for _ in range(calls):
            x = dynamics.rk4_step(x, omega, params, dt, substeps)

    return timed(run, n, seconds)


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


def time_ppo(args: argparse.Namespace, repeats: int, c_rates: dict[int, float]) -> dict[str, Any]:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from quadcopter_env.sb3 import make_sb3_vec_env

    torch.set_num_threads(1)  # two threads ran PPO 2.5-4x slower on a 2-core machine
    settings = ppo_settings(args.ppo_config)
    rollout = settings["n_envs"] * settings["n_steps"]
    total = rollout * (2 if args.quick else 4)
    rates = []
    for r in range(repeats):
        env = VecNormalize(VecMonitor(make_sb3_vec_env(settings["n_envs"], seed=r)))
        model = PPO(
            "MlpPolicy", env, n_steps=settings["n_steps"], batch_size=settings["batch_size"],
            n_epochs=settings["n_epochs"], seed=r, device="cpu", verbose=0,
        )  # fmt: skip
        start = time.perf_counter()
        model.learn(total_timesteps=total)
        rates.append(model.num_timesteps / (time.perf_counter() - start))
        env.close()
    c_n = min(c_rates, key=lambda n: abs(n - settings["n_envs"]))
    return {
        **settings,
        "config": str(args.ppo_config) if args.ppo_config.is_file() else "defaults (no config file)",
        "wrappers": "VecNormalize(VecMonitor(QuadcopterSB3VecEnv))",
        "total_timesteps": total,
        "env_steps_per_s": round(median(rates)),
        "ratio_to_c_limit": round(median(rates) / c_rates[c_n], 4),
        "c_limit_n": c_n,
    }


if __name__ == "__main__":
    main()
