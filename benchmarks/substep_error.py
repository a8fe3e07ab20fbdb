"""How many RK4 substeps does a 100 Hz control step need? (model.md section 8)

For the crazyflie preset at dt = 0.01 s and substeps n in SUBSTEPS, measure the worst state error of
``rk4_step(x, omega, params, 0.01, n)`` against a DOP853 reference (rtol = atol = 1e-12) on random
trajectories typical of the environment:

* starts: position (0, 0, 1) +- 0.5 m, roll/pitch +- 0.35 rad, yaw +- 0.5 rad, velocity +- 0.5 m/s,
  body rates +- 1 rad/s ("typical") or +- 10 rad/s ("aggressive");
* motor speeds uniform in [omega_min, omega_max], held for each 0.01 s control step;
* a trajectory stops once the tilt exceeds 1.0 rad, or after 2 s.

Two errors, each the max abs over the 13 state components (quaternion compared sign-consistently;
mixed units m, m/s, 1, rad/s as in the state):

* local: one control step started from the reference state;
* accumulated: the library integrated on its own from the start, worst over the first 1 s of each
  trajectory (or its whole length, when it tilts out earlier).

The smallest n meeting TARGET fixes the longest RK4 step the envs take, ``quadcopter_env.envs.env.MAX_RK4_STEP_S``
= DT / n: their substep count follows ``control_hz`` so that no step is longer (a coarser one must be asked
for with ``allow_coarse_rk4=True``).

The reference ODE is written here independently of the library (model.md section 3, general Euler
equations). Prints a JSON summary. Run: ``python -m benchmarks.substep_error`` (a few seconds
once numba has compiled the library; ``--tilt-limit 4`` lets every trajectory run the full 2 s).
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
from scipy.integrate import solve_ivp

from quadcopter_env.physics.dynamics import make_state, rk4_step
from quadcopter_env.physics.params import PRESETS, QuadParams

DT = 0.01  # s, 100 Hz control
SUBSTEPS = (1, 2, 3, 4, 5, 8, 10)
TOL = 1e-12  # DOP853 rtol and atol of the reference
MAX_TIME, TILT_LIMIT, ACCUMULATE_TIME = 2.0, 1.0, 1.0
TARGET = 1e-6  # local one-control-step error to meet


def reference_rhs(t, y, u2, m, L, g, k, kt):
    """model.md section 3 with plain floats; ``u2`` = squared motor speeds (f, l, b, r)."""
    vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = y[3:13]
    f, l, b, r = u2  # noqa: E741
    thrust_per_mass = k * (f + l + b + r) / m
    norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    w_, x_, y_, z_ = qw / norm, qx / norm, qy / norm, qz / norm
    # Third column of R(q): the thrust axis c_z in N.
    cz = (2 * (x_ * z_ + w_ * y_), 2 * (y_ * z_ - w_ * x_), 1 - 2 * (x_ * x_ + y_ * y_))
    it, iz = m * L * L / 2, m * L * L
    mx, my, mz = k * L * (l - r), k * L * (b - f), kt * (f + b - l - r)
    # I w' = M - w x (I w), I = diag(it, it, iz).
    dwx = (mx - (wy * iz * wz - wz * it * wy)) / it
    dwy = (my - (wz * it * wx - wx * iz * wz)) / it
    dwz = (mz - (wx * it * wy - wy * it * wx)) / iz
    return [
        vx,
        vy,
        vz,
        thrust_per_mass * cz[0],
        thrust_per_mass * cz[1],
        thrust_per_mass * cz[2] - g,
        -0.5 * (qx * wx + qy * wy + qz * wz),
        0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy + qz * wx - qx * wz),
        0.5 * (qw * wz + qx * wy - qy * wx),
        dwx,
        dwy,
        dwz,
    ]


def reference_step(x: np.ndarray, omega: np.ndarray, p: QuadParams) -> np.ndarray:
    u2 = np.clip(omega, p.omega_min, p.omega_max) ** 2
    args = (u2, p.mass, p.arm_length, p.g, p.k_force, p.k_torque)
    sol = solve_ivp(reference_rhs, (0.0, DT), x, method="DOP853", rtol=TOL, atol=TOL, args=args)
    if not sol.success:
        raise RuntimeError(sol.message)
    y = sol.y[:, -1].copy()
    y[6:10] /= np.linalg.norm(y[6:10])
    return y


def tilt(x: np.ndarray) -> float:
    """Angle between c_z and n_z (rad)."""
    return math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x[7] ** 2 + x[8] ** 2))))


def draw_trajectory(rng: np.random.Generator, p: QuadParams, rate_max: float, tilt_limit: float = TILT_LIMIT):
    x = make_state(
        p_N=np.array([0.0, 0.0, 1.0]) + rng.uniform(-0.5, 0.5, 3),
        v_N=rng.uniform(-0.5, 0.5, 3),
        euler=[*rng.uniform(-0.35, 0.35, 2), rng.uniform(-0.5, 0.5)],
        w_C=rng.uniform(-rate_max, rate_max, 3),
    )
    states, omegas = [x], []
    while len(omegas) < round(MAX_TIME / DT):
        omega = rng.uniform(p.omega_min, p.omega_max, 4)
        states.append(reference_step(states[-1], omega, p))
        omegas.append(omega)
        if tilt(states[-1]) > tilt_limit:
            break
    return np.array(states), np.array(omegas)


def state_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-row max abs error over the 13 components; q and -q are one attitude."""
    rest = np.abs(np.delete(a - b, range(6, 10), axis=-1)).max(-1)
    dq = np.minimum(np.abs(a[..., 6:10] - b[..., 6:10]), np.abs(a[..., 6:10] + b[..., 6:10]))
    return np.maximum(rest, dq.max(-1))


