"""How far does the hover LQR degrade on the real Crazyflie? (model.md section 11)

The LQR is designed from the nominal ``cf2x`` parameters (X layout, measured inertia; instant motors,
no disturbance, no noise) and flown on ``cf2x`` with and without its motor lag, with each realism option
and with all of them together,
under the project's hover criterion (agents/evaluate/: 100 seeded 10 s episodes; success = not
terminated and, over the last 5 s, distance < 0.10 m, mean < 0.05 m, tilt < 10 degrees). Prints a table
and a JSON summary.

    python -m benchmarks.lqr_realism               # about a minute
    python -m benchmarks.lqr_realism --episodes 20
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from typing import Any

from agents.evaluate import EVAL_SEED, evaluate_controller
from quadcopter_env.control.lqr import LQRController
from quadcopter_env.physics.params import PRESETS

CF2X = PRESETS["cf2x"]
#: The airframes flown: cf2x with its identified motor lag, and the same with instant motors (so that each
#: option's own effect shows; the LQR ignores the lag, which on its own already destabilises it).
MODELS: dict[str, Any] = {
    "instant motors": dataclasses.replace(CF2X, motor_tau_up_s=0.0, motor_tau_down_s=0.0),
    "motor lag": CF2X,
}
#: The options flown on each airframe.
OPTIONS: dict[str, dict[str, Any]] = {
    "nominal": {},
    "disturbance l2f": {"disturbance": "l2f"},
    "gust 5% weight, 0.5 s": {"disturbance": {"gust_sigma_N": 0.0132, "gust_tau_s": 0.5}},
    "observation_noise l2f": {"observation_noise": "l2f"},
    "observation_delay_steps 1": {"observation_delay_steps": 1},
    "observation_delay_steps 2": {"observation_delay_steps": 2},
    "randomize cf2x": {"randomize": "cf2x"},
    "all together": {
        "disturbance": {"force_sigma_N": 0.05, "relative_force": True, "torque_sigma_Nm": 2.65e-5,
                        "gust_sigma_N": 0.0132, "gust_tau_s": 0.5},
        "observation_noise": "l2f",
        "observation_delay_steps": 1,
        "randomize": "cf2x",
    },
}  # fmt: skip


def run(episodes: int = 100, seed: int = EVAL_SEED) -> dict[str, dict[str, Any]]:
    """Per ``"<model> / <option>"``: successes, crash rate and steady-state errors of the nominal-cf2x LQR."""
    controller = LQRController(CF2X)
    out = {}
    for model_name, model in MODELS.items():
        for name, kwargs in OPTIONS.items():
            case = f"{model_name} / {name}"
            ev = evaluate_controller(controller, env_kwargs={"model": model, **kwargs}, episodes=episodes, seed=seed)
            out[case] = {
                "successes": ev.successes,
                "episodes": ev.episodes,
                "crash_rate": ev.crash_rate,
                "ss_error_mean_m": ev.ss_error_mean_m,
                "ss_error_max_m": ev.ss_error_max_m,
                "ss_tilt_max_deg": ev.ss_tilt_max_deg,
            }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=EVAL_SEED)
    args = parser.parse_args()
    results = run(args.episodes, args.seed)
    print(f"{'case':44s} {'success':>9s} {'crash':>6s} {'mean err (m)':>13s} {'max err (m)':>12s}")
    for name, r in results.items():
        print(
            f"{name:44s} {r['successes']:4d}/{r['episodes']:<4d} {r['crash_rate']:6.2f} "
            f"{r['ss_error_mean_m']:13.2e} {r['ss_error_max_m']:12.2e}"
        )
    print(json.dumps({"command": "python -m benchmarks.lqr_realism", "results": results}, indent=2))


if __name__ == "__main__":
    main()
