"""Judge parameter sets on held-out flights: one-step predictions and open-loop drift from measured rotor speeds.

| metric | definition |
|---|---|
| ``sf_rmse`` | RMS over samples of the 3-vector error of the predicted accelerometer reading (m/s^2) |
| ``aa_rmse`` | RMS per body axis of the angular-acceleration error (rad/s^2), both sides band-passed 1-15 Hz |
| ``aa_corr`` | correlation of predicted and measured roll and pitch angular acceleration, 1-15 Hz |
| ``aa_corr_lp`` | the same in 0-15 Hz (slow torque drifts the rotor speeds do not explain included) |
| ``pos_0.1``, ``pos_0.5`` | mean position error (m) after rolling the model out 0.1 s / 0.5 s from the logged state |
| ``att_0.1``, ``att_0.5`` | the same for the attitude (rad, angle of the relative rotation) |

Models: ``cf2x`` (the project's preset), ``cf21`` (identified, with drag, trims and delay), ``cf21-yaml`` (only
what the written ``QuadParams`` holds), ``cf2x_L250`` (learnsyslab/drone-models). Each flies with its own
mass. Rotor readings of a failed sensor are replaced by the identified motor model's speed from PWM.

CLI: ``python -m quadcopter_env.real.validate --data <clone of IMRCLab/crazyflie-data-collection>``.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import sys
from pathlib import Path

import numpy as np

from quadcopter_env.physics.params import PRESETS, load_params
from quadcopter_env.real.flight import HELD_OUT_FLIGHTS, STAND_CSV, Flight, load_flights, no_gap_mask
from quadcopter_env.real.identify import (
    RPM_TO_RAD_S,
    Identification,
    identify,
    impute_rotors,
    pwm_curve_rad_s,
    rotor_acc_rad_s2,
    shifted,
    stand_rows,
)
from quadcopter_env.real.rigid import (
    DRONE_MODELS_CF2X_L250,
    DRONE_MODELS_COMMIT,
    RigidModel,
    attitude_error_rad,
    model_from_params,
    rollout,
)
from quadcopter_env.real.thrust_stand import ThrustStand, ThrustStandError, read_thrust_stand
from quadcopter_env.real.usd_log import UsdLogError

HORIZONS_S = (0.1, 0.5)
START_EVERY_S = 0.05  # rollout starts, spaced so the windows overlap but stay few
STAND_RPM_RANGE = (5000.0, 22000.0)
TARGETS = {"sf_rmse_max": 0.35, "sf_ratio_min": 3.0, "aa_corr_min": 0.7, "thrust_rel": 0.05, "pwm_rel": 0.07}


@dataclasses.dataclass(frozen=True)
class FlightScore:
    """One model on one flight (fields as the module table; ``imputed`` lists motors whose speed is modelled)."""

    flight: str
    model: str
    sf_rmse: float
    aa_rmse: tuple[float, float, float]
    aa_corr: tuple[float, float]
    aa_corr_lp: tuple[float, float]
    pos_err_m: tuple[float, ...]
    att_err_rad: tuple[float, ...]
    imputed: tuple[int, ...]


def model_inputs(model: RigidModel, f: Flight) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The logged rotor speeds as ``model`` sees them: ``(rotors, rotors for yaw, their rate of change)``,
    each delayed by the model's delays."""
    rotors = shifted(f.rotor_rad_s, round(model.delay_s / f.dt_s))
    rotors_yaw = shifted(f.rotor_rad_s, round(model.delay_yaw_s / f.dt_s))
    return rotors, rotors_yaw, rotor_acc_rad_s2(f, rotors_yaw)


