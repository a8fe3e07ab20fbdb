"""Reader of a thrust-stand CSV (Bitcraze 2021 Crazyflie 2.1 stand format) into arrays with SI units.

The CSV header names the columns; these are read (any others are ignored):

| column | unit | array |
|---|---|---|
| ``weight[g]`` | g (the scale's reading of all four rotors' thrust) | ``thrust_total_N`` (tared, times g) |
| ``pwm`` | counts of 65535 | ``pwm`` |
| ``vbat[V]`` | V | ``vbat_V`` |
| ``rpm1`` .. ``rpm4`` | rpm | ``rotor_speed_rad_s`` (n, 4) |
| ``i[A]`` (optional) | A, the supply's current | ``current_A`` (None without the column) |

The tare is the mean reading of the rows with PWM 0 (the scale reads a small offset with the motors off);
``thrust_total_N = (weight - tare) * 1e-3 * 9.81``.
"""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np

G_M_S2 = 9.81  # standard gravity to turn the scale's grams into newtons
RPM_TO_RAD_S = 2.0 * np.pi / 60.0
REQUIRED = ("weight[g]", "pwm", "vbat[V]", "rpm1", "rpm2", "rpm3", "rpm4")
CURRENT = "i[A]"  # optional: the battery model's current (quadcopter_env.real.battery)


class ThrustStandError(ValueError):
    """A thrust-stand CSV that cannot be read; the message names the file and the problem in one line."""


@dataclasses.dataclass(frozen=True)
class ThrustStand:
    """Thrust-stand samples.

    | field | shape | unit |
    |---|---|---|
    | ``path`` | | the file read |
    | ``thrust_total_N`` | (n,) | N, all four rotors, tared |
    | ``pwm`` | (n,) | counts of 65535, the same command to all four motors |
    | ``vbat_V`` | (n,) | V, battery voltage under load |
    | ``rotor_speed_rad_s`` | (n, 4) | rad/s, motors 1..4 |
    | ``tare_N`` | | N, the reading subtracted |
    | ``current_A`` | (n,) or None | A, the current drawn (the optional ``i[A]`` column) |
    """

    path: str
    thrust_total_N: np.ndarray
    pwm: np.ndarray
    vbat_V: np.ndarray
    rotor_speed_rad_s: np.ndarray
    tare_N: float
    current_A: np.ndarray | None = None

    @property
    def thrust_per_motor_N(self) -> np.ndarray:
        """(n,) N: the total over four, the stand weighs all rotors at once."""
        return self.thrust_total_N / 4.0


def read_thrust_stand(path: str | Path) -> ThrustStand:
    """Read a thrust-stand CSV; :class:`ThrustStandError` (one line naming the file) on any problem.

    | argument | meaning |
    |---|---|
    | ``path`` | CSV with the columns of the module table |
    """
    path = str(path)
    try:
        text = Path(path).read_text()
    except FileNotFoundError as err:
        raise ThrustStandError(
            f"{path}: no such file (is --data a clone of IMRCLab/crazyflie-data-collection?)"
        ) from err
    except (OSError, UnicodeDecodeError) as err:
        raise ThrustStandError(f"{path}: cannot read as text ({err})") from err
    rows = list(csv.reader(text.splitlines()))
    if not rows:
        raise ThrustStandError(f"{path}: empty file (want a CSV with columns {', '.join(REQUIRED)})")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise ThrustStandError(f"{path}: missing column(s) {', '.join(missing)} (header is {','.join(header)})")
    cols = [header.index(c) for c in (*REQUIRED, *([CURRENT] if CURRENT in header else []))]
    values = []
    for line_no, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        try:
            values.append([float(row[c]) for c in cols])
        except (ValueError, IndexError) as err:
            raise ThrustStandError(f"{path}: line {line_no} is not numeric in the required columns ({row})") from err
    if not values:
        raise ThrustStandError(f"{path}: no data rows under the header")
    table = np.asarray(values, dtype=np.float64)
    weight_g, pwm, vbat_V = table[:, 0], table[:, 1], table[:, 2]
    off = pwm == 0
    tare_g = float(np.mean(weight_g[off])) if np.any(off) else 0.0
    thrust_N = (weight_g - tare_g) * 1e-3 * G_M_S2
    return ThrustStand(
        path=path,
        thrust_total_N=thrust_N,
        pwm=pwm,
        vbat_V=vbat_V,
        rotor_speed_rad_s=table[:, 3:7] * RPM_TO_RAD_S,
        tare_N=tare_g * 1e-3 * G_M_S2,
        current_A=table[:, 7] if table.shape[1] > 7 else None,
    )