def group_errors(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    sign = np.where(np.sum(a[..., 6:10] * b[..., 6:10], axis=-1, keepdims=True) < 0, -1.0, 1.0)
    d = np.abs(a - b)
    d[..., 6:10] = np.abs(a[..., 6:10] - sign * b[..., 6:10])
    groups = {"p_N": slice(0, 3), "v_N": slice(3, 6), "q_NC": slice(6, 10), "w_C": slice(10, 13)}
    return {name: float(d[..., s].max()) for name, s in groups.items()}


def measure(trajectories, p: QuadParams) -> dict:
    starts = np.concatenate([s[:-1] for s, _ in trajectories])
    ends = np.concatenate([s[1:] for s, _ in trajectories])
    omegas = np.concatenate([o for _, o in trajectories])
    n_acc = round(ACCUMULATE_TIME / DT)
    out = {}
    for n in SUBSTEPS:
        local = state_error(rk4_step(starts, omegas, p, DT, n), ends)
        worst_path = []
        for states, controls in trajectories:
            x, errs = states[0], []
            for k, omega in enumerate(controls[:n_acc]):
                x = rk4_step(x, omega, p, DT, n)
                errs.append(state_error(x, states[k + 1]))
            worst_path.append(max(errs))
        out[n] = {
            "local_max": float(local.max()),
            "local_median": float(np.median(local)),
            "local_max_by_part": group_errors(rk4_step(starts, omegas, p, DT, n), ends),
            "accumulated_1s_max": float(max(worst_path)),
            "accumulated_1s_median": float(np.median(worst_path)),
        }
    return out


def reference_self_check(trajectories, p: QuadParams, count: int = 40) -> float:
    """Largest change of the reference when its tolerances are tightened 10-100x (its own error)."""
    worst = 0.0
    pairs = [(s[k], o[k], s[k + 1]) for s, o in trajectories for k in range(len(o))][::7][:count]
    for x, omega, end in pairs:
        u2 = np.clip(omega, p.omega_min, p.omega_max) ** 2
        args = (u2, p.mass, p.arm_length, p.g, p.k_force, p.k_torque)
        sol = solve_ivp(reference_rhs, (0, DT), x, method="DOP853", rtol=1e-13, atol=1e-14, args=args)
        y = sol.y[:, -1].copy()
        y[6:10] /= np.linalg.norm(y[6:10])
        worst = max(worst, float(state_error(y, end)))
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--typical", type=int, default=40, help="trajectories with |w| <= 1 rad/s")
    parser.add_argument("--aggressive", type=int, default=20, help="trajectories with |w| <= 10 rad/s")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--tilt-limit",
        type=float,
        default=TILT_LIMIT,
        help="stop a trajectory past this tilt (rad); e.g. 4 to let every one run the full 2 s",
    )
    args = parser.parse_args()

    p = PRESETS["crazyflie"]
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    sets = {
        "typical": [draw_trajectory(rng, p, 1.0, args.tilt_limit) for _ in range(args.typical)],
        "aggressive": [draw_trajectory(rng, p, 10.0, args.tilt_limit) for _ in range(args.aggressive)],
    }
    t_ref = time.perf_counter() - t0
    results = {name: measure(trajs, p) for name, trajs in sets.items()}
    combined = {n: max(results[name][n]["local_max"] for name in results) for n in SUBSTEPS}
    smallest = next((n for n in SUBSTEPS if combined[n] <= TARGET), None)

    summary = {
        "preset": "crazyflie",
        "dt_s": DT,
        "tilt_limit_rad": args.tilt_limit,
        "reference": f"solve_ivp DOP853 rtol=atol={TOL:g}, restarted at every control step",
        "reference_self_check": reference_self_check(sets["typical"] + sets["aggressive"], p),
        "error": "max abs over the 13 state components (m, m/s, quaternion, rad/s)",
        "sets": {
            name: {
                "trajectories": len(trajs),
                "control_steps": int(sum(len(o) for _, o in trajs)),
                "mean_length_s": float(np.mean([len(o) for _, o in trajs]) * DT),
                "reached_1s": int(sum(len(o) * DT >= ACCUMULATE_TIME - 1e-9 for _, o in trajs)),
                "max_body_rate_rad_s": float(max(np.abs(s[:, 10:13]).max() for s, _ in trajs)),
                "substeps": {str(n): results[name][n] for n in SUBSTEPS},
            }
            for name, trajs in sets.items()
        },
        "local_max_all": {str(n): combined[n] for n in SUBSTEPS},
        "target_local_error": TARGET,
        "smallest_substeps_meeting_target": smallest,
        "reference_time_s": round(t_ref, 1),
        "total_time_s": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(summary, indent=2))
    print(f"smallest n with local one-control-step error <= {TARGET:g} everywhere: {smallest}")


if __name__ == "__main__":
    main()