def one_step(model: RigidModel, f: Flight) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """``(sf_rmse, aa_rmse (3,), aa_corr (2,), aa_corr_lp (2,))`` of ``model`` on flight ``f``: the angular
    acceleration in the 1-15 Hz band, and the roll/pitch correlation also in 0-15 Hz."""
    rotors, rotors_yaw, rotor_acc = model_inputs(model, f)
    mask = f.smooth
    sf = model.specific_force_B_m_s2(rotors, f.vel_B_m_s)
    sf_rmse = float(np.sqrt(np.mean(np.sum((sf - f.acc_B_m_s2)[mask] ** 2, axis=1))))
    alpha = model.ang_acc_B_rad_s2(rotors, f.gyro_B_rad_s, rotor_acc, rotors_yaw)
    pred, meas = f.bandpass(alpha)[mask], f.bandpass(f.ang_acc_B_rad_s2)[mask]
    aa_rmse = np.sqrt(np.mean((pred - meas) ** 2, axis=0))
    pred_lp, meas_lp = f.lowpass(alpha)[mask], f.lowpass(f.ang_acc_B_rad_s2)[mask]
    with np.errstate(invalid="ignore", divide="ignore"):  # a constant signal has no correlation: nan
        corr = np.array([np.corrcoef(pred[:, a], meas[:, a])[0, 1] for a in (0, 1)])
        corr_lp = np.array([np.corrcoef(pred_lp[:, a], meas_lp[:, a])[0, 1] for a in (0, 1)])
    return sf_rmse, aa_rmse, corr, corr_lp


def drift(model: RigidModel, f: Flight, horizon_s: float) -> tuple[float, float]:
    """Mean position (m) and attitude (rad) error after ``horizon_s`` of open-loop rollout."""
    h = round(horizon_s / f.dt_s)
    rotors, rotors_yaw, rotor_acc = model_inputs(model, f)
    ok = no_gap_mask(f.time_s, 1)  # a gap inside a window would hold the rotor speeds across it
    bad_before = np.concatenate([[0], np.cumsum(~ok)])
    starts = np.arange(1, f.n - h - 1, max(1, round(START_EVERY_S / f.dt_s)))
    starts = starts[bad_before[starts + h + 1] - bad_before[starts] == 0]
    if starts.size == 0:
        return float("nan"), float("nan")
    steps = starts[None, :] + np.arange(h)[:, None]  # (h, b)
    dt = f.time_s[steps + 1] - f.time_s[steps]
    p, q = rollout(
        model,
        f.pos_W_m[starts],
        f.vel_W_m_s[starts],
        f.quat_WB[starts],
        f.gyro_B_rad_s[starts],
        rotors[steps],
        dt,
        rotor_acc[steps],
        rotors_yaw[steps],
    )
    end = starts + h
    pos = float(np.mean(np.linalg.norm(p - f.pos_W_m[end], axis=1)))
    att = float(np.mean(attitude_error_rad(q, f.quat_WB[end])))
    return pos, att


def score(model: RigidModel, f: Flight) -> FlightScore:
    sf, aa, corr, corr_lp = one_step(model, f)
    drifts = [drift(model, f, h) for h in HORIZONS_S]
    return FlightScore(
        flight=f.name,
        model=model.name,
        sf_rmse=sf,
        aa_rmse=tuple(float(v) for v in aa),
        aa_corr=tuple(float(v) for v in corr),
        aa_corr_lp=tuple(float(v) for v in corr_lp),
        pos_err_m=tuple(d[0] for d in drifts),
        att_err_rad=tuple(d[1] for d in drifts),
        imputed=f.imputed_M,
    )


def _levels(stand: ThrustStand) -> list[np.ndarray]:
    """Row groups of one PWM step each (the stand holds every command for several samples)."""
    on = np.flatnonzero(stand_rows(stand))
    breaks = np.flatnonzero(np.diff(stand.pwm[on]) != 0) + 1
    return [g for g in np.split(on, breaks) if g.size >= 3]


STAND_BIN_RPM = 1000.0  # thrust compared per speed bin, each bin the mean of the up and the down sweep


