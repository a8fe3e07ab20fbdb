"""Quadcopter-v0 beside Learning-to-Fly's simulator (``l2f``), agent-steps/s in one run, one thread.

``l2f`` (rl-tools, the C++ simulator of "Learning to Fly in Seconds", Python bindings) integrates one RK4
step per 10 ms control step; each of its calls here does what an RL step needs and nothing more: its own
``step``, ``observe``, ``reward``, ``terminated`` and the reset of ended episodes
(``sample_initial_state_if_truncated``), on its vector modules of N environments (N = 1 is its smallest).
Quadcopter-v0 takes the same single RK4 step (``substeps=1, allow_coarse_rk4=True``) and is timed through
the native vector env's ``step`` (Gymnasium's infos included) and ``step_arrays`` (the SB3 adapter's
path), and through ``gym.make`` for one vehicle. Actions are uniform random in [-1, 1] for both.

    pip install l2f==2.0.18   # built from its sources: several minutes
    python benchmarks/peer_l2f.py [--quick]
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from throughput import COARSE_RK4, machine_info, make_vec, median, random_actions, time_single_env, timed

SIZES = (1, 16, 128, 1024, 4096)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs (3 repeats of 0.1 s, else 5 of 0.3 s)")
    args = parser.parse_args()
    try:
        import l2f
    except ImportError:
        sys.exit("l2f is not installed: pip install l2f==2.0.18 (it builds from its sources, several minutes)")
    seconds, repeats = (0.1, 3) if args.quick else (0.3, 5)
    rows = []
    for n in SIZES:
        peer = L2fVector(l2f, n)
        ours = make_vec(n, **COARSE_RK4)
        actions = random_actions(n)
        figures: dict[str, list[float]] = {"l2f": [], "step": [], "step_arrays": []}
        for _ in range(repeats):  # interleaved, so that a change of load hits all three alike
            figures["l2f"].append(timed(lambda calls, p=peer, a=actions: p.run(a, calls), n, seconds))
            for method in ("step", "step_arrays"):
                step = getattr(ours, method)
                figures[method].append(timed(lambda calls, s=step, a=actions: run_ours(s, a, calls), n, seconds))
        rows.append((n, {name: median(rates) for name, rates in figures.items()}))
    single = gym.make("Quadcopter-v0", **COARSE_RK4)
    single_rates = [time_single_env(single, seconds)[0] for _ in range(repeats)]
    m, quick = machine_info(), " --quick" if args.quick else ""
    print(f"python benchmarks/peer_l2f.py{quick}: {m['cpu']}, {m['cpus']} cpus, load {m['load_average_1min']} at "
          f"the end, medians of {repeats}, wall time, one RK4 step per 10 ms\n")  # fmt: skip
    print("| N | l2f (step, observe, reward, terminated, reset) | ours `step` | ours `step_arrays` | `step` / l2f |")
    print("|---:|---:|---:|---:|---:|")
    for n, r in rows:
        print(f"| {n} | {r['l2f']:,.0f} | {r['step']:,.0f} | {r['step_arrays']:,.0f} | {r['step'] / r['l2f']:.2f} |")
    print(f"\nours through gym.make (one vehicle, default wrappers): {median(single_rates):,.0f} steps/s")


class L2fVector:
    """One ``l2f`` vector module of ``n`` environments, stepped as an RL loop steps it."""

    def __init__(self, l2f: object, n: int) -> None:
        self.v, self.device = l2f.vector_selector[n], l2f.Device()
        v = self.v
        self.rng, self.env = v.VectorRng(), v.VectorEnvironment()
        v.initialize_rng(self.device, self.rng, 0)
        v.initialize_environment(self.device, self.env)
        self.params, self.state, self.next_state = v.VectorParameters(), v.VectorState(), v.VectorState()
        v.sample_initial_parameters(self.device, self.env, self.params, self.rng)
        v.sample_initial_state(self.device, self.env, self.params, self.state, self.rng)
        self.obs = np.empty((n, self.env.OBSERVATION_DIM), dtype=np.float32)
        self.reward = np.empty(n, dtype=np.float32)
        self.done = np.empty(n, dtype=bool)

    def run(self, actions: list[np.ndarray], calls: int) -> None:
        v, d, e, p, s, s1, rng = self.v, self.device, self.env, self.params, self.state, self.next_state, self.rng
        for k in range(calls):
            a = actions[k % len(actions)]
            v.step(d, e, p, s, a, s1, rng)
            v.observe(d, e, p, s1, self.obs, rng)
            v.reward(d, e, p, s, a, s1, self.reward, rng)
            v.terminated(d, e, p, s1, self.done, rng)
            v.sample_initial_state_if_truncated(d, e, p, s1, self.done, rng)
            s.assign(s1)


def run_ours(step: Callable[[np.ndarray], object], actions: list[np.ndarray], calls: int) -> None:
    for k in range(calls):
        step(actions[k % len(actions)])


if __name__ == "__main__":
    main()
