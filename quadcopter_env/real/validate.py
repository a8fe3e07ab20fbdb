"""Judge parameter sets on held-out flights: one-step predictions and open-loop drift from measured rotor speeds.

| metric | definition |
|---|---|
| ``sf_rmse`` | RMS over samples of the 3-vector error of the predicted accelerometer reading (m/s^2) |
| ``aa_rmse`` | RMS per body axis of the angular-acceleration error (rad/s^2), both sides band-passed 1-15 Hz |
| ``aa_corr`` | correlation of predicted and measured roll and pitch angular acceleration, 1-15 Hz |
| ``aa_corr_lp`` | the same in 0-15 Hz (slow torque drifts the rotor speeds do not explain included) |
| ``pos_0.1``, ``pos_0.5`` | mean position error (m) after rolling the model out 0.1 s / 0.5 s from the logged state |
| ``att_0.1``, ``att_0.5`` | the same for the attitude (rad, angle of the relative rotation) |
| ``rpm_rmse`` | ``pwm`` rows: RMS of the modelled minus the logged rotor speed (rpm), valid readings only |
| error parts | ``pwm`` rows, below the table: that error's mean per motor; the RMS of the rest below / above 1 Hz |

Each model is scored twice. ``drive="rotors"``: the logged rotor speeds drive it. ``drive="pwm"``: its own motor
model (:class:`MotorModel`, :func:`default_motors`) turns the logged PWM commands into rotor speeds, at the
flight's battery voltage (estimated from M2-M4's speeds where the log holds a constant), free-running over
the whole flight for the one-step metrics and ``rpm_rmse``, and started from the logged rotor speeds at each
rollout start for the drift.

Models: ``cf2x`` (the project's preset), ``cf21`` (identified, with drag, trims and delay), ``cf21-yaml`` (only
what the written ``QuadParams`` holds), ``cf2x_L250`` (learnsyslab/drone-models). Each flies with its own
mass. Rotor readings of a failed sensor are replaced by the identified motor model's speed from PWM.

CLI: ``python -m quadcopter_env.real.validate --data <clone of IMRCLab/crazyflie-data-collection>``.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import sys
from pathlib import Path

import numpy as np
from scipy.signal import butter, filtfilt

from quadcopter_env.actuators import crazyflie_firmware as fw
from quadcopter_env.physics.params import PRESETS, QuadParams, load_params
from quadcopter_env.real.flight import HELD_OUT_FLIGHTS, STAND_CSV, Flight, load_flights, no_gap_mask
from quadcopter_env.real.identify import (
    RPM_TO_RAD_S,
    Identification,
    estimate_vbat,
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
    drive: str = "rotors"
    rotor_rmse_rpm: float = math.nan
    rotor_parts_rpm: tuple[tuple[float, ...], float, float] | None = None
    vbat_note: str = ""


_RPM = 2.0 * math.pi / 60.0  # rad/s per rpm


@dataclasses.dataclass(frozen=True)
class MotorModel:
    """A parameter set's motors driven by PWM: each command's steady speed, and the rotor dynamics towards it.

    | field | unit | meaning |
    |---|---|---|
    | ``name`` | | the :class:`RigidModel` it drives |
    | ``curve`` | rad/s, /V, /V^2 | steady ``c0 + c1 V_m + c2 V_m^2`` (``V_m = pwm/65535*vbat``); None: the 2015 table |
    | ``k_force`` | N/(rad/s)^2 | with ``curve`` None: the steady speed ``sqrt(F / k)`` of the table's thrust ``F`` |
    | ``omega_range_rad_s`` | rad/s | steady speeds clipped to it (the model's motor range, as the ``pwm`` actuator) |
    | ``trims`` | | per-motor factors M1..M4 on the steady speed |
    | ``rise``, ``fall`` | 1/s, 1/(rad/s s) | ``(a, b)`` of ``dw/dt = a (c - w) + b (c^2 - w^2)`` for ``c > w`` / else |
    | ``delay_s`` | s | the motors answer a command this late |
    | ``source`` | | where the map and the dynamics come from |

    A command of 0 stops the motor (as the actuator and the firmware). A time constant ``tau`` is ``(1 / tau, 0)``;
    ``a = inf`` is an instant motor.
    """

    name: str
    curve: tuple[float, float, float] | None
    k_force: float
    omega_range_rad_s: tuple[float, float]
    rise: tuple[float, float]
    fall: tuple[float, float]
    trims: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    delay_s: float = 0.0
    source: str = ""

    def steady_rad_s(self, pwm: np.ndarray, vbat_V: np.ndarray) -> np.ndarray:
        """(n, 4) steady rotor speeds of the (n, 4) commands (counts) at the (n,) battery voltages (V)."""
        pwm = np.asarray(pwm, dtype=float)
        if self.curve is None:
            thrust_N = np.vectorize(fw.pwm_thrust_s, otypes=[float])(pwm)  # the actuator's own table function
            speed = np.sqrt(np.maximum(thrust_N, 0.0) / self.k_force)
        else:
            speed = pwm_curve_rad_s(self.curve, pwm, np.asarray(vbat_V, dtype=float)[:, None])
        speed = np.clip(speed * np.asarray(self.trims), *self.omega_range_rad_s)
        return np.where(pwm == 0.0, 0.0, speed)

    def _coefs(self, c: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        up = c > w
        return np.where(up, self.rise[0], self.fall[0]), np.where(up, self.rise[1], self.fall[1])

    def rate_rad_s2(self, c: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``dw/dt`` (rad/s^2) of speeds ``w`` towards the steady speeds ``c`` (0 for instant motors)."""
        a, b = self._coefs(c, w)
        with np.errstate(invalid="ignore"):
            return np.where(np.isinf(a), 0.0, a * (c - w) + b * (c * c - w * w))

    def step(self, w: np.ndarray, c: np.ndarray, dt_s: np.ndarray) -> np.ndarray:
        """Speeds after ``dt_s`` under the held steady speeds ``c``: the exact solution of the ODE (Bernoulli in
        ``e = c - w``: ``e(t) = e0 / (exp(alpha t) - b e0 (exp(alpha t) - 1) / alpha)``, ``alpha = a + 2 b c``),
        the branch (rise or fall) fixed at the step's start as in the env's motor lag."""
        a, b = self._coefs(c, w)
        dt = np.asarray(dt_s)[..., None] if np.ndim(dt_s) == np.ndim(w) - 1 else np.asarray(dt_s)
        e0 = c - w
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            alpha = a + 2.0 * b * c
            grow = np.exp(alpha * dt)
            phi = np.where(np.abs(alpha * dt) < 1e-12, dt, np.expm1(alpha * dt) / alpha)
            e = e0 / (grow - b * e0 * phi)
        return c - np.where(np.isinf(a) | ~np.isfinite(e), 0.0, e)

    def simulate(self, c: np.ndarray, dt_s: np.ndarray, w0: np.ndarray) -> np.ndarray:
        """(h + 1, ...) speeds from ``w0`` (..., 4) under ``c`` (h, ..., 4), each held over its ``dt_s`` (h, ...)."""
        out = np.empty((c.shape[0] + 1, *np.shape(w0)))
        out[0] = w0
        for k in range(c.shape[0]):
            out[k + 1] = self.step(out[k], c[k], dt_s[k])
        return out


def _lag(tau_s: float) -> tuple[float, float]:
    return (math.inf if tau_s <= 0 else 1.0 / tau_s, 0.0)


def motor_from_params(params: QuadParams, name: str) -> MotorModel:
    """The motors of ``params`` as ``action="pwm"`` drives them: its ``pwm_curve`` (or the 2015 table), its
    motor range, its time constants, no trims, no delay."""
    if params.pwm_curve is None:
        source = "2015 PWM-to-thrust table (crazyflie_firmware.PWM_TABLE) at k_force w^2"
    else:
        source = "pwm_curve (stand) at the flight's battery voltage"
    up, down = float(params.motor_tau_up_s), float(params.motor_tau_down_s)
    return MotorModel(
        name=name,
        curve=None if params.pwm_curve is None else tuple(float(v) for v in params.pwm_curve),
        k_force=float(params.k_force),
        omega_range_rad_s=(float(params.omega_min), float(params.omega_max)),
        rise=_lag(up),
        fall=_lag(down),
        source=f"{source}; motor_tau_up_s {up:g} s, motor_tau_down_s {down:g} s",
    )


def identified_motors(ident: Identification, motor_model: dict, name: str = "cf21") -> MotorModel:
    """The identified motor model (stand PWM curve, per-motor trims, time constants up and down, delay), the
    one that replaces a failed rpm sensor's readings; not clipped."""
    lag = motor_model["lag"]
    return MotorModel(
        name=name,
        curve=tuple(motor_model["curve"]),
        k_force=ident["k_force"],
        omega_range_rad_s=(0.0, math.inf),
        rise=_lag(lag["tau_up"]),
        fall=_lag(lag["tau_down"]),
        trims=tuple(lag["trims"]),
        delay_s=float(lag["delay_s"]),
        source="identified stand PWM curve with trims, tau up/down and delay",
    )


#: learnsyslab/drone-models ``[cf2x_L250]`` at :data:`DRONE_MODELS_COMMIT`: ``vmotor2rpm`` (rpm = 2968.18 +
#: 6647.95 V_motor, V_motor = pwm / 65535 * vbat as the firmware's motorsCompensateBatteryVoltage defines the motor
#: voltage, src/drivers/src/motors.c) and ``rotor_dyn_coef`` (rpm/s = 7.3556 (c - w) rising,
#: 2.4444e-4 (c^2 - w^2) falling, in rpm; its ``pwm_min = 7000`` is below every flown command).
DRONE_MODELS_CF2X_L250_MOTORS = MotorModel(
    name="cf2x_L250",
    curve=(2968.1791506049194 * _RPM, 6647.948592402306 * _RPM, 0.0),
    k_force=DRONE_MODELS_CF2X_L250.thrust_coef[2],
    omega_range_rad_s=(0.0, math.inf),
    rise=(7.355623702172756, 0.0),
    fall=(0.0, 0.00024443862952110715 / _RPM),
    source=f"learnsyslab/drone-models {DRONE_MODELS_COMMIT[:7]} params.toml [cf2x_L250] vmotor2rpm, rotor_dyn_coef",
)


def default_motors(
    ident: Identification, motor_model: dict, extra_yaml: str | Path | None = None
) -> dict[str, MotorModel]:
    """The motor model of each of :func:`default_models`, by model name."""
    motors = {
        "cf2x": motor_from_params(PRESETS["cf2x"], "cf2x"),
        "cf21": identified_motors(ident, motor_model),
        "cf21-yaml": motor_from_params(ident.params(), "cf21-yaml"),
        "cf2x_L250": DRONE_MODELS_CF2X_L250_MOTORS,
    }
    if extra_yaml is not None:
        motors[Path(extra_yaml).stem] = motor_from_params(load_params(extra_yaml), Path(extra_yaml).stem)
    return motors


@dataclasses.dataclass(frozen=True)
class PwmDrive:
    """One motor model on one flight: the steady speeds of the logged PWM and the free-running speeds.

    | field | shape | meaning |
    |---|---|---|
    | ``motor`` | | the :class:`MotorModel` |
    | ``steady_rad_s`` | (n, 4) | steady speed of each sample's command, delayed by the motor delay |
    | ``speeds_rad_s`` | (n, 4) | the motor model run from the first logged speed over the whole flight |
    | ``vbat_V`` | (n,) | the battery voltage used |
    | ``vbat_note`` | | how the voltage was obtained when the log does not hold it |
    """

    motor: MotorModel
    steady_rad_s: np.ndarray
    speeds_rad_s: np.ndarray
    vbat_V: np.ndarray
    vbat_note: str = ""


def pwm_drive(motor: MotorModel, f: Flight, vbat_V: np.ndarray, vbat_note: str = "") -> PwmDrive:
    """Run ``motor`` on the logged PWM of ``f`` at ``vbat_V`` (n,)."""
    steady = shifted(motor.steady_rad_s(f.pwm, vbat_V), round(motor.delay_s / f.dt_s))
    dt = np.diff(f.time_s)[:, None]
    speeds = motor.simulate(steady[:-1, None], dt, f.rotor_rad_s[:1])[:, 0]
    return PwmDrive(motor, steady, speeds, np.asarray(vbat_V), vbat_note)


def flight_vbat(f: Flight, motor_model: dict) -> tuple[np.ndarray, str]:
    """The logged battery voltage, or (a constant log) the one :func:`estimate_vbat` finds from the valid
    motors' speeds with the identified motor model; and a note saying which."""
    if f.vbat_logged:
        return f.vbat_V, ""
    v = estimate_vbat(f, motor_model["curve"], motor_model["lag"])
    return np.full(f.n, v), f"vbat est. {v:.3f} V"


def model_inputs(
    model: RigidModel, f: Flight, drive: PwmDrive | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rotor speeds as ``model`` sees them: ``(rotors, rotors for yaw, their rate of change)``, each delayed
    by the model's delays; the logged speeds, or with ``drive`` the motor model's (its rate from its own ODE)."""
    n, n_yaw = round(model.delay_s / f.dt_s), round(model.delay_yaw_s / f.dt_s)
    if drive is None:
        rotors_yaw = shifted(f.rotor_rad_s, n_yaw)
        return shifted(f.rotor_rad_s, n), rotors_yaw, rotor_acc_rad_s2(f, rotors_yaw)
    rate = drive.motor.rate_rad_s2(drive.steady_rad_s, drive.speeds_rad_s)
    return shifted(drive.speeds_rad_s, n), shifted(drive.speeds_rad_s, n_yaw), shifted(rate, n_yaw)


def one_step(
    model: RigidModel, f: Flight, drive: PwmDrive | None = None
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """``(sf_rmse, aa_rmse (3,), aa_corr (2,), aa_corr_lp (2,))`` of ``model`` on flight ``f`` (driven as
    :func:`model_inputs`): the angular acceleration in the 1-15 Hz band, and the roll/pitch correlation also in
    0-15 Hz."""
    rotors, rotors_yaw, rotor_acc = model_inputs(model, f, drive)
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


def rollout_starts(f: Flight, h: int, lead: int = 0) -> np.ndarray:
    """Rollout start samples every :data:`START_EVERY_S` whose ``lead`` samples before and ``h + 1`` after hold
    no gap (a gap inside a window would hold the inputs across it)."""
    ok = no_gap_mask(f.time_s, 1)
    bad_before = np.concatenate([[0], np.cumsum(~ok)])
    starts = np.arange(1, f.n - h - 1, max(1, round(START_EVERY_S / f.dt_s)))
    starts = starts[starts >= lead]
    return starts[bad_before[starts + h + 1] - bad_before[starts - lead] == 0]


def _window_speeds(drive: PwmDrive, f: Flight, starts: np.ndarray, h: int, lag: int) -> tuple[np.ndarray, np.ndarray]:
    """(h, b, 4) motor-model speeds and rates acting at steps ``starts + j`` through a delay of ``lag`` samples:
    the motor model started from the logged speed at ``starts - lag`` and run on the PWM from there."""
    idx = (starts - lag)[None, :] + np.arange(h)[:, None]
    c = drive.steady_rad_s[idx]
    w = drive.motor.simulate(c, f.time_s[idx + 1] - f.time_s[idx], f.rotor_rad_s[starts - lag])[:h]
    return w, drive.motor.rate_rad_s2(c, w)


def drift(model: RigidModel, f: Flight, horizon_s: float, drive: PwmDrive | None = None) -> tuple[float, float]:
    """Mean position (m) and attitude (rad) error after ``horizon_s`` of open-loop rollout from the logged state,
    driven by the logged rotor speeds or, with ``drive``, by its motor model from the logged speeds and PWM."""
    h = round(horizon_s / f.dt_s)
    n, n_yaw = round(model.delay_s / f.dt_s), round(model.delay_yaw_s / f.dt_s)
    starts = rollout_starts(f, h, 0 if drive is None else max(n, n_yaw))
    if starts.size == 0:
        return float("nan"), float("nan")
    steps = starts[None, :] + np.arange(h)[:, None]  # (h, b)
    dt = f.time_s[steps + 1] - f.time_s[steps]
    if drive is None:
        rotors, rotors_yaw, rotor_acc = (a[steps] for a in model_inputs(model, f))
    else:
        rotors = _window_speeds(drive, f, starts, h, n)[0]
        rotors_yaw, rotor_acc = _window_speeds(drive, f, starts, h, n_yaw)
    p, q = rollout(
        model,
        f.pos_W_m[starts],
        f.vel_W_m_s[starts],
        f.quat_WB[starts],
        f.gyro_B_rad_s[starts],
        rotors,
        dt,
        rotor_acc,
        rotors_yaw,
    )
    end = starts + h
    pos = float(np.mean(np.linalg.norm(p - f.pos_W_m[end], axis=1)))
    att = float(np.mean(attitude_error_rad(q, f.quat_WB[end])))
    return pos, att


def rotor_rmse_rpm(drive: PwmDrive, f: Flight) -> float:
    """RMS (rpm) of the free-running motor-model speed minus the logged one, over valid readings where smooth."""
    valid = f.rotor_valid & f.smooth[:, None]
    return float(np.sqrt(np.mean((drive.speeds_rad_s - f.rotor_rad_s)[valid] ** 2)) / RPM_TO_RAD_S)


ROTOR_SLOW_HZ = 1.0  # the rotor-speed error's split: slow (battery, trim drift) and fast (the motor dynamics)


def rotor_error_parts_rpm(drive: PwmDrive, f: Flight) -> tuple[tuple[float, ...], float, float]:
    """Where :func:`rotor_rmse_rpm` comes from: ``(per-motor mean error M1..M4 (nan for a motor never validly
    read), RMS below ROTOR_SLOW_HZ, RMS above it)``, the two RMS of the error less its per-motor mean (rpm)."""
    valid = f.rotor_valid & f.smooth[:, None]
    err = (drive.speeds_rad_s - f.rotor_rad_s) / RPM_TO_RAD_S
    with np.errstate(invalid="ignore"):
        mean = np.array([err[valid[:, j], j].mean() if valid[:, j].any() else np.nan for j in range(4)])
    rest = err - np.nan_to_num(mean)
    b, a = butter(2, ROTOR_SLOW_HZ / (0.5 / f.dt_s))
    slow = filtfilt(b, a, rest, axis=0)
    rms = [float(np.sqrt(np.mean(x[valid] ** 2))) for x in (slow, rest - slow)]
    return tuple(float(v) for v in mean), rms[0], rms[1]


def score(model: RigidModel, f: Flight, drive: PwmDrive | None = None) -> FlightScore:
    """``model`` on ``f``, driven by the logged rotor speeds or (``drive``) by its motor model from the PWM."""
    sf, aa, corr, corr_lp = one_step(model, f, drive)
    drifts = [drift(model, f, h, drive) for h in HORIZONS_S]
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
        drive="rotors" if drive is None else "pwm",
        rotor_rmse_rpm=math.nan if drive is None else rotor_rmse_rpm(drive, f),
        rotor_parts_rpm=None if drive is None else rotor_error_parts_rpm(drive, f),
        vbat_note="" if drive is None else drive.vbat_note,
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
    motors: dict[str, MotorModel] = dataclasses.field(default_factory=dict)

    def by(self, model: str, drive: str = "rotors") -> dict[str, FlightScore]:
        """``model``'s scores by flight, driven by the logged rotor speeds or (``drive="pwm"``) by the PWM."""
        return {s.flight: s for s in self.scores if s.model == model and s.drive == drive}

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
            f"{'flight':<7} {'model':<10} {'drive':<6} {'sf_rmse':>8} {'aa_rmse x,y,z rad/s^2':>23} {'corr x,y':>12} "
            f"{'0-15Hz x,y':>12} "
            f"{'pos@0.1':>8} {'pos@0.5':>8} {'att@0.1':>8} {'att@0.5':>8} {'rpm_rmse':>8}  note"
        )
        lines = [head]
        for s in self.scores:
            aa = ",".join(f"{v:.2f}" for v in s.aa_rmse)
            corr = ",".join(f"{v:.2f}" for v in s.aa_corr)
            corr_lp = ",".join(f"{v:.2f}" for v in s.aa_corr_lp)
            notes = [f"M{','.join(map(str, s.imputed))} speed from PWM"] if s.imputed else []
            notes += [s.vbat_note] if s.vbat_note else []
            rpm = "-" if math.isnan(s.rotor_rmse_rpm) else f"{s.rotor_rmse_rpm:.0f}"
            lines.append(
                f"{s.flight:<7} {s.model:<10} {s.drive:<6} {s.sf_rmse:>8.3f} {aa:>23} {corr:>12} {corr_lp:>12} "
                f"{s.pos_err_m[0]:>8.3f} "
                f"{s.pos_err_m[1]:>8.3f} {s.att_err_rad[0]:>8.4f} {s.att_err_rad[1]:>8.4f} {rpm:>8}  {'; '.join(notes)}"
            )
        lines.append(
            "units: sf_rmse m/s^2, pos m, att rad, rpm_rmse rpm; aa_rmse and corr x,y in 1-15 Hz; drive rotors: the "
            "logged rotor speeds, pwm: the model's motors on the logged PWM; drone-models cf2x_L250 at commit "
            + DRONE_MODELS_COMMIT
        )
        for name, motor in self.motors.items():
            lines.append(f"pwm drive of {name}: {motor.source}")
        parts = [s for s in self.scores if s.rotor_parts_rpm is not None]
        if parts:
            lines.append(
                f"pwm rows' rotor-speed error (rpm, modelled - logged): the mean per motor, then the RMS of the "
                f"rest below and above {ROTOR_SLOW_HZ:g} Hz"
            )
            for s in parts:
                mean, slow, fast = s.rotor_parts_rpm
                means = " ".join("-" if math.isnan(v) else f"{v:+.0f}" for v in mean)
                lines.append(
                    f"  {s.flight:<7} {s.model:<10} mean M1..M4 {means:<24} <{ROTOR_SLOW_HZ:g} Hz {slow:>4.0f}  "
                    f">{ROTOR_SLOW_HZ:g} Hz {fast:>4.0f}"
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
    motors: dict[str, MotorModel] | None = None,
) -> Validation:
    """Score the models on the held-out flights present in ``data_dir`` (identifying first if not given), each
    driven by the logged rotor speeds and, where ``motors`` (default :func:`default_motors`) has its motor
    model, by the logged PWM."""
    if ident is None or motor_model is None:
        ident, motor_model = identify(data_dir)
    flights = load_flights(data_dir, held_out)
    impute_rotors(flights, motor_model["curve"], motor_model["lag"])
    models = models or default_models(ident)
    motors = default_motors(ident, motor_model) if motors is None else motors
    scores = []
    for f in flights:
        scores += [score(m, f) for m in models]
        vbat, note = flight_vbat(f, motor_model)
        scores += [score(m, f, pwm_drive(motors[m.name], f, vbat, note)) for m in models if m.name in motors]
    stand = stand_checks(ident, read_thrust_stand(Path(data_dir) / STAND_CSV))
    return Validation(scores, stand, {m.name: motors[m.name] for m in models if m.name in motors})


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m quadcopter_env.real.validate", description=__doc__.split("\n")[0])
    parser.add_argument("--data", required=True, help="clone of IMRCLab/crazyflie-data-collection")
    parser.add_argument("--params", help="also score this QuadParams YAML (X layout)")
    parser.add_argument("--data-commit", help="the data's commit, when --data is not a git clone")
    args = parser.parse_args(argv)
    try:
        ident, motor_model = identify(args.data, commit=args.data_commit)
        result = validate(
            args.data,
            ident,
            motor_model,
            models=default_models(ident, args.params),
            motors=default_motors(ident, motor_model, args.params),
        )
    except (UsdLogError, ThrustStandError, ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(result.table())
    return 0


if __name__ == "__main__":
    sys.exit(main())
