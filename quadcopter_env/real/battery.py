"""Identify the Crazyflie 2.1's battery under load: the :class:`~quadcopter_env.physics.params.Battery` of cf21.

The model (what ``action="pwm"`` with ``battery_voltage_v="sag"`` simulates; duties ``d_j = pwm_j / 65535``):

| quantity | model | fitted on |
|---|---|---|
| current ``I`` (A) | ``I_0 + sum_j (a1 d_j + a2 d_j^2)`` | the stand's ``i[A]`` against its PWM |
| loaded voltage ``V`` (V) | ``V_oc - R I_f``, ``I_f``: ``I`` through a lag ``lag_s`` | the flights' band-passed vbat |
| open-circuit ``V_oc`` (V) | ``dV_oc/dt = -I / C``, ``V_oc(0)`` per flight | the flights' ``V + R I_f`` vs charge |

The band (above :data:`SAG_HIGHPASS_HZ`) holds the sag apart from the slow drift (the discharge, and the
controller raising its PWMs as the battery drains).
The current is the stand's: the flights log no current, so their sag is against the current the stand's fit
gives for their PWMs. The lag is kept only if it lowers the band's RMS by :data:`LAG_GAIN` (else 0); the stand's
own ``vbat = V_0 - R I - (charge) / C'`` (rows without time stamps: the charge is in A per row) gives a second
resistance, of the stand's battery, as a check. A flight is used if it logs the voltage (``vbat_logged``) and its
PWMs drive its measured rotor speeds (correlation of at least :data:`PWM_ROTOR_MIN_CORRELATION`); the others are
named in the notes. Uncertainties: the standard deviation across flights (200 bootstrap resamples for the stand).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.signal import butter, filtfilt, lfilter

from quadcopter_env.physics.params import Battery
from quadcopter_env.real.flight import Flight
from quadcopter_env.real.thrust_stand import ThrustStand

PWM_FULL = 65535.0
SAG_HIGHPASS_HZ = 0.5  # the sag is fitted above it: the drift (discharge, and the controller raising PWM) below
LAG_GRID_S = np.arange(0.0, 0.1001, 0.005)  # first-order lag candidates of the voltage behind the current
LAG_GAIN = 0.10  # a lag is kept only if it lowers the band's RMS by this fraction
PWM_ROTOR_MIN_CORRELATION = 0.3  # a flight whose PWMs do not drive its rotor speeds says nothing of their current
START_S = 0.1  # a held-out flight's open-circuit voltage: from its first START_S seconds
BOOTSTRAP = 200


@dataclasses.dataclass(frozen=True)
class BatteryFit:
    """The identified battery.

    | field | meaning |
    |---|---|
    | ``battery`` | the :class:`~quadcopter_env.physics.params.Battery` (``open_circuit_v``: the flights' mean start) |
    | ``rows`` | per constant: ``(name, value, unit, residual, residual unit, uncertainty, data)`` |
    | ``held_out`` | per held-out flight: ``(name, RMSE of the sag model, RMSE of a constant first voltage)`` (V) |
    | ``notes`` | the flights left out and why, the lag's test, the held-out check |
    """

    battery: Battery
    rows: tuple[tuple[str, float, str, float, str, float, str], ...]
    held_out: tuple[tuple[str, float, float], ...]
    notes: tuple[str, ...]


def duties(pwm: np.ndarray) -> np.ndarray:
    """``pwm / 65535``: the duty of each command."""
    return np.asarray(pwm, dtype=np.float64) / PWM_FULL


def current_features(duty: np.ndarray) -> np.ndarray:
    """``(n, 3)``: ``1, sum_j d_j, sum_j d_j^2`` of the duties ``(n, 4)`` (the current model's regressors)."""
    return np.column_stack([np.ones(duty.shape[0]), duty.sum(axis=1), (duty * duty).sum(axis=1)])


def lagged(x: np.ndarray, dt_s: float, lag_s: float) -> np.ndarray:
    """``x`` through the first-order lag ``y_k = x_k + exp(-dt/lag) (y_{k-1} - x_k)``, from ``y_0 = x_0``; as the
    env's battery steps (:mod:`quadcopter_env.actuators.pwm`)."""
    if lag_s <= 0:
        return np.asarray(x, dtype=np.float64)
    decay = math.exp(-dt_s / lag_s)
    y, _ = lfilter([1.0 - decay], [1.0, -decay], x, zi=[decay * x[0]])
    return y


def charge_drawn(current_A: np.ndarray, dt_s: float) -> np.ndarray:
    """``(n,)`` A s drawn before each sample (0 at the first): the env's discharge follows the step's current."""
    return np.concatenate([[0.0], np.cumsum(current_A[:-1]) * dt_s])


def _lstsq(A: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    coef = np.linalg.lstsq(A, y, rcond=None)[0]
    return coef, float(np.sqrt(np.mean((y - A @ coef) ** 2)))


def _bootstrap_std(A: np.ndarray, y: np.ndarray, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    draws = [np.linalg.lstsq(A[i], y[i], rcond=None)[0] for i in rng.integers(0, y.size, (BOOTSTRAP, y.size))]
    return np.std(draws, axis=0)


def fit_current(stand: ThrustStand) -> tuple[tuple[float, float, float], float, np.ndarray]:
    """``(I_0, a1, a2)`` of the stand's current against its PWM (every motor at the same duty), the RMS (A) and
    the bootstrap standard deviations; ``ValueError`` if the stand has no current column."""
    if stand.current_A is None or not np.any(stand.current_A > 0):
        raise ValueError(f"{stand.path}: no i[A] readings, so no current model for the battery")
    A = current_features(np.repeat(duties(stand.pwm)[:, None], 4, axis=1))
    coef, rms = _lstsq(A, stand.current_A)
    return (float(coef[0]), float(coef[1]), float(coef[2])), rms, _bootstrap_std(A, stand.current_A)


def fit_stand_resistance(stand: ThrustStand) -> tuple[float, float, float]:
    """The stand battery's resistance (Ohm) of ``vbat = V_0 - R i - (sum of i over the rows before) / C'``, its
    RMS (V) and bootstrap standard deviation."""
    i = stand.current_A
    A = np.column_stack([np.ones(i.size), -i, -np.concatenate([[0.0], np.cumsum(i[:-1])])])
    coef, rms = _lstsq(A, stand.vbat_V)
    return float(coef[1]), rms, float(_bootstrap_std(A, stand.vbat_V)[1])


def drives_its_rotors(f: Flight) -> float:
    """The mean over the motors with valid readings of the correlation of PWM and measured rotor speed."""
    values = []
    for j in range(4):
        valid = f.rotor_valid[:, j]
        if valid.sum() > 10 and np.ptp(f.pwm[valid, j]) > 0:
            values.append(np.corrcoef(f.pwm[valid, j], f.rotor_rad_s[valid, j])[0, 1])
    return float(np.mean(values)) if values else math.nan


def usable(flights: list[Flight]) -> tuple[list[Flight], list[str]]:
    """The flights the battery can be fitted on, and a note for each one left out."""
    kept, notes = [], []
    for f in flights:
        corr = drives_its_rotors(f)
        if not f.vbat_logged:
            notes.append(f"battery: {f.name} left out: pm.vbatMV constant at {f.vbat_V[0]:.3f} V (not logged)")
        elif not corr >= PWM_ROTOR_MIN_CORRELATION:
            notes.append(
                f"battery: {f.name} left out: its PWMs do not drive its rotor speeds (correlation {corr:.2f} < "
                f"{PWM_ROTOR_MIN_CORRELATION}), so they say nothing of its current"
            )
        else:
            kept.append(f)
    return kept, notes


def _highpass(f: Flight, x: np.ndarray) -> np.ndarray:
    b, a = butter(2, SAG_HIGHPASS_HZ / (0.5 / f.dt_s), "high")
    return filtfilt(b, a, x)


def _sag_fit(flights: list[Flight], currents: list[np.ndarray], lag_s: float) -> tuple[float, float, list[float]]:
    """``R`` of the band-passed ``V = -R I_f`` pooled, its RMS (V) and per flight."""
    X = [_highpass(f, lagged(i, f.dt_s, lag_s)) for f, i in zip(flights, currents, strict=True)]
    Y = [_highpass(f, f.vbat_V) for f in flights]
    x, y = np.concatenate(X), np.concatenate(Y)
    r = -float(x @ y / (x @ x))
    per = [-float(a @ b / (a @ a)) for a, b in zip(X, Y, strict=True)]
    return r, float(np.sqrt(np.mean((y + r * x) ** 2))), per


def _drift_fit(flights, currents, r, lag_s):
    """``(1 / C, per-flight V_oc(0), RMS V, per-flight C)`` of ``V + R I_f = V_oc(0) - Q / C`` (one ``C``)."""
    blocks, ys, per_c = [], [], []
    for k, (f, i) in enumerate(zip(flights, currents, strict=True)):
        y = f.vbat_V + r * lagged(i, f.dt_s, lag_s)
        q = charge_drawn(i, f.dt_s)
        onehot = np.zeros((f.n, len(flights)))
        onehot[:, k] = 1.0
        blocks.append(np.column_stack([onehot, -q]))
        ys.append(y)
        per_c.append(1.0 / _lstsq(np.column_stack([np.ones(f.n), -q]), y)[0][1])
    coef, rms = _lstsq(np.concatenate(blocks), np.concatenate(ys))
    return float(coef[-1]), coef[:-1], rms, per_c


def predict_vbat(battery: Battery, f: Flight, open_circuit_v: float | None = None) -> np.ndarray:
    """``(n,)`` V: the battery's loaded voltage over the flight's PWMs from the open-circuit voltage
    ``open_circuit_v`` (None: the battery's)."""
    current = battery.current_a(duties(f.pwm))
    start = battery.open_circuit_v if open_circuit_v is None else open_circuit_v
    q = charge_drawn(current, f.dt_s)
    return start - q / battery.charge_per_volt_c - battery.resistance_ohm * lagged(current, f.dt_s, battery.lag_s)


def start_voltage(battery: Battery, f: Flight) -> float:
    """The open-circuit voltage (V) at a flight's start: ``V + R I_f`` over its first :data:`START_S` seconds."""
    n = max(1, round(START_S / f.dt_s))
    current = battery.current_a(duties(f.pwm))
    i_f = lagged(current, f.dt_s, battery.lag_s)
    q = charge_drawn(current, f.dt_s)
    return float(np.mean(f.vbat_V[:n] + battery.resistance_ohm * i_f[:n] + q[:n] / battery.charge_per_volt_c))


def fit_battery(stand: ThrustStand, flights: list[Flight], held_out: list[Flight] = ()) -> BatteryFit:
    """The battery of the stand's current and the flights' voltages; ``held_out`` flights judge the sag
    (each from its own start voltage, :func:`start_voltage`). ``ValueError`` if no flight is usable."""
    (i0, a1, a2), i_rms, i_std = fit_current(stand)
    r_stand, r_stand_rms, r_stand_std = fit_stand_resistance(stand)
    fit, notes = usable(flights)
    if not fit:
        raise ValueError("battery: no flight logs pm.vbatMV with PWMs that drive its rotors")
    names = ", ".join(f.name for f in fit)
    partial = Battery(1.0, 0.0, 0.0, 1.0, i0, a1, a2)
    currents = [partial.current_a(duties(f.pwm)) for f in fit]
    r0, rms0, _ = _sag_fit(fit, currents, 0.0)
    scan = [(lag, *_sag_fit(fit, currents, float(lag))) for lag in LAG_GRID_S]
    best = min(scan, key=lambda s: s[2])
    keep = best[2] < (1.0 - LAG_GAIN) * rms0
    lag, r, rms, per_r = (float(best[0]), best[1], best[2], best[3]) if keep else (0.0, r0, rms0, scan[0][3])
    per_lag = [
        float(min(LAG_GRID_S, key=lambda x, k=k: _sag_fit([fit[k]], [currents[k]], float(x))[1]))
        for k in range(len(fit))
    ]
    notes.append(
        f"battery: band RMS (>{SAG_HIGHPASS_HZ:g} Hz) {rms0 * 1e3:.3g} mV without a lag, {best[2] * 1e3:.3g} mV with "
        f"{best[0] * 1e3:.3g} ms: {'kept' if keep else f'not kept (< {LAG_GAIN:.0%} better)'}"
    )
    inv_c, starts, drift_rms, per_c = _drift_fit(fit, currents, r, lag)
    battery = Battery(float(np.mean(starts)), r, lag, 1.0 / inv_c, i0, a1, a2)
    notes.append(
        "battery: per flight, start V_oc "
        + ", ".join(f"{f.name} {v:.3f} V" for f, v in zip(fit, starts, strict=True))
        + "; C (alone) "
        + ", ".join(f"{c:.0f}" for c in per_c)
        + " A s/V; R "
        + ", ".join(f"{x:.4f}" for x in per_r)
        + " Ohm"
    )
    checks = []
    for f in held_out:
        if not f.vbat_logged:
            notes.append(f"battery: held-out {f.name} does not log pm.vbatMV: not judged")
            continue
        predicted = predict_vbat(battery, f, start_voltage(battery, f))
        rmse = float(np.sqrt(np.mean((predicted - f.vbat_V) ** 2)))
        constant = float(np.sqrt(np.mean((f.vbat_V[0] - f.vbat_V) ** 2)))
        checks.append((f.name, rmse, constant))
        notes.append(
            f"battery: held-out {f.name}: sag model RMSE {rmse * 1e3:.3g} mV from its start voltage "
            f"{start_voltage(battery, f):.3f} V (a constant first voltage: {constant * 1e3:.3g} mV)"
        )
    stand_data = f"stand i[A], {stand.pwm.size} rows"
    rows = (
        ("battery_open_circuit_v", battery.open_circuit_v, "V", drift_rms, "V", float(np.std(starts)), names),
        ("battery_resistance_ohm", r, "Ohm", rms, f"V >{SAG_HIGHPASS_HZ:g}Hz", float(np.std(per_r)), names),
        ("battery_lag_s", lag, "s", rms, f"V >{SAG_HIGHPASS_HZ:g}Hz", float(np.std(per_lag)) if keep else 0.0, names),
        ("battery_charge_per_volt_c", battery.charge_per_volt_c, "A s/V", drift_rms, "V", float(np.std(per_c)), names),
        ("battery_idle_current_a", i0, "A", i_rms, "A", float(i_std[0]), stand_data),
        ("battery_motor_current_a", a1, "A", i_rms, "A", float(i_std[1]), stand_data),
        ("battery_motor_current2_a", a2, "A", i_rms, "A", float(i_std[2]), stand_data),
        ("battery_resistance_stand_ohm", r_stand, "Ohm", r_stand_rms, "V", r_stand_std, "stand vbat[V], i[A]"),
    )
    return BatteryFit(battery, rows, tuple(checks), tuple(notes))
