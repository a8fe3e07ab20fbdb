"""Returns of reference controllers under a reward: does surviving pay, and does hovering pay most?

Flies 100 episodes (seeds :data:`agents.evaluate.EVAL_SEED` on) of each controller and prints their mean
undiscounted return, episode length and the smallest alive-step and largest crash-step reward seen:

- ``zero``: all motors at ``omega_min``; falls.
- ``random``: uniform random actions (seeded).
- ``hover``: the constant hover action; drifts out of a tilted start and crashes.
- ``hover_then_lqr_<k>``: the hover action for ``k`` steps, then LQR: the ladder from crashing to hovering.
- ``lqr_offset_<d>``: LQR holding a point ``d`` m beside the target: the ladder of precision.
- ``lqr``: the LQR hover controller.

    python benchmarks/reward_returns.py                        # the default reward weights
    python benchmarks/reward_returns.py --set alive=0.6 --set crash=10   # other weights (term=value)
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Callable
from typing import Any

import numpy as np

from agents.evaluate import EVAL_SEED
from quadcopter_env.control.lqr import LQRController
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
from quadcopter_env.tasks.hover import REWARD_TERMS, RewardWeights, hover_action

Policy = Callable[[np.ndarray, int], np.ndarray]


def fly(policy: Policy, weights: RewardWeights, episodes: int = 100, seed: int = EVAL_SEED) -> dict[str, Any]:
    """Mean return and length of ``episodes`` full episodes; extreme per-step rewards alive and at a crash."""
    env = QuadcopterVectorEnv(episodes, autoreset_mode="NextStep", reward_weights=weights)
    obs, _ = env.reset(seed=seed)
    returns = np.zeros(episodes)
    length = np.zeros(episodes, dtype=np.int64)
    flying = np.ones(episodes, dtype=bool)
    min_alive, max_crash = np.inf, -np.inf
    for t in range(env.max_episode_steps):
        action = np.asarray(policy(obs, t), dtype=np.float32)
        obs, reward, terminated, truncated, _ = env.step(action)
        returns[flying] += reward[flying]
        length[flying] += 1
        alive = flying & ~terminated
        crashed = flying & terminated
        if alive.any():
            min_alive = min(min_alive, float(reward[alive].min()))
        if crashed.any():
            max_crash = max(max_crash, float(reward[crashed].max()))
        flying &= ~(terminated | truncated)
        if not flying.any():
            break
    env.close()
    return {
        "mean_return": round(float(returns.mean()), 2),
        "mean_steps": round(float(length.mean()), 1),
        "min_alive_step_reward": round(min_alive, 4),
        "max_crash_step_reward": None if max_crash == -np.inf else round(max_crash, 4),
    }


def controllers(env: QuadcopterVectorEnv) -> dict[str, Policy]:
    """The reference controllers, from crashing to hovering."""
    p = env.settings.params
    hover = np.float32(hover_action(p.omega_hover, p.omega_min, p.omega_max))
    lqr = LQRController(p)
    rng = np.random.default_rng(0)

    def offset(d: float) -> Policy:
        shift = np.zeros(12, dtype=np.float32)
        shift[6] = d  # the LQR sees the target d m further along x than it is: it holds x* + d
        return lambda obs, t: lqr(obs - shift)

    def hover_then_lqr(k: int) -> Policy:
        return lambda obs, t: np.full((len(obs), 4), hover, np.float32) if t < k else lqr(obs)

    table: dict[str, Policy] = {
        "zero": lambda obs, t: np.full((len(obs), 4), -1.0, np.float32),
        "random": lambda obs, t: rng.uniform(-1.0, 1.0, (len(obs), 4)).astype(np.float32),
        "hover": lambda obs, t: np.full((len(obs), 4), hover, np.float32),
    }
    for k in (100, 60, 30, 10):
        table[f"hover_then_lqr_{k}"] = hover_then_lqr(k)
    for d in (1.0, 0.5, 0.2, 0.05):
        table[f"lqr_offset_{d}"] = offset(d)
    table["lqr"] = lambda obs, t: lqr(obs)
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--set", action="append", default=[], metavar="TERM=WEIGHT", help="a reward weight")
    args = parser.parse_args()
    overrides = {}
    for item in args.set:
        name, sep, value = item.partition("=")
        if not sep or name not in REWARD_TERMS:
            parser.error(f"--set {item!r}: expected TERM=WEIGHT with TERM one of {', '.join(REWARD_TERMS)}")
        overrides[name] = float(value)
    weights = RewardWeights.from_any(overrides)
    probe = QuadcopterVectorEnv(1)
    results = {name: fly(policy, weights) for name, policy in controllers(probe).items()}
    probe.close()
    print(
        json.dumps(
            {
                "command": " ".join(["python benchmarks/reward_returns.py", *(f"--set {s}" for s in args.set)]),
                "weights": {name: getattr(weights, name) for name in REWARD_TERMS},
                "load_average_1min": round(os.getloadavg()[0], 2),
                "controllers": results,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