def stand_checks(ident: Identification, stand: ThrustStand) -> dict[str, float | str]:
    """cf21's thrust and PWM curve against the stand in :data:`STAND_RPM_RANGE`.

    | key | meaning |
    |---|---|
    | ``thrust_rel_max`` | largest ``k w^2 / F - 1`` over 1000-rpm bins, ``F`` the mean of the up and down sweeps |
    | ``thrust_rel_mean`` | its mean over the bins |
    | ``sweep_rel_max`` | largest half-difference of the up and down sweeps in a bin (the stand's hysteresis) |
    | ``pwm_rel_max`` | largest ``curve / w - 1`` over the stand's PWM steps (each at its own voltage) |
    | ``thrust_within``, ``pwm_within`` | how many bins / steps are within the target, and their speed span |
    """
    on = stand_rows(stand)
    w = stand.rotor_speed_rad_s
    rpm = w.mean(axis=1) / RPM_TO_RAD_S
    top = int(np.argmax(np.where(on, stand.pwm, -1)))
    up = np.arange(stand.pwm.size) <= top
    lo, hi = STAND_RPM_RANGE
    edges = np.arange(lo, hi + 1.0, STAND_BIN_RPM)
    bins_rpm, thrust_rel, sweep_rel = [], [], []
    for a, b in itertools.pairwise(edges):
        k_sweeps = []
        for sweep in (up, ~up):
            rows = on & sweep & (rpm >= a) & (rpm < b)
            if rows.sum() >= 3:
                k_sweeps.append(np.sum(stand.thrust_total_N[rows]) / np.sum(w[rows] ** 2))
        if not k_sweeps:
            continue
        k_stand = float(np.mean(k_sweeps))
        bins_rpm.append(0.5 * (a + b))
        thrust_rel.append(ident["k_force"] / k_stand - 1.0)
        sweep_rel.append(0.5 * abs(k_sweeps[0] - k_sweeps[-1]) / k_stand)
    steps_rpm, pwm_rel = [], []
    for g in _levels(stand):
        speed = w[g].mean()
        if lo <= speed / RPM_TO_RAD_S <= hi:
            steps_rpm.append(speed / RPM_TO_RAD_S)
            curve = pwm_curve_rad_s(ident.pwm_curve, stand.pwm[g].mean(), stand.vbat_V[g].mean())
            pwm_rel.append(curve / speed - 1.0)  # the stand curve is the four motors' mean speed

    def within(speeds: list[float], rel: list[float], limit: float) -> str:
        """Which bins or steps are within ``limit``: their count and speed span (rpm)."""
        ok = np.abs(np.asarray(rel)) <= limit
        span = f" ({min(np.asarray(speeds)[ok]):.0f}-{max(np.asarray(speeds)[ok]):.0f} rpm)" if ok.any() else ""
        return f"{int(ok.sum())}/{ok.size}{span}"

    return {
        "thrust_rel_max": float(np.max(np.abs(thrust_rel))),
        "thrust_rel_mean": float(np.mean(thrust_rel)),
        "sweep_rel_max": float(np.max(sweep_rel)),
        "thrust_within": within(bins_rpm, thrust_rel, TARGETS["thrust_rel"]),
        "pwm_rel_max": float(np.max(np.abs(pwm_rel))),
        "pwm_within": within(steps_rpm, pwm_rel, TARGETS["pwm_rel"]),
    }


