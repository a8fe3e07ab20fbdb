"""One logged flight as arrays in SI units and named frames, with the checks the fits rely on.

Frames: W is the mocap world (z up), B the Crazyflie body (x forward, y left, z up); quaternions are
``(w, x, y, z)``, body to world. Motors are the firmware's M1 front-right, M2 back-right, M3 back-left,
M4 front-left (the rpm deck's ``rpm.m1..m4``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from scipy.signal import butter, filtfilt, savgol_filter

from quadcopter_env.real.usd_log import UsdLogError, read_usd_log

EVENT = "fixedFrequency"
FIELDS = (
    *(f"pos_{a}_m" for a in "xyz"),
    *(f"vel_{a}_m_s" for a in "xyz"),
    *(f"quat_{a}" for a in "wxyz"),
    *(f"gyro_{a}_rad_s" for a in "xyz"),
    *(f"acc_{a}_m_s2" for a in "xyz"),
    *(f"rotor_speed_m{i}_rad_s" for i in range(1, 5)),
    *(f"pwm_m{i}" for i in range(1, 5)),
    "vbat_V",
)
# A reading within this fraction of the median of the four is taken as a real rotor speed.
READING_TOLERANCE = 0.25
# A motor valid in fewer samples than this is taken as unmeasured for the whole flight (a failed sensor).
MIN_VALID_FRACTION = 0.5
# A gap longer than this many nominal periods breaks finite differences and rollouts.
GAP_PERIODS = 1.6
# Savitzky-Golay window (samples) and order for the gyro's derivative: symmetric, so no delay.
SAVGOL_WINDOW = 9
SAVGOL_ORDER = 2
# Zero-phase low-pass (Hz) applied alike to measured and predicted angular accelerations: the differentiated
# gyro is dominated by frame vibration above it.
ANG_ACC_BAND_HZ = 15.0
# High-pass (Hz) of the band in which angular accelerations are compared: below it a slowly drifting torque
# imbalance that the rotor speeds do not explain (motor and propeller efficiency, centre of mass) dominates.
ANG_ACC_HIGHPASS_HZ = 1.0


@dataclasses.dataclass
class Flight:
    """One flight's ``fixedFrequency`` records.

    | field | shape | unit, frame |
    |---|---|---|
    | ``name`` | | file name, e.g. ``jana00`` |
    | ``time_s`` | (n,) | s |
    | ``pos_W_m``, ``vel_W_m_s`` | (n, 3) | m, m/s in W (onboard estimate) |
    | ``quat_WB`` | (n, 4) | body to world, ``(w, x, y, z)`` |
    | ``gyro_B_rad_s`` | (n, 3) | rad/s in B |
    | ``acc_B_m_s2`` | (n, 3) | specific force in B, m/s^2 |
    | ``rotor_rad_s`` | (n, 4) | M1..M4 as logged (rad/s); unreliable where ``rotor_valid`` is False |
    | ``pwm`` | (n, 4) | M1..M4 command, counts of 65535 |
    | ``vbat_V`` | (n,) | V; a constant value means the voltage was not logged (``vbat_logged`` False) |
    | ``rotor_valid`` | (n, 4) | bool, the reading is a rotor speed (see :func:`rotor_validity`) |
    | ``dt_s`` | | nominal period (median) |
    | ``smooth`` | (n,) | bool, no gap within the derivative window |
    """

    name: str
    time_s: np.ndarray
    pos_W_m: np.ndarray
    vel_W_m_s: np.ndarray
    quat_WB: np.ndarray
    gyro_B_rad_s: np.ndarray
    acc_B_m_s2: np.ndarray
    rotor_rad_s: np.ndarray
    pwm: np.ndarray
    vbat_V: np.ndarray
    rotor_valid: np.ndarray = dataclasses.field(default=None)  # type: ignore[assignment]
    imputed_M: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.rotor_valid is None:
            self.rotor_valid = rotor_validity(self.rotor_rad_s)

    @property
    def n(self) -> int:
        return int(self.time_s.size)

    @property
    def dt_s(self) -> float:
        return float(np.median(np.diff(self.time_s)))

    @property
    def vbat_logged(self) -> bool:
        return bool(np.ptp(self.vbat_V) > 0)

    @property
    def all_measured(self) -> np.ndarray:
        """(n,) bool: all four rotor readings are rotor speeds."""
        return np.all(self.rotor_valid, axis=1)

    @property
    def smooth(self) -> np.ndarray:
        return no_gap_mask(self.time_s, 4 * SAVGOL_WINDOW)  # the low-pass's reach too

    @property
    def rot_WB(self) -> np.ndarray:
        return quat_to_rot(self.quat_WB)

    @property
    def vel_B_m_s(self) -> np.ndarray:
        """(n, 3) the estimated velocity in B."""
        return np.einsum("nji,nj->ni", self.rot_WB, self.vel_W_m_s)

    @property
    def ang_acc_B_rad_s2(self) -> np.ndarray:
        """(n, 3) rad/s^2: Savitzky-Golay derivative of the gyro (valid where ``smooth``)."""
        return savgol_filter(self.gyro_B_rad_s, SAVGOL_WINDOW, SAVGOL_ORDER, deriv=1, delta=self.dt_s, axis=0)

    def lowpass(self, x: np.ndarray) -> np.ndarray:
        """``x`` (n, ...) through the zero-phase :data:`ANG_ACC_BAND_HZ` Butterworth (order 2) along time."""
        b, a = butter(2, ANG_ACC_BAND_HZ / (0.5 / self.dt_s))
        return filtfilt(b, a, x, axis=0)

    def bandpass(self, x: np.ndarray) -> np.ndarray:
        """``x`` through :meth:`lowpass` and a zero-phase :data:`ANG_ACC_HIGHPASS_HZ` high-pass (order 2)."""
        b, a = butter(2, ANG_ACC_HIGHPASS_HZ / (0.5 / self.dt_s), "high")
        return filtfilt(b, a, self.lowpass(x), axis=0)


def rotor_validity(rotor_rad_s: np.ndarray) -> np.ndarray:
    """(n, 4) bool: readings within :data:`READING_TOLERANCE` of the four's median, for motors valid in at
    least :data:`MIN_VALID_FRACTION` of the samples (a failed sensor reads 0 or a fraction of the speed)."""
    median = np.median(rotor_rad_s, axis=1, keepdims=True)
    valid = np.abs(rotor_rad_s - median) <= READING_TOLERANCE * np.maximum(median, 1e-9)
    valid &= median > 0
    valid[:, valid.mean(axis=0) < MIN_VALID_FRACTION] = False
    return valid


def no_gap_mask(time_s: np.ndarray, half_window: int) -> np.ndarray:
    """(n,) bool: no period longer than :data:`GAP_PERIODS` nominal periods within ``half_window`` samples."""
    dt = np.diff(time_s)
    gap = dt > GAP_PERIODS * np.median(dt)
    bad = np.zeros(time_s.size, dtype=bool)
    for k in np.flatnonzero(gap):
        bad[max(0, k - half_window + 1) : k + half_window + 1] = True
    bad[:half_window] = True
    bad[time_s.size - half_window :] = True
    return ~bad


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotation matrices of (n, 4) ``(w, x, y, z)`` quaternions (normalised first)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def load_flight(path: str | Path) -> Flight:
    """Read one micro-SD log into a :class:`Flight`; :class:`UsdLogError` names a missing field."""
    log = read_usd_log(path)
    e = log.require(EVENT, FIELDS)
    order = np.argsort(e["time_s"], kind="stable")
    keep = order[np.concatenate([[True], np.diff(e["time_s"][order]) > 0])]  # drop repeated stamps
    if keep.size < 4 * SAVGOL_WINDOW:
        raise UsdLogError(f"{path}: only {keep.size} {EVENT} records, too few for a flight")

    def cols(names: list[str]) -> np.ndarray:
        return np.stack([e[n][keep] for n in names], axis=1)

    return Flight(
        name=Path(path).name,
        time_s=e["time_s"][keep],
        pos_W_m=cols([f"pos_{a}_m" for a in "xyz"]),
        vel_W_m_s=cols([f"vel_{a}_m_s" for a in "xyz"]),
        quat_WB=cols([f"quat_{a}" for a in "wxyz"]),
        gyro_B_rad_s=cols([f"gyro_{a}_rad_s" for a in "xyz"]),
        acc_B_m_s2=cols([f"acc_{a}_m_s2" for a in "xyz"]),
        rotor_rad_s=cols([f"rotor_speed_m{i}_rad_s" for i in range(1, 5)]),
        pwm=cols([f"pwm_m{i}" for i in range(1, 5)]),
        vbat_V=e["vbat_V"][keep],
    )


FLIGHTS_DIR = Path("brushed_flights") / "data"
STAND_CSV = Path("system-id") / "data" / "cf21_bitcraze2021" / "cf2.1-stock-prop.csv"
FIT_FLIGHTS = ("jana00", "jana01", "jana02", "jana03", "jana04", "jana05", "jana06")
FIT_FLIGHTS += ("jana20", "jana21", "jana22", "jana23", "jana24", "jana25")
HELD_OUT_FLIGHTS = ("jana10", "jana11", *(f"jana{i}" for i in range(27, 34)))


def load_flights(data_dir: str | Path, names: tuple[str, ...]) -> list[Flight]:
    """The flights of ``names`` present in ``<data_dir>/brushed_flights/data`` (absent ones skipped);
    ``UsdLogError`` if none is present."""
    folder = Path(data_dir) / FLIGHTS_DIR
    paths = [folder / n for n in names if (folder / n).is_file()]
    if not paths:
        raise UsdLogError(
            f"{folder}: none of the flights {', '.join(names)} is there (pass --data <clone of "
            "IMRCLab/crazyflie-data-collection>)"
        )
    return [load_flight(p) for p in paths]
