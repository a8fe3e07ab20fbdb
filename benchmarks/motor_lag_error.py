"""How accurate is a control step with motor dynamics? (model.md section 11.3)

For the cf2x preset (X layout, measured inertia, motor time constants 0.0555 s up, 0.2494 s down) at
dt = 0.01 s and substeps n in SUBSTEPS, measure the worst error of one control step of
``rk4_motor_step`` (the kernel's integrator: motor speeds in closed form at the RK4 stage times, the body
by RK4) against a DOP853 reference (rtol = atol = 1e-12) of the augmented 17-value ODE (body + four motor
speeds), written here independently of the library:

* starts: position (0, 0, 1) +- 0.5 m, roll/pitch +- 0.35 rad, yaw +- 0.5 rad, velocity +- 0.5 m/s, body
  rates +- 1 rad/s ("typical") or +- 10 rad/s ("aggressive"); motor speeds uniform in their range;
* motor commands uniform in [omega_min, omega_max], held for each 0.01 s control step;
* a trajectory stops once the tilt exceeds 1.0 rad, or after 2 s.

Errors: max abs over the 13 body state components (quaternion sign-consistent) and, separately, over the
four motor speeds relative to omega_max. Prints a JSON summary. Run: ``python -m benchmarks.motor_lag_error``.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
from scipy.integrate import solve_ivp

from benchmarks.substep_error import state_error, tilt
from quadcopter_env.physics.dynamics import make_state, rk4_motor_step
from quadcopter_env.physics.params import PRESETS, QuadParams

DT = 0.01
SUBSTEPS = (1, 2, 3, 4, 5, 8)
TOL = 1e-12
MAX_TIME, TILT_LIMIT = 2.0, 1.0
TARGET = 1e-6


def augmented_rhs(t, y, cmd, p: QuadParams):
    """Body (X layout, diagonal inertia, I w' = M - w x I w) and first-order motors, plain floats."""
    qw, qx, qy, qz = y[6:10] / np.linalg.norm(y[6:10])
    w = y[10:13]
    om = y[13:17]
    u = np.clip(om, p.omega_min, p.omega_max) ** 2
    thrust_per_mass = p.k_force * u.sum() / p.mass
    cz = (2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy))
    d = p.arm_length / math.sqrt(2.0)
    # Rotors M1 (+d, -d) ccw, M2 (-d, -d) cw, M3 (-d, +d) ccw, M4 (+d, +d) cw; moment r x (0, 0, k u).
    xs, ys, spin = np.array([d, -d, -d, d]), np.array([-d, -d, d, d]), np.array([1.0, -1.0, 1.0, -1.0])
    M = np.array([np.sum(ys * p.k_force * u), -np.sum(xs * p.k_force * u), -np.sum(spin * p.k_torque * u)])
    inertia = np.array(p.inertia)
    dw = (M - np.cross(w, inertia * w)) / inertia
    tau = np.where(cmd > om, p.motor_tau_up_s, p.motor_tau_down_s)
    return np.concatenate(
        [
            y[3:6],
            [thrust_per_mass * cz[0], thrust_per_mass * cz[1], thrust_per_mass * cz[2] - p.g],
            0.5 * np.array([-qx * w[0] - qy * w[1] - qz * w[2], qw * w[0] + qy * w[2] - qz * w[1],
                            qw * w[1] + qz * w[0] - qx * w[2], qw * w[2] + qx * w[1] - qy * w[0]]),
            dw,
            (cmd - om) / tau,
        ]
    )  # fmt: skip


def reference_step(y: np.ndarray, cmd: np.ndarray, p: QuadParams) -> np.ndarray:
    sol = solve_ivp(augmented_rhs, (0.0, DT), y, method="DOP853", rtol=TOL, atol=TOL, args=(cmd, p))
    if not sol.success:
        raise RuntimeError(sol.message)
    out = sol.y[:, -1].copy()
    out[6:10] /= np.linalg.norm(out[6:10])
    return out


def draw_trajectory(rng: np.random.Generator, p: QuadParams, rate_max: float):
    x = make_state(
        p_N=np.array([0.0, 0.0, 1.0]) + rng.uniform(-0.5, 0.5, 3),
        v_N=rng.uniform(-0.5, 0.5, 3),
        euler=[*rng.uniform(-0.35, 0.35, 2), rng.uniform(-0.5, 0.5)],
        w_C=rng.uniform(-rate_max, rate_max, 3),
    )
    ys, cmds = [np.concatenate([x, rng.uniform(p.omega_min, p.omega_max, 4)])], []
    while len(cmds) < round(MAX_TIME / DT):
        cmd = rng.uniform(p.omega_min, p.omega_max, 4)
        ys.append(reference_step(ys[-1], cmd, p))
        cmds.append(cmd)
        if tilt(ys[-1]) > TILT_LIMIT:
            break
    return np.array(ys), np.array(cmds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--typical", type=int, default=30)
    parser.add_argument("--aggressive", type=int, default=15)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    p = PRESETS["cf2x"]
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    sets = {
        "typical": [draw_trajectory(rng, p, 1.0) for _ in range(args.typical)],
        "aggressive": [draw_trajectory(rng, p, 10.0) for _ in range(args.aggressive)],
    }
    results: dict = {}
    for name, trajs in sets.items():
        starts = np.concatenate([y[:-1] for y, _ in trajs])
        ends = np.concatenate([y[1:] for y, _ in trajs])
        cmds = np.concatenate([c for _, c in trajs])
        results[name] = {"control_steps": len(cmds), "substeps": {}}
        for n in SUBSTEPS:
            x1, w1 = rk4_motor_step(starts[:, :13], starts[:, 13:], cmds, p, DT, n)
            results[name]["substeps"][str(n)] = {
                "body_local_max": float(state_error(x1, ends[:, :13]).max()),
                "motor_local_max_rel": float(np.abs(w1 - ends[:, 13:]).max() / p.omega_max),
            }
    worst = {str(n): max(r["substeps"][str(n)]["body_local_max"] for r in results.values()) for n in SUBSTEPS}
    smallest = next((n for n in SUBSTEPS if worst[str(n)] <= TARGET), None)
    summary = {
        "preset": "cf2x",
        "dt_s": DT,
        "reference": f"solve_ivp DOP853 rtol=atol={TOL:g} of the augmented ODE, restarted at every control step",
        "sets": results,
        "body_local_max_all": worst,
        "smallest_substeps_meeting_target": smallest,
        "total_time_s": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(summary, indent=2))
    print(f"smallest n with one-control-step body error <= {TARGET:g} everywhere: {smallest}")


if __name__ == "__main__":
    main()