@dataclasses.dataclass
class Validation:
    """Scores of every model on every held-out flight, the stand checks, and the targets."""

    scores: list[FlightScore]
    stand: dict[str, float]

    def by(self, model: str) -> dict[str, FlightScore]:
        return {s.flight: s for s in self.scores if s.model == model}

    def targets(self) -> list[tuple[str, str, bool]]:
        """``(target, measured, met)`` for each of the issue's targets."""
        cf21, cf2x = self.by("cf21"), self.by("cf2x")
        worst = max(cf21.values(), key=lambda s: s.sf_rmse)
        ratios = {k: cf2x[k].sf_rmse / cf21[k].sf_rmse for k in cf21}
        low = min(ratios, key=ratios.get)
        corr = {k: min(s.aa_corr) for k, s in cf21.items()}
        worst_corr = min(corr, key=corr.get)
        corr_lp = {k: min(s.aa_corr_lp) for k, s in cf21.items()}
        worst_lp = min(corr_lp, key=corr_lp.get)
        t = TARGETS
        return [
            (
                f"cf21 specific-force RMSE <= {t['sf_rmse_max']} m/s^2 on every held-out flight",
                f"max {worst.sf_rmse:.3f} ({worst.flight})",
                worst.sf_rmse <= t["sf_rmse_max"],
            ),
            (
                f"cf21 specific-force RMSE >= {t['sf_ratio_min']:.0f}x lower than cf2x",
                f"min ratio {ratios[low]:.2f} ({low})",
                ratios[low] >= t["sf_ratio_min"],
            ),
            (
                f"cf21 roll and pitch angular-acceleration correlation >= {t['aa_corr_min']} (1-15 Hz)",
                f"min {corr[worst_corr]:.3f} ({worst_corr}); in 0-15 Hz min {corr_lp[worst_lp]:.3f} ({worst_lp})",
                corr[worst_corr] >= t["aa_corr_min"],
            ),
            (
                f"cf21 thrust within {t['thrust_rel'] * 100:.0f} % of the stand at 5000-22000 rpm",
                f"max {self.stand['thrust_rel_max'] * 100:.2f} % (mean {self.stand['thrust_rel_mean'] * 100:+.2f} %; "
                f"bins within 5 %: {self.stand['thrust_within']}; the stand's up and down sweeps "
                f"differ by up to +-{self.stand['sweep_rel_max'] * 100:.1f} %)",
                self.stand["thrust_rel_max"] <= t["thrust_rel"],
            ),
            (
                f"PWM curve within {t['pwm_rel'] * 100:.0f} % at the stand's voltages (5000-22000 rpm)",
                f"max {self.stand['pwm_rel_max'] * 100:.2f} % (steps within 7 %: {self.stand['pwm_within']})",
                self.stand["pwm_rel_max"] <= t["pwm_rel"],
            ),
        ]

    def table(self) -> str:
        head = (
            f"{'flight':<7} {'model':<10} {'sf_rmse':>8} {'aa_rmse x,y,z rad/s^2':>23} {'corr x,y':>12} "
            f"{'0-15Hz x,y':>12} "
            f"{'pos@0.1':>8} {'pos@0.5':>8} {'att@0.1':>8} {'att@0.5':>8}  note"
        )
        lines = [head]
        for s in self.scores:
            aa = ",".join(f"{v:.2f}" for v in s.aa_rmse)
            corr = ",".join(f"{v:.2f}" for v in s.aa_corr)
            corr_lp = ",".join(f"{v:.2f}" for v in s.aa_corr_lp)
            note = f"M{','.join(map(str, s.imputed))} speed from PWM" if s.imputed else ""
            lines.append(
                f"{s.flight:<7} {s.model:<10} {s.sf_rmse:>8.3f} {aa:>23} {corr:>12} {corr_lp:>12} "
                f"{s.pos_err_m[0]:>8.3f} "
                f"{s.pos_err_m[1]:>8.3f} {s.att_err_rad[0]:>8.4f} {s.att_err_rad[1]:>8.4f}  {note}"
            )
        lines.append(
            "units: sf_rmse m/s^2, pos m, att rad; aa_rmse and corr x,y in 1-15 Hz; drone-models cf2x_L250 at "
            "commit " + DRONE_MODELS_COMMIT
        )
        lines.append("targets:")
        for name, measured, met in self.targets():
            lines.append(f"  [{'met' if met else 'NOT met'}] {name}: {measured}")
        return "\n".join(lines)


def default_models(ident: Identification, extra_yaml: str | Path | None = None) -> list[RigidModel]:
    models = [
        model_from_params(PRESETS["cf2x"], "cf2x"),
        ident.model("cf21"),
        ident.model("cf21-yaml", full=False),
        DRONE_MODELS_CF2X_L250,
    ]
    if extra_yaml is not None:
        models.append(model_from_params(load_params(extra_yaml), Path(extra_yaml).stem))
    return models


def validate(
    data_dir: str | Path,
    ident: Identification | None = None,
    motor_model: dict | None = None,
    held_out: tuple[str, ...] = HELD_OUT_FLIGHTS,
    models: list[RigidModel] | None = None,
) -> Validation:
    """Score the models on the held-out flights present in ``data_dir`` (identifying first if not given)."""
    if ident is None or motor_model is None:
        ident, motor_model = identify(data_dir)
    flights = load_flights(data_dir, held_out)
    impute_rotors(flights, motor_model["curve"], motor_model["lag"])
    models = models or default_models(ident)
    scores = [score(m, f) for f in flights for m in models]
    stand = stand_checks(ident, read_thrust_stand(Path(data_dir) / STAND_CSV))
    return Validation(scores, stand)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m quadcopter_env.real.validate", description=__doc__.split("\n")[0])
    parser.add_argument("--data", required=True, help="clone of IMRCLab/crazyflie-data-collection")
    parser.add_argument("--params", help="also score this QuadParams YAML (X layout)")
    parser.add_argument("--data-commit", help="the data's commit, when --data is not a git clone")
    args = parser.parse_args(argv)
    try:
        ident, motor_model = identify(args.data, commit=args.data_commit)
        result = validate(args.data, ident, motor_model, models=default_models(ident, args.params))
    except (UsdLogError, ThrustStandError, ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(result.table())
    return 0


if __name__ == "__main__":
    sys.exit(main())
