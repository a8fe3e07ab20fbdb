"""Validation figures of the identified Crazyflie 2.1 model (matplotlib, PNG).

| file | shows |
|---|---|
| ``stand.png`` | stand thrust per motor against rotor speed (both sweeps) with each model's curve; the PWM curve |
| ``specific_force.png`` | held-out accelerometer z against each model's one-step prediction |
| ``angular_acceleration.png`` | held-out roll, pitch, yaw angular acceleration (1-15 Hz) against cf21 and cf2x |
| ``rmse.png`` | specific-force RMSE of each model on each held-out flight, with the 0.35 m/s^2 target |

CLI: ``python -m quadcopter_env.real.figures --data <clone of IMRCLab/crazyflie-data-collection> --out <dir>``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from quadcopter_env.real.flight import HELD_OUT_FLIGHTS, STAND_CSV, load_flights
from quadcopter_env.real.identify import (
    RPM_TO_RAD_S,
    identify,
    impute_rotors,
    pwm_curve_rad_s,
    stand_rows,
)
from quadcopter_env.real.thrust_stand import ThrustStandError, read_thrust_stand
from quadcopter_env.real.usd_log import UsdLogError
from quadcopter_env.real.validate import default_models, model_inputs, validate

WINDOW_S = (2.0, 6.0)  # the stretch of a held-out flight drawn, seconds after its first record
COLORS = {"cf21": "C0", "cf21-yaml": "C9", "cf2x": "C3", "cf2x_L250": "C2"}


def make_figures(data_dir: str | Path, out_dir: str | Path, flight_names: tuple[str, ...] = ("jana10", "jana27")):
    """Write the four PNGs of the module table into ``out_dir``; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ident, motor = identify(data_dir)
    models = {m.name: m for m in default_models(ident)}
    stand = read_thrust_stand(Path(data_dir) / STAND_CSV)
    paths = []

    # Stand: thrust per motor against the mean rotor speed, and the PWM curve.
    on = stand_rows(stand)
    top = int(np.argmax(np.where(on, stand.pwm, -1)))
    up = on & (np.arange(stand.pwm.size) <= top)
    down = on & ~up
    w = stand.rotor_speed_rad_s
    rpm = w.mean(axis=1) / RPM_TO_RAD_S
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    ax[0].plot(rpm[up], stand.thrust_per_motor_N[up], ".", ms=2, color="0.6", label="stand, rising PWM")
    ax[0].plot(rpm[down], stand.thrust_per_motor_N[down], ".", ms=2, color="0.3", label="stand, falling PWM")
    grid = np.linspace(0.0, 24000.0, 200) * RPM_TO_RAD_S
    for name in ("cf21", "cf2x", "cf2x_L250"):
        ax[0].plot(grid / RPM_TO_RAD_S, models[name].thrust_N(grid), color=COLORS[name], label=name)
    ax[0].plot(grid / RPM_TO_RAD_S, ident["k_stand"] * grid**2, "--", color="k", lw=1, label="k_stand w^2")
    ax[0].set(xlabel="rotor speed (rpm)", ylabel="thrust per motor (N)", title="Thrust, Bitcraze 2021 stand")
    ax[0].legend(fontsize=8)
    ax[1].scatter(stand.pwm[on], rpm[on], c=stand.vbat_V[on], s=3, cmap="viridis", label="stand (colour: vbat)")
    curve = pwm_curve_rad_s(ident.pwm_curve, stand.pwm[on], stand.vbat_V[on]) / RPM_TO_RAD_S
    ax[1].plot(stand.pwm[on], curve, "k.", ms=1, label="cf21 PWM curve at the same vbat")
    ax[1].set(xlabel="PWM (counts of 65535)", ylabel="mean rotor speed (rpm)", title="PWM to rotor speed")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    paths.append(out / "stand.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    flights = load_flights(data_dir, flight_names)
    impute_rotors(flights, motor["curve"], motor["lag"])
    # Specific force z, held out.
    fig, axes = plt.subplots(len(flights), 1, figsize=(11, 3.2 * len(flights)), squeeze=False)
    for ax, f in zip(axes[:, 0], flights, strict=True):
        t = f.time_s - f.time_s[0]
        sel = (t >= WINDOW_S[0]) & (t <= WINDOW_S[1])
        ax.plot(t[sel], f.acc_B_m_s2[sel, 2], color="k", lw=1, label="accelerometer z")
        for name in ("cf21", "cf2x", "cf2x_L250"):
            m = models[name]
            sf = m.specific_force_B_m_s2(model_inputs(m, f)[0], f.vel_B_m_s)
            ax.plot(t[sel], sf[sel, 2], color=COLORS[name], lw=1, label=name)
        note = f" (M{','.join(map(str, f.imputed_M))} speed from PWM)" if f.imputed_M else ""
        ax.set(xlabel="time (s)", ylabel="specific force z (m/s^2)", title=f"{f.name}, held out{note}")
        ax.legend(fontsize=8, ncol=4)
    fig.tight_layout()
    paths.append(out / "specific_force.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    # Angular acceleration in the 1-15 Hz band, held out (first flight).
    f = flights[0]
    t = f.time_s - f.time_s[0]
    sel = (t >= WINDOW_S[0]) & (t <= WINDOW_S[1])
    meas = f.bandpass(f.ang_acc_B_rad_s2)
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    for name in ("cf21", "cf2x"):
        m = models[name]
        rotors, rotors_yaw, rotor_acc = model_inputs(m, f)
        pred = f.bandpass(m.ang_acc_B_rad_s2(rotors, f.gyro_B_rad_s, rotor_acc, rotors_yaw))
        for a, ax in enumerate(axes):
            ax.plot(t[sel], pred[sel, a], color=COLORS[name], lw=1, label=name)
    for a, (ax, label) in enumerate(zip(axes, ("roll", "pitch", "yaw"), strict=True)):
        ax.plot(t[sel], meas[sel, a], color="k", lw=1, label="gyro derivative")
        ax.set(ylabel=f"{label} (rad/s^2)")
        ax.legend(fontsize=8, ncol=3)
    axes[0].set_title(f"{f.name}, held out: angular acceleration, 1-15 Hz band")
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    paths.append(out / "angular_acceleration.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    # RMSE per held-out flight and model.
    result = validate(data_dir, ident, motor, HELD_OUT_FLIGHTS, list(models.values()), motors={})  # rotor rows only
    names = list(result.by("cf21"))
    fig, ax = plt.subplots(figsize=(11, 4))
    width = 0.8 / len(models)
    for i, name in enumerate(models):
        by = result.by(name)
        x = np.arange(len(names)) + (i - (len(models) - 1) / 2) * width
        ax.bar(x, [by[n].sf_rmse for n in names], width, color=COLORS.get(name, f"C{i + 4}"), label=name)
    ax.axhline(0.35, color="k", ls="--", lw=1, label="target 0.35 m/s^2")
    ax.set_yscale("log")
    ax.set_ylim(0.1, 60.0)  # room above the bars for the legend
    ax.set_xticks(np.arange(len(names)), names)
    ax.set(ylabel="specific-force RMSE (m/s^2)", title="One-step specific-force RMSE on the held-out flights")
    ax.legend(fontsize=8, ncol=5)
    fig.tight_layout()
    paths.append(out / "rmse.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m quadcopter_env.real.figures", description=__doc__.split("\n")[0])
    parser.add_argument("--data", required=True, help="clone of IMRCLab/crazyflie-data-collection")
    parser.add_argument("--out", required=True, help="directory for the PNGs")
    args = parser.parse_args(argv)
    try:
        paths = make_figures(args.data, args.out)
    except (UsdLogError, ThrustStandError, ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print("\n".join(f"wrote {p}" for p in paths))
    return 0


if __name__ == "__main__":
    sys.exit(main())
