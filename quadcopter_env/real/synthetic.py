"""A small synthetic stand of the data clone, written from known constants: for the notebook and the tests.

:func:`write_synthetic_data` lays out a folder as IMRCLab/crazyflie-data-collection does (the stand CSV at
:data:`~quadcopter_env.real.flight.STAND_CSV`, micro-SD logs under ``brushed_flights/data``), so every reader,
fit and CLI of :mod:`quadcopter_env.real` runs on it unchanged. The flights are a closed-loop simulation of
:data:`TRUTH` (a cascaded position and attitude controller commanding PWM, dithered so the fits are excited)
whose motors follow the PWM curve :data:`PWM_CURVE` through the first-order lag :data:`LAG`.

| constant | value |
|---|---|
| :data:`TRUTH` | rigid model: mass, arm, ``k w^2`` thrust, yaw drag, inertia, drag (no delays, no trims) |
| :data:`K_STAND` | the stand's thrust coefficient (N/(rad/s)^2), :data:`TRUTH`'s ``k`` times 1.05 |
| :data:`PWM_CURVE` | ``w = c0 + c1 V_m + c2 V_m^2`` (rad/s, ``V_m = pwm / 65535 * vbat``) |
| :data:`LAG` | motor time constants up / down (s), delay (samples), per-motor trims |
| :data:`DT_S` | log period (s) |
| :data:`BATTERY` | a battery under load (:class:`~quadcopter_env.physics.params.Battery`), used when asked |

By default the battery voltage falls linearly over each flight (4.0 to 3.6 V) and the stand's current column
is 0; with ``battery=`` a :class:`~quadcopter_env.physics.params.Battery` the voltage is that battery's under
the commands (:mod:`quadcopter_env.actuators.pwm`'s model, stepped every sample) and the stand logs its current.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from quadcopter_env.physics.params import Battery
from quadcopter_env.physics.rotations import quat_multiply
from quadcopter_env.real.flight import FLIGHTS_DIR, STAND_CSV, quat_to_rot
from quadcopter_env.real.rigid import RigidModel, _derivative
from quadcopter_env.real.usd_log import write_usd_log

DT_S = 0.002
TRUTH = RigidModel(
    name="synthetic truth",
    mass_kg=0.0347,
    arm_d_m=0.046 / math.sqrt(2.0),
    thrust_coef=(0.0, 0.0, 2.0e-8),
    yaw_coef=(0.0, 0.0, 1.2e-10),
    inertia_kg_m2=(2.3e-5, 2.5e-5, 4.1e-5),
    drag_B_N_s_m=(0.012, 0.012, 0.012),
)
K_STAND = 1.05 * TRUTH.thrust_coef[2]
PWM_CURVE = (420.0, 550.0, 44.0)
LAG = {"tau_up_s": 0.06, "tau_down_s": 0.11, "delay_n": 0, "trims": (0.95, 0.97, 0.95, 0.98)}
BATTERY = Battery(
    open_circuit_v=4.05, resistance_ohm=0.18, lag_s=0.03, charge_per_volt_c=400.0, idle_current_a=0.25,
    motor_current_a=0.2, motor_current2_a=0.8,
)  # fmt: skip
STAND_ROW_S = 0.1  # the synthetic stand's row period: its battery discharges by the current times it
FIT_NAMES = ("jana00", "jana01", "jana02")
HELD_OUT_NAMES = ("jana10",)
FF_VARIABLES = (
    *(f"stateEstimate.{a}" for a in "xyz"),
    *(f"stateEstimate.q{a}" for a in "xyzw"),
    *(f"stateEstimate.v{a}" for a in "xyz"),
    *(f"gyro.{a}" for a in "xyz"),
    *(f"acc.{a}" for a in "xyz"),
    *(f"rpm.m{i}" for i in range(1, 5)),
    *(f"pwm.m{i}_pwm" for i in range(1, 5)),
    "pm.vbatMV",
)
POSE_VARIABLES = (*(f"locSrv.{a}" for a in "xyz"), *(f"locSrv.q{a}" for a in "xyzw"))
POSE_EVERY = 5  # estPose (mocap) records at a fifth of the fixedFrequency rate
MIX = np.stack(
    [
        np.ones(4),
        TRUTH.arm_d_m * np.array([-1.0, -1.0, 1.0, 1.0]),
        TRUTH.arm_d_m * np.array([-1.0, 1.0, 1.0, -1.0]),
        np.array([-1.0, 1.0, -1.0, 1.0]),
    ]
)


def pwm_for_speed(w_rad_s: np.ndarray, vbat_V: float) -> np.ndarray:
    """The PWM (counts of 65535) whose steady speed on :data:`PWM_CURVE` is ``w_rad_s``, clipped to the range."""
    c0, c1, c2 = PWM_CURVE
    vm = (-c1 + np.sqrt(c1 * c1 - 4.0 * c2 * (c0 - np.asarray(w_rad_s)))) / (2.0 * c2)
    return np.clip(vm / vbat_V * 65535.0, 0.0, 65535.0)


def _quat_from_z(z_W: np.ndarray) -> np.ndarray:
    """The yaw-free attitude ``(w, x, y, z)`` whose body z axis is the unit vector ``z_W``."""
    axis = np.cross([0.0, 0.0, 1.0], z_W)
    s, c = np.linalg.norm(axis), z_W[2]
    if s < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    half = 0.5 * math.atan2(s, c)
    return np.concatenate([[math.cos(half)], math.sin(half) * axis / s])


def simulate_flight(seconds: float, seed: int, battery: Battery | None = None) -> dict[str, np.ndarray]:
    """One closed-loop flight of :data:`TRUTH` at :data:`DT_S`: arrays named as the fields of
    :class:`~quadcopter_env.real.flight.Flight` (``time_s``, ``pos_W_m``, ``vel_W_m_s``, ``quat_WB``,
    ``gyro_B_rad_s``, ``acc_B_m_s2``, ``rotor_rad_s``, ``pwm``, ``vbat_V``), with gyro and accelerometer noise;
    the voltage is ``battery``'s under load if given (the controller computes its PWM with the last sample's)."""
    rng = np.random.default_rng(seed)
    n = round(seconds / DT_S)
    m, g, k = TRUTH.mass_kg, TRUTH.g_m_s2, TRUTH.thrust_coef[2]
    inertia = np.asarray(TRUTH.inertia_kg_m2)
    trims = np.asarray(LAG["trims"])
    p, v = np.array([0.0, 0.0, 1.0]), np.zeros(3)
    q, w_B = np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)
    hover = math.sqrt(m * g / (4.0 * k))
    rotor = np.full(4, hover)
    target = p.copy()
    dither = np.ones(4)
    out = {key: np.empty((n, 3)) for key in ("pos_W_m", "vel_W_m_s", "gyro_B_rad_s", "acc_B_m_s2")}
    out |= {"quat_WB": np.empty((n, 4)), "rotor_rad_s": np.empty((n, 4)), "pwm": np.empty((n, 4))}
    vbat = np.linspace(4.0, 3.6, n)
    if battery is not None:
        open_circuit, lagged, measured = battery.open_circuit_v, None, battery.open_circuit_v
        decay = math.exp(-DT_S / battery.lag_s) if battery.lag_s > 0 else 0.0
    for s in range(n):
        if s % round(1.0 / DT_S) == 0:  # a new waypoint each second
            target = np.array([*rng.uniform(-0.4, 0.4, 2), rng.uniform(0.8, 1.2)])
        if s % 10 == 0:  # PWM dither held 20 ms: excites every motor independently
            dither = 1.0 + rng.normal(0.0, 0.04, 4)
        R = quat_to_rot(q[None])[0]
        acc_des = 6.0 * (target - p) - 4.0 * v + np.array([0.0, 0.0, g])
        z_des = acc_des / np.linalg.norm(acc_des)
        q_des = _quat_from_z(z_des)
        # Attitude error in B: the vector part of q^-1 q_des (yaw held at zero through q_des).
        qc = np.array([q[0], -q[1], -q[2], -q[3]])
        err = quat_multiply(qc, q_des)
        e_B = 2.0 * np.sign(err[0]) * err[1:]
        torque = inertia * (400.0 * e_B - 40.0 * w_B)
        thrust = m * float(acc_des @ R[:, 2])
        forces = np.linalg.solve(MIX, np.array([thrust, torque[0], torque[1], torque[2] / (TRUTH.yaw_coef[2] / k)]))
        w_cmd = np.sqrt(np.clip(forces, 1e-4, None) / k) * dither
        if battery is None:
            pwm = pwm_for_speed(w_cmd / trims, vbat[s])
        else:
            pwm = np.round(pwm_for_speed(w_cmd / trims, measured))  # the log's whole counts drive the motors
            current = float(battery.current_a(pwm / 65535.0))
            lagged = current if lagged is None else current + decay * (lagged - current)
            vbat[s] = measured = open_circuit - battery.resistance_ohm * lagged
            open_circuit -= current * DT_S / battery.charge_per_volt_c
        steady = trims * (
            PWM_CURVE[0] + PWM_CURVE[1] * (pwm / 65535.0 * vbat[s]) + PWM_CURVE[2] * (pwm / 65535.0 * vbat[s]) ** 2
        )
        vel_B = R.T @ v
        out["pos_W_m"][s], out["vel_W_m_s"][s], out["quat_WB"][s] = p, v, q
        out["gyro_B_rad_s"][s] = w_B + rng.normal(0.0, 0.005, 3)
        out["acc_B_m_s2"][s] = TRUTH.specific_force_B_m_s2(rotor[None], vel_B[None])[0] + rng.normal(0.0, 0.05, 3)
        out["rotor_rad_s"][s], out["pwm"][s] = rotor, pwm
        # RK4 of the rigid body over one period, the logged rotor speeds held (as the validation's rollout).
        args = (rotor[None], None, None)
        k1 = _derivative(TRUTH, v[None], q[None], w_B[None], *args)
        k2 = _derivative(
            TRUTH, v[None] + 0.5 * DT_S * k1[1], q[None] + 0.5 * DT_S * k1[2], w_B[None] + 0.5 * DT_S * k1[3], *args
        )
        k3 = _derivative(
            TRUTH, v[None] + 0.5 * DT_S * k2[1], q[None] + 0.5 * DT_S * k2[2], w_B[None] + 0.5 * DT_S * k2[3], *args
        )
        k4 = _derivative(TRUTH, v[None] + DT_S * k3[1], q[None] + DT_S * k3[2], w_B[None] + DT_S * k3[3], *args)
        p = p + DT_S / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])[0]
        v = v + DT_S / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])[0]
        q = q + DT_S / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])[0]
        q /= np.linalg.norm(q)
        w_B = w_B + DT_S / 6.0 * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3])[0]
        tau = np.where(steady > rotor, LAG["tau_up_s"], LAG["tau_down_s"])
        rotor = rotor + (1.0 - np.exp(-DT_S / tau)) * (steady - rotor)
    out["time_s"] = np.arange(n) * DT_S
    out["vbat_V"] = vbat
    return out


def write_flight_log(path: str | Path, flight: dict[str, np.ndarray]) -> Path:
    """Write ``flight`` (arrays as :func:`simulate_flight` returns) as a version-2 micro-SD log with the real
    logs' ``fixedFrequency`` variables and an ``estPose`` (mocap) event of the true pose."""
    events = [
        (
            1,
            "fixedFrequency",
            [(name, "H" if name.startswith(("rpm", "pwm", "pm.")) else "f") for name in FF_VARIABLES],
        ),
        (2, "estPose", [(name, "f") for name in POSE_VARIABLES]),
    ]
    q_xyzw = flight["quat_WB"][:, [1, 2, 3, 0]]
    rpm = flight["rotor_rad_s"] * 60.0 / (2.0 * math.pi)
    ff = np.concatenate(
        [
            flight["pos_W_m"],
            q_xyzw,
            flight["vel_W_m_s"],
            np.degrees(flight["gyro_B_rad_s"]),
            flight["acc_B_m_s2"] / 9.81,
            np.round(rpm),
            np.round(flight["pwm"]),
            np.round(flight["vbat_V"][:, None] * 1e3),
        ],
        axis=1,
    )
    pose = np.concatenate([flight["pos_W_m"], q_xyzw], axis=1)
    codes = [code for _, code in events[0][2]]
    records = []
    for s, t in enumerate(np.round(flight["time_s"] * 1e6).astype(np.int64)):
        values = tuple(int(x) if code == "H" else x for x, code in zip(ff[s].tolist(), codes, strict=True))
        records.append((1, int(t), values))
        if s % POSE_EVERY == 0:
            records.append((2, int(t), tuple(pose[s].tolist())))
    return write_usd_log(path, events, records, version=2)


