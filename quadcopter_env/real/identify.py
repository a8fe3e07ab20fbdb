"""Identify a Crazyflie 2.1's parameters from a thrust stand and micro-SD flight logs.

| step | data | model | gives |
|---|---|---|---|
| stand thrust | stand | ``F_total = k sum w_i^2`` (``+ k1 sum w_i`` where it lowers the RMS by 10 %) | ``k_stand`` |
| PWM curve | stand | ``w = c0 + c1 V_m + c2 V_m^2``, ``V_m = pwm / 65535 * vbat`` | ``pwm_c0..c2`` |
| motor lag | flights with vbat | ``dw/dt = (s_i w_ss(t - delay) - w) / tau``, up or down | ``tau``, delay, trims |
| rotor to IMU delay | flights | shift maximising the roll/pitch fit | ``imu_delay_s`` |
| thrust in flight | flights | ``m acc_z = k sum w_i^2 - d_z v_z`` | ``k_force``, ``drag_z`` |
| drag | flights | ``m acc_xy = -d_xy v_xy`` (body frame) | ``drag_xy`` |
| rotation | flights | ``alpha = I^-1 (torque - w x I w) + bias``, gains in 1-15 Hz | ``I_xx, I_yy, k_tau/I_zz``, bias |
| yaw | flights | yaw torque ``k_tau sum +-w_i^2 + J_r sum +-dw_i/dt`` | ``k_tau/I_zz``, ``J_r/I_zz`` |
| battery | stand current, flight vbat | ``V = V_oc - R I_f(PWM)``, ``dV_oc/dt = -I / C`` | ``battery`` |

Only the yaw ratios ``k_torque / I_zz`` and ``J_r / I_zz`` are identifiable from flight; ``I_zz`` takes the
cf2x preset's ``I_zz / I_xx`` ratio (Foerster 2015) times the identified ``I_xx``. Uncertainties: the spread
(standard deviation) of per-flight estimates, or of 200 bootstrap resamples for the stand.

CLI: ``python -m quadcopter_env.real.identify --data <clone of IMRCLab/crazyflie-data-collection> [--out
params.yaml]`` prints the table and writes YAML that the project's ``load_params`` loads.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
from scipy.optimize import minimize, minimize_scalar
from scipy.signal import savgol_filter

from quadcopter_env.actuators.crazyflie_firmware import BATTERY_NOMINAL_V
from quadcopter_env.physics.params import PRESETS, Battery, QuadParams, params_from_mapping
from quadcopter_env.real.battery import fit_battery
from quadcopter_env.real.flight import (
    ANG_ACC_BAND_HZ,
    ANG_ACC_HIGHPASS_HZ,
    FIT_FLIGHTS,
    FLIGHTS_DIR,
    SAVGOL_ORDER,
    SAVGOL_WINDOW,
    STAND_CSV,
    Flight,
    load_flights,
)
from quadcopter_env.real.rigid import PITCH, ROLL, YAW, RigidModel
from quadcopter_env.real.thrust_stand import ThrustStand, ThrustStandError, read_thrust_stand
from quadcopter_env.real.usd_log import UsdLogError

MASS_KG = 0.0347  # brushed_flights/README.md: total weight with battery 34.7 g
ARM_LENGTH_M = 0.046  # Bitcraze firmware ARM_LENGTH, centre to rotor (the cf2x preset's)
G_M_S2 = 9.81
PWM_FULL = 65535.0
VBAT_NOMINAL_V = BATTERY_NOMINAL_V  # one LiPo cell's nominal voltage: sets omega_max from the PWM curve
LINEAR_TERM_GAIN = 0.10  # a linear thrust term is kept only if it lowers the RMS by this fraction
DELAYS_S = np.arange(0.0, 0.0301, 0.002)  # motor-lag delay grid
IMU_SHIFTS = range(0, 11)  # rotor-to-IMU delay grid, samples
BOOTSTRAP = 200
RPM_TO_RAD_S = 2.0 * math.pi / 60.0
BATTERY_HELD_OUT = ("jana10", "jana11")  # the held-out flights that judge the battery's sag
BAND = f"rad/s^2 {ANG_ACC_HIGHPASS_HZ:g}-{ANG_ACC_BAND_HZ:g}Hz"  # angular accelerations are fitted in this band


@dataclasses.dataclass(frozen=True)
class Estimate:
    """One identified quantity.

    | field | meaning |
    |---|---|
    | ``name``, ``unit`` | e.g. ``k_force``, ``N/(rad/s)^2`` |
    | ``value`` | the pooled fit |
    | ``residual``, ``residual_unit`` | RMS of the fit's residual, in the fitted quantity's unit |
    | ``uncertainty`` | standard deviation across flights (or bootstrap resamples) |
    | ``data`` | what it was fitted on |
    """

    name: str
    value: float
    unit: str
    residual: float
    residual_unit: str
    uncertainty: float
    data: str


@dataclasses.dataclass
class Identification:
    """The identified set: :meth:`params` for ``QuadParams``, :meth:`model` for validation, :attr:`table`."""

    estimates: dict[str, Estimate]
    pwm_curve: tuple[float, float, float]
    motor_trims: tuple[float, float, float, float]
    stand_linear: tuple[float, float] | None
    sources: list[str]
    notes: list[str]
    battery: Battery | None = None  #: the battery under load (None: the stand has no current readings)

    def __getitem__(self, name: str) -> float:
        return self.estimates[name].value

    def params(self, source: str = "identified cf21") -> QuadParams:
        """The :class:`QuadParams` part (drag, delays, biases and trims have no field there)."""
        return params_from_mapping(self.yaml_mapping(), source=source)

    def yaml_mapping(self) -> dict[str, object]:
        return {
            "mass": MASS_KG,
            "arm_length": ARM_LENGTH_M,
            "g": G_M_S2,
            "k_force": self["k_force"],
            "k_torque": self["k_torque"],
            "omega_min": 0.0,
            "omega_max": self["omega_max"],
            "motor_tau_up_s": self["motor_tau_up_s"],
            "motor_tau_down_s": self["motor_tau_down_s"],
            "layout": "x",
            "inertia": [self["I_xx"], self["I_yy"], self["I_zz"]],
            "pwm_curve": list(self.pwm_curve),
            **({} if self.battery is None else {"battery": self.battery._asdict()}),
        }

    def model(self, name: str = "cf21", full: bool = True) -> RigidModel:
        """The validation model; ``full`` adds what ``QuadParams`` cannot hold (drag, biases, delay)."""
        extra: dict[str, object] = {}
        if full:
            extra = {
                "drag_B_N_s_m": (self["drag_xy"], self["drag_xy"], self["drag_z"]),
                "alpha_bias_rad_s2": (self["alpha_bias_x"], self["alpha_bias_y"], self["alpha_bias_z"]),
                "delay_s": self["imu_delay_s"],
                "delay_yaw_s": self["imu_delay_yaw_s"],
                "rotor_inertia_kg_m2": self["rotor_inertia"],
            }
        return RigidModel(
            name=name,
            mass_kg=MASS_KG,
            arm_d_m=ARM_LENGTH_M / math.sqrt(2.0),
            thrust_coef=(0.0, 0.0, self["k_force"]),
            yaw_coef=(0.0, 0.0, self["k_torque"]),
            inertia_kg_m2=(self["I_xx"], self["I_yy"], self["I_zz"]),
            g_m_s2=G_M_S2,
            **extra,  # type: ignore[arg-type]
        )

    def table(self) -> str:
        """The estimates as a fixed-width table."""
        lines = [f"{'parameter':<18} {'value':>12} {'unit':<14} {'residual (RMS)':>22} {'uncertainty':>12}  data"]
        for e in self.estimates.values():
            residual = f"{e.residual:.4g} {e.residual_unit}" if np.isfinite(e.residual) else "-"
            unc = f"{e.uncertainty:.3g}" if np.isfinite(e.uncertainty) else "-"
            lines.append(f"{e.name:<18} {e.value:>12.5g} {e.unit:<14} {residual:>22} {unc:>12}  {e.data}")
        c0, c1, c2 = self.pwm_curve
        lines.append(f"PWM curve (stand): w_rad_s = {c0:.5g} + {c1:.5g} V_m + {c2:.5g} V_m^2, V_m = pwm/65535*vbat_V")
        lines.append("motor trims s_i (flight speed / stand curve): " + ", ".join(f"{s:.4f}" for s in self.motor_trims))
        lines += self.notes
        return "\n".join(lines)

    def yaml_text(self) -> str:
        """YAML for the project's ``load_params``, with a header naming the sources."""
        lines = ["# Crazyflie 2.1 (34.7 g, RPM and micro-SD decks) identified by quadcopter_env.real.identify."]
        lines += [f"# source: {s}" for s in self.sources]
        lines.append("# Identified but not QuadParams fields (for reference):")
        for key in ("k_stand", "drag_xy", "drag_z", "motor_delay_s", "imu_delay_s", "imu_delay_yaw_s", "rotor_inertia"):
            e = self.estimates[key]
            lines.append(f"#   {key}: {e.value:.6g} {e.unit} (+- {e.uncertainty:.3g})")
        if "battery_resistance_stand_ohm" in self.estimates:
            e = self.estimates["battery_resistance_stand_ohm"]
            lines.append(
                f"#   battery_resistance_stand_ohm: {e.value:.6g} {e.unit} (+- {e.uncertainty:.3g}; the stand's own)"
            )
        lines.append("#   motor trims M1..M4: " + ", ".join(f"{s:.5f}" for s in self.motor_trims))
        mapping = self.yaml_mapping()
        for key, value in mapping.items():
            if isinstance(value, dict):
                lines.append(f"{key}:  # battery_voltage_v='sag' of action='pwm': unit +- spread (fit RMS)")
                for field, number in value.items():
                    e = self.estimates.get(f"battery_{field}")
                    unc = f"+- {e.uncertainty:.3g}" if e is not None and np.isfinite(e.uncertainty) else "+- -"
                    fit = f" ({e.residual:.3g} {e.residual_unit})" if e is not None else ""
                    lines.append(f"  {field}: {number:.6e}  # {e.unit if e else ''} {unc}{fit}")
                continue
            if isinstance(value, list):
                text = "[" + ", ".join(f"{v:.6e}" for v in value) + "]"
            elif isinstance(value, str):
                text = value
            else:
                text = f"{value:.6e}"
            unc = self.estimates[key].uncertainty if key in self.estimates else float("nan")
            note = f"  # +- {unc:.3g}" if np.isfinite(unc) else ""
            if key == "pwm_curve":
                note = "  # w_rad_s = c0 + c1 V_m + c2 V_m^2, V_m = pwm/65535*vbat_V"
            lines.append(f"{key}: {text}{note}")
        return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------------- stand
