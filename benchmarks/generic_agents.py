"""Generic agents on Quadcopter-v0: each library's default hyperparameters, only the budget and envs chosen.

Trains SB3 PPO (``MlpPolicy``), SB3 SAC (``MlpPolicy``) and CleanRL's PPO (``benchmarks/cleanrl_ppo.py``),
none told anything about the task: no hover initialisation, no observation or reward normalisation beyond what
the library itself does by default (CleanRL's script wraps the env in its normalisers; SB3 does not). Every
``--eval-freq`` env steps the deterministic policy flies the hover criterion of :mod:`agents.evaluate` (100
episodes from :data:`agents.evaluate.VALIDATION_SEED`); a run stops at the first pass, and the stopped (or
best) policy flies it again on fresh seeds (:data:`agents.evaluate.EVAL_SEED`). Seconds are the training clock
(evaluations excluded). Prints one JSON object, with a Markdown table at its end.

    python benchmarks/generic_agents.py                          # all three, their default budgets (long)
    python benchmarks/generic_agents.py --agents sb3_ppo --budget 2000000 --n-envs 8

Budgets by default: 2M env steps for the PPOs; SAC does one gradient step (batch 256, 256x256 networks) per
env step, about a hundred times the compute per env step of PPO here, so it gets 50k.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from machine import load_average, machine  # beside this script

from agents.evaluate import EVAL_SEED, VALIDATION_SEED, Evaluation, evaluate_controller

Controller = Callable[[np.ndarray], np.ndarray]

AGENTS = ("sb3_ppo", "sb3_sac", "cleanrl_ppo")
DEFAULT_BUDGET = {"sb3_ppo": 2_000_000, "sb3_sac": 50_000, "cleanrl_ppo": 2_000_000}
DEFAULT_N_ENVS = {"sb3_ppo": 8, "sb3_sac": 1, "cleanrl_ppo": 8}
DEFAULT_EVAL_FREQ = {"sb3_ppo": 65_536, "sb3_sac": 10_000, "cleanrl_ppo": 65_536}


class Tracker:
    """Evaluations on the criterion as training goes; the training clock runs only between them."""

    def __init__(self, eval_freq: int) -> None:
        self.eval_freq = eval_freq
        self.next_eval = eval_freq
        self.evaluations: list[dict[str, Any]] = []
        self.passed_at: dict[str, Any] | None = None
        self.best: tuple[int, float] | None = None  # (successes, -ss error) of the best evaluation
        self.best_controller_state: Any = None
        self._clock = 0.0
        self._since = time.perf_counter()

    def seconds(self) -> float:
        return self._clock + time.perf_counter() - self._since

    def due(self, steps: int) -> bool:
        return steps >= self.next_eval

    def evaluate(self, steps: int, controller: Controller, snapshot: Callable[[], Any]) -> bool:
        """Judge the policy now; True once it passes (training should stop)."""
        self._clock += time.perf_counter() - self._since
        while self.next_eval <= steps:
            self.next_eval += self.eval_freq
        result = evaluate_controller(controller, seed=VALIDATION_SEED)
        row = {
            "env_steps": int(steps),
            "train_seconds": round(self._clock, 1),
            "successes": result.successes,
            "crash_rate": result.crash_rate,
            "ss_error_mean_m": _finite(result.ss_error_mean_m),
            "mean_return": round(result.mean_return, 1),
        }
        self.evaluations.append(row)
        print(json.dumps(row), flush=True)
        key = (result.successes, -(result.ss_error_mean_m if np.isfinite(result.ss_error_mean_m) else 1e9))
        if self.best is None or key > self.best:
            self.best, self.best_controller_state = key, snapshot()
        if result.passed and self.passed_at is None:
            self.passed_at = row
        self._since = time.perf_counter()
        return result.passed


def _finite(value: float) -> float | None:
    return None if not np.isfinite(value) else round(float(value), 5)


def sb3_controller(model: Any) -> Controller:
    def act(obs: np.ndarray) -> np.ndarray:
        return np.clip(model.predict(np.asarray(obs, dtype=np.float32), deterministic=True)[0], -1.0, 1.0)

    return act


def run_sb3(algo: str, budget: int, n_envs: int, seed: int, tracker: Tracker) -> Controller:
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback

    from quadcopter_env.envs.sb3 import make_sb3_vec_env

    class Evaluate(BaseCallback):
        def _on_step(self) -> bool:
            if tracker.due(self.num_timesteps):
                return not tracker.evaluate(self.num_timesteps, sb3_controller(self.model), self.snapshot)
            return True

        def snapshot(self) -> Any:
            return {k: v.detach().clone() for k, v in self.model.policy.state_dict().items()}

    cls = {"sb3_ppo": PPO, "sb3_sac": SAC}[algo]
    model = cls("MlpPolicy", make_sb3_vec_env(num_envs=n_envs, seed=seed), seed=seed, device="cpu")
    model.learn(total_timesteps=budget, callback=Evaluate())
    if tracker.passed_at is None and tracker.best_controller_state is not None:
        model.policy.load_state_dict(tracker.best_controller_state)
    return sb3_controller(model)


def run_cleanrl(budget: int, n_envs: int, seed: int, tracker: Tracker) -> Controller:
    from cleanrl_ppo import Args, train  # beside this script

    state: dict[str, Controller] = {}

    def callback(steps: int, controller: Controller) -> bool:
        state["last"] = controller
        if tracker.due(steps) or steps >= budget:
            return tracker.evaluate(steps, controller, lambda: controller)
        return False

    train(Args(seed=seed, total_timesteps=budget, num_envs=n_envs), callback)
    if tracker.passed_at is None and tracker.best_controller_state is not None:
        return tracker.best_controller_state
    return state["last"]


def run(agent: str, budget: int, n_envs: int, seed: int, eval_freq: int) -> dict[str, Any]:
    """Train one agent; its figures."""
    tracker = Tracker(eval_freq)
    start = time.perf_counter()
    if agent == "cleanrl_ppo":
        controller = run_cleanrl(budget, n_envs, seed, tracker)
    else:
        controller = run_sb3(agent, budget, n_envs, seed, tracker)
    wall = time.perf_counter() - start
    fresh: Evaluation = evaluate_controller(controller, name=agent, seed=EVAL_SEED)
    best = max(tracker.evaluations, key=lambda r: (r["successes"], -(r["ss_error_mean_m"] or 1e9)), default=None)
    return {
        "agent": agent,
        "budget_env_steps": budget,
        "n_envs": n_envs,
        "seed": seed,
        "criterion_met": tracker.passed_at is not None,
        "env_steps_to_criterion": None if tracker.passed_at is None else tracker.passed_at["env_steps"],
        "train_seconds_to_criterion": None if tracker.passed_at is None else tracker.passed_at["train_seconds"],
        "best_evaluation": best,
        "wall_seconds": round(wall, 1),
        "fresh_seed": {
            "successes": fresh.successes,
            "crash_rate": fresh.crash_rate,
            "ss_error_mean_m": _finite(fresh.ss_error_mean_m),
            "ss_error_max_m": _finite(fresh.ss_error_max_m),
            "mean_return": round(fresh.mean_return, 1),
        },
        "evaluations": tracker.evaluations,
    }


def table(runs: list[dict[str, Any]]) -> str:
    lines = [
        "| agent | envs | budget (env steps) | env steps to criterion | train s to criterion | best evaluation "
        "(hover / 100, ss error) | fresh seeds (hover / 100, ss error) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        best, fresh = r["best_evaluation"] or {}, r["fresh_seed"]

        def err(v: float | None) -> str:
            return "-" if v is None else f"{v:.4f} m"

        lines.append(
            f"| {r['agent']} | {r['n_envs']} | {r['budget_env_steps']:,} | "
            f"{'not met' if r['env_steps_to_criterion'] is None else format(r['env_steps_to_criterion'], ',')} | "
            f"{'-' if r['train_seconds_to_criterion'] is None else r['train_seconds_to_criterion']} | "
            f"{best.get('successes', '-')} at {best.get('env_steps', 0):,}, {err(best.get('ss_error_mean_m'))} | "
            f"{fresh['successes']}, {err(fresh['ss_error_mean_m'])} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agents", nargs="+", choices=AGENTS, default=list(AGENTS), help="agents to train")
    parser.add_argument("--budget", type=int, help="env steps per agent (default: 2M for the PPOs, 50k for SAC)")
    parser.add_argument("--n-envs", type=int, help="envs per agent (default: 8 for the PPOs, 1 for SAC)")
    parser.add_argument("--eval-freq", type=int, help="env steps between evaluations (default 65536; SAC 10000)")
    parser.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    args = parser.parse_args()
    for name in ("budget", "n_envs", "eval_freq"):
        value = getattr(args, name)
        if value is not None and value < 1:
            parser.error(f"--{name.replace('_', '-')} must be a positive integer, got {value}")
    torch.set_num_threads(1)
    load_before = load_average()
    runs = [
        run(
            agent,
            args.budget or DEFAULT_BUDGET[agent],
            args.n_envs or DEFAULT_N_ENVS[agent],
            args.seed,
            args.eval_freq or DEFAULT_EVAL_FREQ[agent],
        )
        for agent in args.agents
    ]
    result = {
        "command": "python benchmarks/generic_agents.py "
        + " ".join(
            f"--{k.replace('_', '-')} {' '.join(v) if isinstance(v, list) else v}"
            for k, v in vars(args).items()
            if v is not None
        ),
        "machine": machine(load_before),
        "runs": runs,
        "table": table(runs),
    }
    print(json.dumps(result, indent=2))
    print(result["table"])


if __name__ == "__main__":
    main()