def write_stand_csv(path: str | Path, seed: int = 0, battery: Battery | None = None) -> Path:
    """The stand's rising and falling PWM sweep (20 rows a step) of :data:`K_STAND` and :data:`PWM_CURVE`,
    with scale, tachometer and voltage noise, in the Bitcraze 2021 stand's columns; with ``battery`` its voltage
    and current (a row every :data:`STAND_ROW_S`, steady at each row's command) in ``vbat[V]`` and ``i[A]``."""
    rng = np.random.default_rng(seed)
    levels = np.arange(8000.0, 65001.0, 3000.0)
    pwm = np.concatenate([np.zeros(20), np.repeat(levels, 20), np.repeat(levels[::-1], 20), np.zeros(20)])
    vbat = 4.0 - 0.3 * pwm / 65535.0 - np.linspace(0.0, 0.2, pwm.size)
    current = np.zeros(pwm.size)
    if battery is not None:
        current = battery.current_a(np.repeat(pwm[:, None] / 65535.0, 4, axis=1))
        drawn = np.concatenate([[0.0], np.cumsum(current[:-1]) * STAND_ROW_S])
        vbat = battery.open_circuit_v - drawn / battery.charge_per_volt_c - battery.resistance_ohm * current
        current = current + rng.normal(0.0, 0.01, pwm.size)
    w = PWM_CURVE[0] + PWM_CURVE[1] * pwm / 65535.0 * vbat + PWM_CURVE[2] * (pwm / 65535.0 * vbat) ** 2
    w = np.where(pwm > 0, w, 0.0)[:, None] * np.array([1.01, 0.99, 1.0, 1.0]) + rng.normal(0.0, 5.0, (pwm.size, 4))
    w = np.where(pwm[:, None] > 0, w, 0.0)
    weight_g = K_STAND * np.sum(w**2, axis=1) / 9.81 * 1e3 - 1.06 + rng.normal(0.0, 0.05, pwm.size)
    lines = ["weight[g],pwm,vbat[V],rpm1,rpm2,rpm3,rpm4,v[V],i[A],p[W]"]
    for row in range(pwm.size):
        rpm = w[row] * 60.0 / (2.0 * math.pi)
        lines.append(
            f"{weight_g[row]:.5f},{pwm[row]:.0f},{vbat[row]:.3f},"
            + ",".join(f"{r:.0f}" for r in rpm)
            + (f",0,{current[row]:.4f},0" if battery is not None else ",0,0,0")
        )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def write_synthetic_data(
    folder: str | Path,
    seconds: float = 6.0,
    names: tuple[str, ...] = FIT_NAMES + HELD_OUT_NAMES,
    battery: Battery | None = None,
) -> Path:
    """Write the stand CSV and one flight of ``seconds`` per name of ``names`` (each its own seed) into ``folder``,
    laid out as the data clone, with ``battery``'s voltage under load if given; returns ``folder``."""
    folder = Path(folder)
    write_stand_csv(folder / STAND_CSV, battery=battery)
    flights = folder / FLIGHTS_DIR
    flights.mkdir(parents=True, exist_ok=True)
    for seed, name in enumerate(names):
        write_flight_log(flights / name, simulate_flight(seconds, seed, battery))
    return folder