def _lstsq(A: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    coef = np.linalg.lstsq(A, y, rcond=None)[0]
    return coef, float(np.sqrt(np.mean((y - A @ coef) ** 2)))


def _bootstrap_std(A: np.ndarray, y: np.ndarray, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    draws = []
    for _ in range(BOOTSTRAP):
        idx = rng.integers(0, y.size, y.size)
        draws.append(np.linalg.lstsq(A[idx], y[idx], rcond=None)[0])
    return np.std(draws, axis=0)


def stand_rows(stand: ThrustStand) -> np.ndarray:
    """Rows with the motors commanded and all four turning."""
    return (stand.pwm > 0) & np.all(stand.rotor_speed_rad_s > 0, axis=1)


def fit_stand_thrust(stand: ThrustStand) -> tuple[Estimate, tuple[float, float] | None, str]:
    """``k`` of ``F_total = k sum w^2``; the linear-term fit when it lowers the RMS by 10 %, and a note."""
    on = stand_rows(stand)
    w = stand.rotor_speed_rad_s[on]
    A = np.sum(w**2, axis=1)[:, None]
    y = stand.thrust_total_N[on]
    coef, rms = _lstsq(A, y)
    A2 = np.column_stack([A[:, 0], np.sum(w, axis=1)])
    coef2, rms2 = _lstsq(A2, y)
    keep_linear = rms2 < (1.0 - LINEAR_TERM_GAIN) * rms
    note = (
        f"stand: F = k w^2 RMS {rms:.4g} N; with a linear term ({coef2[0]:.4g} w^2 + {coef2[1]:.3g} w per motor) "
        f"RMS {rms2:.4g} N: {'kept' if keep_linear else 'not needed (< 10 % better)'}"
    )
    est = Estimate("k_stand", float(coef[0]), "N/(rad/s)^2", rms, "N", float(_bootstrap_std(A, y)[0]), "stand")
    return est, ((float(coef2[0]), float(coef2[1])) if keep_linear else None), note


def pwm_features(pwm: np.ndarray, vbat_V: np.ndarray) -> np.ndarray:
    vm = np.asarray(pwm) / PWM_FULL * np.asarray(vbat_V)
    return np.stack([np.ones_like(vm), vm, vm * vm], axis=-1)


def pwm_curve_rad_s(curve: tuple[float, float, float], pwm: np.ndarray, vbat_V: np.ndarray) -> np.ndarray:
    """Steady rotor speed (rad/s) of a PWM command at a battery voltage."""
    return pwm_features(pwm, vbat_V) @ np.asarray(curve)


PWM_FIT_MIN_RPM = 5000.0  # below it the brushed motors stall near their start-up PWM: not the flown range


def fit_stand_pwm(stand: ThrustStand) -> tuple[tuple[float, float, float], Estimate, np.ndarray]:
    """The PWM curve of the four motors' mean speed (rows above :data:`PWM_FIT_MIN_RPM`); its RMS estimate
    row and the per-motor stand ratios."""
    on = stand_rows(stand) & (stand.rotor_speed_rad_s.mean(axis=1) >= PWM_FIT_MIN_RPM * RPM_TO_RAD_S)
    A = pwm_features(stand.pwm[on], stand.vbat_V[on])
    w = stand.rotor_speed_rad_s[on]
    coef, rms = _lstsq(A, w.mean(axis=1))
    spread = _bootstrap_std(A, w.mean(axis=1))
    ratios = np.mean(w / (A @ coef)[:, None], axis=0)
    curve = (float(coef[0]), float(coef[1]), float(coef[2]))
    return curve, Estimate("pwm_c1", curve[1], "rad/s/V", rms, "rad/s", float(spread[1]), "stand, >= 5000 rpm"), ratios


# ----------------------------------------------------------------------------------------------- motor lag
@numba.njit(cache=False)
def lag_simulate(x: np.ndarray, dt_s: np.ndarray, tau_up_s: float, tau_down_s: float, delay_n: int) -> np.ndarray:
    """First-order response to ``x`` delayed by ``delay_n`` samples, up and down time constants; starts at x[0]."""
    n = x.size
    out = np.empty(n)
    w = x[0]
    for k in range(n):
        out[k] = w
        j = k - delay_n
        target = x[j] if j >= 0 else x[0]
        tau = tau_up_s if target > w else tau_down_s
        w += (1.0 - math.exp(-dt_s[k] / tau)) * (target - w)
    return out


def _steps(f: Flight) -> np.ndarray:
    return np.append(np.diff(f.time_s), f.dt_s)


def _lag_residuals(flights: list[Flight], curve, tau_up, tau_down, delay_n, trims=None):
    """Sum of squares, count, and per (flight, motor) scale of the lag model on the valid samples."""
    sse, count, scales = 0.0, 0, np.full((len(flights), 4), np.nan)
    for i, f in enumerate(flights):
        dt = _steps(f)
        for j in range(4):
            valid = f.rotor_valid[:, j]
            if not np.any(valid):
                continue
            sim = lag_simulate(pwm_curve_rad_s(curve, f.pwm[:, j], f.vbat_V), dt, tau_up, tau_down, delay_n)
            meas = f.rotor_rad_s[valid, j]
            s = trims[j] if trims is not None else float(meas @ sim[valid] / (sim[valid] @ sim[valid]))
            scales[i, j] = s
            sse += float(np.sum((meas - s * sim[valid]) ** 2))
            count += int(valid.sum())
    return sse, count, scales


def _fit_lag(flights: list[Flight], curve, delay_n: int) -> tuple[float, float, float]:
    def cost(log_tau: np.ndarray) -> float:
        sse, count, _ = _lag_residuals(flights, curve, math.exp(log_tau[0]), math.exp(log_tau[1]), delay_n)
        return sse / max(count, 1)

    res = minimize(cost, np.log([0.05, 0.05]), method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-3})
    return math.exp(res.x[0]), math.exp(res.x[1]), math.sqrt(res.fun)


def fit_motor_lag(flights: list[Flight], curve) -> dict[str, object]:
    """Time constants, delay and per-motor trims on the flights whose battery voltage was logged."""
    usable = [f for f in flights if f.vbat_logged]
    if not usable:
        raise UsdLogError("motor lag: no flight logs the battery voltage (pm.vbatMV); the PWM curve needs it")
    dt = float(np.median([f.dt_s for f in usable]))

    def best_delay(fl: list[Flight]) -> tuple[int, float, float, float]:
        best = None
        for delay_s in DELAYS_S:  # the RMS is unimodal in the delay: stop at the first rise
            n = round(float(delay_s) / dt)
            up, down, rms = _fit_lag(fl, curve, n)
            if best is not None and rms >= best[3]:
                break
            best = (n, up, down, rms)
        return best

    n, up, down, rms = best_delay(usable)
    per_flight = np.array([_fit_lag([f], curve, n)[:2] for f in usable])
    delay_per_flight = [best_delay([f])[0] * dt for f in usable]
    _, _, scales = _lag_residuals(usable, curve, up, down, n)
    return {
        "delay_n": n,
        "delay_s": n * dt,
        "tau_up": up,
        "tau_down": down,
        "rms": rms,
        "tau_spread": np.std(per_flight, axis=0),
        "delay_spread": float(np.std(delay_per_flight)),
        "trims": tuple(float(v) for v in np.nanmean(scales, axis=0)),
        "trim_spread": np.nanstd(scales, axis=0),
        "names": ", ".join(f.name for f in usable),
    }


def estimate_vbat(f: Flight, curve, lag: dict) -> float:
    """A constant battery voltage (V) explaining the valid motors' speeds, for a flight that did not log it."""
    dt = _steps(f)

    def cost(v: float) -> float:
        sse = 0.0
        for j in range(4):
            valid = f.rotor_valid[:, j]
            if np.any(valid):
                x = pwm_curve_rad_s(curve, f.pwm[:, j], np.full(f.n, v))
                sim = lag["trims"][j] * lag_simulate(x, dt, lag["tau_up"], lag["tau_down"], lag["delay_n"])
                sse += float(np.sum((f.rotor_rad_s[valid, j] - sim[valid]) ** 2))
        return sse

    return float(minimize_scalar(cost, bounds=(2.8, 4.4), method="bounded").x)


def impute_rotors(flights: list[Flight], curve, lag: dict) -> dict[str, float]:
    """Replace invalid rotor readings (in place) by the motor model's speed from PWM; the voltages used."""
    used = {}
    for f in flights:
        bad = ~f.rotor_valid
        if not np.any(bad):
            continue
        vbat = f.vbat_V if f.vbat_logged else np.full(f.n, estimate_vbat(f, curve, lag))
        if not f.vbat_logged:
            used[f.name] = float(vbat[0])
        dt = _steps(f)
        for j in np.flatnonzero(bad.any(axis=0)):
            x = pwm_curve_rad_s(curve, f.pwm[:, j], vbat)
            sim = lag["trims"][j] * lag_simulate(x, dt, lag["tau_up"], lag["tau_down"], lag["delay_n"])
            f.rotor_rad_s[bad[:, j], j] = sim[bad[:, j]]
        f.imputed_M = tuple(int(j) + 1 for j in np.flatnonzero(bad.mean(axis=0) > 0.5))
    return used


# ---------------------------------------------------------------------------------------------- flight fits
def shifted(a: np.ndarray, n: int) -> np.ndarray:
    """``a`` delayed by ``n`` samples (the first ``n`` rows repeat row 0)."""
    return a if n == 0 else np.concatenate([np.repeat(a[:1], n, axis=0), a[:-n]], axis=0)


def _fit_mask(f: Flight, n: int) -> np.ndarray:
    return f.smooth & shifted(f.all_measured, n) & f.all_measured


def rotor_acc_rad_s2(f: Flight, rotors_rad_s: np.ndarray) -> np.ndarray:
    """(n, 4) rotor angular accelerations: the Savitzky-Golay derivative of the rotor speeds."""
    return savgol_filter(rotors_rad_s, SAVGOL_WINDOW, SAVGOL_ORDER, deriv=1, delta=f.dt_s, axis=0)


def fit_rotation(flights: list[Flight], k_force: float, prior: QuadParams) -> dict[str, object]:
    """Roll and pitch gains ``d k / I`` and the yaw gains ``k_tau / I_zz`` (rotor drag) and ``J_r / I_zz``
    (the reaction to the rotors' angular acceleration), biases, and the rotor-to-IMU shifts (roll/pitch, yaw)."""
    ratio = np.asarray(prior.inertia_diag) / prior.inertia_diag[0]
    d = ARM_LENGTH_M / math.sqrt(2.0)

    def regress(fl: list[Flight], n: int, axis: int):
        """``(coef, bias, rms, r2)``: gains from the band-passed signals (slow unmodelled torque drifts
        dominate below the band), the bias from the low-passed ones; rms and r2 in the band."""
        mix = (ROLL, PITCH, YAW)[axis]
        X, Y, X_lp, Y_lp = [], [], [], []
        for f in fl:
            m = _fit_mask(f, n)
            g = f.gyro_B_rad_s
            gyroscopic = np.cross(g, ratio * g)[:, axis] / ratio[axis]  # (w x I w) / I_axis, prior ratios
            w = shifted(f.rotor_rad_s, n)
            if axis < 2:
                u = (k_force * w**2 @ mix)[:, None]
            else:
                u = np.column_stack([w**2 @ mix, rotor_acc_rad_s2(f, w) @ mix])
            y = f.ang_acc_B_rad_s2[:, axis] + gyroscopic
            X.append(f.bandpass(u)[m])  # filtered alike: the regression stays linear
            Y.append(f.bandpass(y)[m])
            X_lp.append(f.lowpass(u)[m])
            Y_lp.append(f.lowpass(y)[m])
        y = np.concatenate(Y)
        coef, rms = _lstsq(np.concatenate(X), y)
        bias = float(np.mean(np.concatenate(Y_lp) - np.concatenate(X_lp) @ coef))
        return coef, bias, rms, 1.0 - rms**2 / np.var(y)

    shift = max(IMU_SHIFTS, key=lambda n: regress(flights, n, 0)[3] + regress(flights, n, 1)[3])
    shift_yaw = max(IMU_SHIFTS, key=lambda n: regress(flights, n, 2)[3])
    shifts = (shift, shift, shift_yaw)
    shift_f = [max(IMU_SHIFTS, key=lambda n, f=f: regress([f], n, 0)[3] + regress([f], n, 1)[3]) for f in flights]
    shift_yaw_f = [max(IMU_SHIFTS, key=lambda n, f=f: regress([f], n, 2)[3]) for f in flights]
    pooled = [regress(flights, shifts[a], a) for a in range(3)]
    per = [[regress([f], shifts[a], a) for a in range(3)] for f in flights]
    I_xx, I_yy = d / pooled[0][0][0], d / pooled[1][0][0]
    I_zz = ratio[2] * I_xx
    I_xx_f = np.array([d / p[0][0][0] for p in per])
    I_yy_f = np.array([d / p[1][0][0] for p in per])
    yaw_f = np.array([p[2][0] for p in per])  # (flights, 2)
    return {
        "shift": shift,
        "shift_yaw": shift_yaw,
        "shift_spread": float(np.std(shift_f)),
        "shift_yaw_spread": float(np.std(shift_yaw_f)),
        "I_xx": (I_xx, pooled[0][2], float(np.std(I_xx_f))),
        "I_yy": (I_yy, pooled[1][2], float(np.std(I_yy_f))),
        "I_zz": I_zz,
        "I_zz_spread": float(ratio[2] * np.std(I_xx_f)),
        "yaw_drag_gain": (pooled[2][0][0], pooled[2][2], float(np.std(yaw_f[:, 0]))),
        "k_torque": (pooled[2][0][0] * I_zz, pooled[2][2], float(np.std(yaw_f[:, 0] * ratio[2] * I_xx_f))),
        "rotor_inertia": (pooled[2][0][1] * I_zz, pooled[2][2], float(np.std(yaw_f[:, 1] * ratio[2] * I_xx_f))),
        "bias": [(pooled[a][1], pooled[a][2], float(np.std([p[a][1] for p in per]))) for a in range(3)],
        "r2": [p[3] for p in pooled],
    }


def fit_flight_thrust(flights: list[Flight], n: int, imputed_ok: bool = False) -> dict[str, object]:
    """``m acc_z = k sum w^2 - d_z v_z`` (body z), pooled and per flight; ``imputed_ok`` also takes samples
    whose failed rotor readings :func:`impute_rotors` replaced."""

    def regress(fl: list[Flight]):
        X, Y = [], []
        for f in fl:
            m = f.smooth if imputed_ok else _fit_mask(f, n)
            X.append(np.column_stack([np.sum(shifted(f.rotor_rad_s, n)[m] ** 2, axis=1), -f.vel_B_m_s[m][:, 2]]))
            Y.append(MASS_KG * f.acc_B_m_s2[m][:, 2])
        return _lstsq(np.concatenate(X), np.concatenate(Y))

    (k, dz), rms = regress(flights)
    per = np.array([regress([f])[0] for f in flights])
    return {"k": k, "d_z": dz, "rms_m_s2": rms / MASS_KG, "spread": np.std(per, axis=0)}


def fit_drag(flights: list[Flight]) -> dict[str, object]:
    """``m acc_xy = -d v_xy`` in the body frame (rotor speeds not needed: every sample of every flight)."""

    def regress(fl: list[Flight]):
        X = np.concatenate([-f.vel_B_m_s[f.smooth][:, :2].reshape(-1) for f in fl])
        Y = np.concatenate([MASS_KG * f.acc_B_m_s2[f.smooth][:, :2].reshape(-1) for f in fl])
        return _lstsq(X[:, None], Y)

    (d,), rms = regress(flights)
    per = [regress([f])[0][0] for f in flights]
    return {"d": d, "rms_m_s2": rms / MASS_KG, "spread": float(np.std(per))}


# -------------------------------------------------------------------------------------------------- driver
def data_commit(data_dir: Path) -> str:
    """The clone's HEAD commit, or a note that it is not a git clone."""
    try:
        out = subprocess.run(["git", "-C", str(data_dir), "rev-parse", "HEAD"], capture_output=True, text=True)
    except OSError:
        return "unknown (git not found)"
    return out.stdout.strip() if out.returncode == 0 else "unknown (not a git clone)"


def identify(
    data_dir: str | Path,
    flights: tuple[str, ...] = FIT_FLIGHTS,
    commit: str | None = None,
    prior: QuadParams = PRESETS["cf2x"],
) -> tuple[Identification, dict[str, object]]:
    """Fit every parameter on the stand and ``flights``; returns the identification and the motor model
    (PWM curve, lag, trims) that :func:`impute_rotors` needs for other flights."""
    data_dir = Path(data_dir)
    stand = read_thrust_stand(data_dir / STAND_CSV)
    logs = load_flights(data_dir, flights)
    battery_rows, battery_notes, battery = (), [], None
    present = tuple(n for n in BATTERY_HELD_OUT if (data_dir / FLIGHTS_DIR / n).is_file())
    try:
        fitted = fit_battery(stand, logs, load_flights(data_dir, present) if present else [])
        battery_rows, battery_notes, battery = fitted.rows, list(fitted.notes), fitted.battery
    except ValueError as err:  # no current readings or no usable flight: the rest stands without a battery
        battery_notes.append(f"battery: not identified ({err})")
    k_stand, linear, thrust_note = fit_stand_thrust(stand)
    curve, pwm_est, stand_ratios = fit_stand_pwm(stand)
    lag = fit_motor_lag(logs, curve)
    vbat_est = impute_rotors(logs, curve, lag)
    # The thrust fit takes the imputed M1 too (its steady speed matters there, checked on jana10/11); the
    # rotation fit only flights with four measured speeds (it differentiates them).
    measured = [f for f in logs if np.mean(f.all_measured) > 0.5]
    rot_first = fit_rotation(measured, k_stand.value, prior)
    thrust = fit_flight_thrust(logs, rot_first["shift"], imputed_ok=True)
    rot = fit_rotation(measured, thrust["k"], prior)
    drag = fit_drag(logs)
    dt = float(np.median([f.dt_s for f in logs]))
    names_all = ", ".join(f.name for f in logs)
    names_meas = ", ".join(f.name for f in measured)
    omega_max = float(max(lag["trims"]) * pwm_curve_rad_s(curve, PWM_FULL, VBAT_NOMINAL_V))
    E = Estimate
    est = {
        "k_stand": k_stand,
        "k_force": E(
            "k_force", thrust["k"], "N/(rad/s)^2", thrust["rms_m_s2"], "m/s^2", thrust["spread"][0], names_all
        ),
        "drag_z": E("drag_z", thrust["d_z"], "N/(m/s)", thrust["rms_m_s2"], "m/s^2", thrust["spread"][1], names_all),
        "drag_xy": E("drag_xy", drag["d"], "N/(m/s)", drag["rms_m_s2"], "m/s^2", drag["spread"], names_all),
        "pwm_c1": pwm_est,
        "motor_tau_up_s": E(
            "motor_tau_up_s", lag["tau_up"], "s", lag["rms"], "rad/s", lag["tau_spread"][0], lag["names"]
        ),
        "motor_tau_down_s": E(
            "motor_tau_down_s", lag["tau_down"], "s", lag["rms"], "rad/s", lag["tau_spread"][1], lag["names"]
        ),
        "motor_delay_s": E(
            "motor_delay_s", lag["delay_s"], "s", lag["rms"], "rad/s", lag["delay_spread"], lag["names"]
        ),
        "imu_delay_s": E(
            "imu_delay_s",
            rot["shift"] * dt,
            "s",
            rot["r2"][0],
            "R^2 roll",
            rot["shift_spread"] * dt,
            f"{names_meas} (grid {dt * 1e3:.3g} ms)",
        ),
        "I_xx": E("I_xx", rot["I_xx"][0], "kg m^2", rot["I_xx"][1], BAND, rot["I_xx"][2], names_meas),
        "I_yy": E("I_yy", rot["I_yy"][0], "kg m^2", rot["I_yy"][1], BAND, rot["I_yy"][2], names_meas),
        "k_torque_over_I_zz": E(
            "k_torque/I_zz",
            rot["yaw_drag_gain"][0],
            "1/rad",
            rot["yaw_drag_gain"][1],
            BAND,
            rot["yaw_drag_gain"][2],
            names_meas,
        ),
        "I_zz": E(
            "I_zz", rot["I_zz"], "kg m^2", math.nan, "", rot["I_zz_spread"], "I_xx x cf2x I_zz/I_xx (not identifiable)"
        ),
        "k_torque": E(
            "k_torque",
            rot["k_torque"][0],
            "N m/(rad/s)^2",
            rot["k_torque"][1],
            BAND,
            rot["k_torque"][2],
            names_meas,
        ),
        "rotor_inertia": E(
            "rotor_inertia",
            rot["rotor_inertia"][0],
            "kg m^2",
            rot["rotor_inertia"][1],
            BAND,
            rot["rotor_inertia"][2],
            names_meas,
        ),
        "imu_delay_yaw_s": E(
            "imu_delay_yaw_s",
            rot["shift_yaw"] * dt,
            "s",
            rot["r2"][2],
            "R^2 yaw",
            rot["shift_yaw_spread"] * dt,
            f"{names_meas} (yaw fit)",
        ),
        "omega_max": E(
            "omega_max",
            omega_max,
            "rad/s",
            math.nan,
            "",
            float(np.max(lag["trim_spread"]) * pwm_curve_rad_s(curve, PWM_FULL, VBAT_NOMINAL_V)),
            "PWM curve x max trim at 65535, 3.7 V",
        ),
    }
    for a, axis in enumerate("xyz"):
        b = rot["bias"][a]
        est[f"alpha_bias_{axis}"] = E(f"alpha_bias_{axis}", b[0], "rad/s^2", b[1], BAND, b[2], names_meas)
    for row in battery_rows:
        est[row[0]] = E(*row)
    notes = [thrust_note, *battery_notes]
    notes.append(
        "stand per-motor speed / curve: "
        + ", ".join(f"{r:.4f}" for r in stand_ratios)
        + f"; roll/pitch/yaw fit R^2: {', '.join(f'{r:.3f}' for r in rot['r2'])}"
    )
    for f in logs:
        if f.imputed_M:
            v = f" at an estimated {vbat_est[f.name]:.3f} V" if f.name in vbat_est else ""
            notes.append(f"{f.name}: M{','.join(map(str, f.imputed_M))} rpm sensor unusable, speed from PWM{v}")
    commit = commit or data_commit(data_dir)
    sources = [
        f"IMRCLab/crazyflie-data-collection commit {commit}",
        f"  {STAND_CSV.as_posix()}",
        "  brushed_flights/data/" + " ".join(f.name for f in logs) + " (mass 34.7 g from brushed_flights/README.md)",
        "  I_zz/I_xx: quadcopter_env cf2x preset (Foerster 2015); arm_length: Bitcraze firmware ARM_LENGTH",
    ]
    motor_model = {"curve": curve, "lag": lag}
    return Identification(est, curve, lag["trims"], linear, sources, notes, battery), motor_model


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m quadcopter_env.real.identify", description=__doc__.split("\n")[0])
    parser.add_argument("--data", required=True, help="clone of IMRCLab/crazyflie-data-collection")
    parser.add_argument("--out", help="write the identified parameters as YAML here")
    parser.add_argument("--data-commit", help="the data's commit, when --data is not a git clone")
    args = parser.parse_args(argv)
    try:
        ident, _ = identify(args.data, commit=args.data_commit)
        text = ident.yaml_text()
        if args.out:
            Path(args.out).write_text(text)
    except (UsdLogError, ThrustStandError, ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(ident.table())
    if args.out:
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
