"""ICM-20948 inertial sensor model (model.md section 7): truth, noise, int16 counts, register bytes.

Pipeline, batched over leading axes:

1. **Truth.** Accelerometer: specific force in body axes ``f_C = R_NC^T (r'' + g n_z)``, computed
   from :func:`quadcopter_env.physics.dynamics.state_derivative`. In this drag-free model it is
   ``(0, 0, T/m)`` at every attitude: +1 g on z at hover, 0 in free fall. Gyro: ``w_C`` in deg/s.
   "g" is the model's ``params.g``, as the author's ``model.cpp`` does.
2. **Noise** (optional): zero-mean Gaussian in physical units from an explicit
   ``np.random.Generator``. ``"datasheet"``: ``sigma = density * sqrt(noise bandwidth)``.
   ``"author"``: the ``*_FS_Var`` values of the author's ``sensor.yaml`` as standard deviations
   (a sensitivity tolerance, 5 % of full scale / 1.96, not sensor noise: a stress setting).
3. **Quantisation**: ``n = clamp(round(x * LSB), -32768, 32767)`` as int16 (ties away from zero).
4. **Registers**: big-endian ``H = (n >> 8) & 0xFF``, ``L = n & 0xFF``, 18 bytes in the order
   ACCEL_X_H, ACCEL_X_L, ..., ACCEL_Z_L, GYRO_X_H, ..., GYRO_Z_L, MAG_X_H, ..., MAG_Z_L (the
   magnetometer is not modelled: zeros).

Example: 1 g on FS_SEL 0 reads ``40 00``; -1 dps reads ``FF 7D``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from quadcopter_env.physics.dynamics import Q_NC, V_N, W_C, state_derivative
from quadcopter_env.physics.params import QuadParams, read_yaml_mapping
from quadcopter_env.physics.rotations import rotmat_from_quat

# Full-scale tables indexed by FS_SEL = 0..3 (InvenSense DS-000189, ICM-20948 datasheet).
GYRO_RANGE_DPS: tuple[float, ...] = (250.0, 500.0, 1000.0, 2000.0)
GYRO_LSB_PER_DPS: tuple[float, ...] = (131.0, 65.5, 32.8, 16.4)
ACCEL_RANGE_G: tuple[float, ...] = (2.0, 4.0, 8.0, 16.0)
ACCEL_LSB_PER_G: tuple[float, ...] = (16384.0, 8192.0, 4096.0, 2048.0)  # yaml's 16382 is a typo

# Datasheet noise spectral densities.
GYRO_NOISE_DENSITY_DPS_RTHZ = 0.015  # dps/sqrt(Hz)
ACCEL_NOISE_DENSITY_G_RTHZ = 230.0e-6  # g/sqrt(Hz)

# The author's sensor.yaml Gyro_FS_Var (dps) and Accel_FS_Var (m/s^2), used as standard deviations.
AUTHOR_GYRO_SIGMA_DPS: tuple[float, ...] = (6.38, 12.8, 25.5, 51.0)
AUTHOR_ACCEL_SIGMA_M_S2: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)

NOISE_MODES: tuple[str, ...] = ("none", "datasheet", "author")

INT16_MIN, INT16_MAX = -32768, 32767
REGISTER_NAMES: tuple[str, ...] = tuple(
    f"{sensor}_{axis}_{half}" for sensor in ("ACCEL", "GYRO", "MAG") for axis in "XYZ" for half in "HL"
)
NUM_REGISTERS = len(REGISTER_NAMES)  # 18

_DEG_PER_RAD = 180.0 / math.pi


@dataclasses.dataclass(frozen=True)
class SensorConfig:
    """Settings of the simulated ICM-20948.

    Attributes:
        gyro_fs_sel: gyro full-scale select 0..3 (+-250/500/1000/2000 dps).
        accel_fs_sel: accelerometer full-scale select 0..3 (+-2/4/8/16 g).
        noise: ``"none"``, ``"datasheet"`` (density * sqrt(bandwidth)) or ``"author"``
            (the yaml sigmas).
        noise_bandwidth_hz: equivalent noise bandwidth (Hz) of ``"datasheet"`` noise; the
            default is the Nyquist frequency of the 100 Hz control rate.
    """

    gyro_fs_sel: int = 0
    accel_fs_sel: int = 0
    noise: str = "none"
    noise_bandwidth_hz: float = 50.0

    def __post_init__(self) -> None:
        for name in ("gyro_fs_sel", "accel_fs_sel"):
            value = getattr(self, name)
            is_int = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
            if not (is_int and 0 <= value <= 3):
                raise ValueError(f"SensorConfig.{name} must be an integer FS_SEL in 0..3, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.noise not in NOISE_MODES:
            raise ValueError(
                f"SensorConfig.noise must be one of {', '.join(map(repr, NOISE_MODES))}, got {self.noise!r}"
            )
        bw = self.noise_bandwidth_hz
        is_number = isinstance(bw, (int, float, np.integer, np.floating)) and not isinstance(bw, bool)
        if not (is_number and math.isfinite(bw) and bw > 0):
            raise ValueError(f"SensorConfig.noise_bandwidth_hz must be a finite number of Hz > 0, got {bw!r}")
        object.__setattr__(self, "noise_bandwidth_hz", float(bw))

    @property
    def gyro_range_dps(self) -> float:
        """Gyro full-scale range (+- dps)."""
        return GYRO_RANGE_DPS[self.gyro_fs_sel]

    @property
    def gyro_lsb_per_dps(self) -> float:
        """Gyro sensitivity (LSB per dps)."""
        return GYRO_LSB_PER_DPS[self.gyro_fs_sel]

    @property
    def accel_range_g(self) -> float:
        """Accelerometer full-scale range (+- g)."""
        return ACCEL_RANGE_G[self.accel_fs_sel]

    @property
    def accel_lsb_per_g(self) -> float:
        """Accelerometer sensitivity (LSB per g)."""
        return ACCEL_LSB_PER_G[self.accel_fs_sel]


# Keys of the author's sensor.yaml: the selectors are read; the tables are fixed by the datasheet
# and only checked; the linearity tolerances (sensitivity error) are not modelled.
_AUTHOR_SELECTORS = {"GYRO_FS_SEL": "gyro_fs_sel", "ACCEL_FS_SEL": "accel_fs_sel"}
_AUTHOR_TABLES: dict[str, tuple[tuple[float, ...], ...]] = {
    "Gyro_FSR": (GYRO_RANGE_DPS,),
    "Gyro_Scale": (GYRO_LSB_PER_DPS,),
    "Gyro_FS_Var": (AUTHOR_GYRO_SIGMA_DPS,),
    "Accel_FSR": ((20.0, 40.0, 80.0, 160.0),),  # m/s^2, with the author's g = 10
    "Accel_Scale": (ACCEL_LSB_PER_G, (16382.0, 8192.0, 4096.0, 2048.0)),  # typo accepted
    "Accel_FS_Var": (AUTHOR_ACCEL_SIGMA_M_S2,),
}
_AUTHOR_IGNORED = ("Gyro_Lin_Var", "Accel_Lin_Var")


def sensor_config_from_mapping(values: Mapping[str, Any], source: str = "mapping") -> SensorConfig:
    """Build a :class:`SensorConfig` from our field names or the author's ``sensor.yaml`` keys.

    The author's tables must equal the datasheet's (his ``Accel_Scale`` typo 16382 is accepted
    and read as 16384). Unknown keys raise ``ValueError`` naming the key and ``source``.
    """
    fields: dict[str, Any] = {}
    own = {f.name for f in dataclasses.fields(SensorConfig)}
    for key, value in values.items():
        if key in _AUTHOR_IGNORED:
            continue
        if key in _AUTHOR_TABLES:
            tables = _AUTHOR_TABLES[key]
            if not any(np.shape(value) == (4,) and np.allclose(value, t) for t in tables):
                raise ValueError(
                    f"key {key!r} in {source} is {value!r}, but the datasheet fixes it to "
                    f"{list(tables[0])}; remove the key, or choose a range with *_FS_SEL"
                )
            continue
        name = _AUTHOR_SELECTORS.get(key, key)
        if name not in own:
            known = sorted(own | set(_AUTHOR_SELECTORS) | set(_AUTHOR_TABLES) | set(_AUTHOR_IGNORED))
            raise ValueError(f"unknown key {key!r} in {source}; known keys: {', '.join(known)}")
        if name in fields:
            raise ValueError(f"key {key!r} in {source} sets {name!r} a second time")
        fields[name] = value
    try:
        return SensorConfig(**fields)
    except ValueError as err:
        raise ValueError(f"{err} (in {source})") from err


def load_sensor_config(path: str | Path) -> SensorConfig:
    """Load a :class:`SensorConfig` from a YAML file (e.g. the author's ``sensor.yaml``)."""
    return sensor_config_from_mapping(read_yaml_mapping(path, "sensor settings"), source=str(path))


# -------------------------------------------------------------------------------------------------
# Truth.


def _g_column(params: QuadParams) -> np.ndarray:
    """``params.g`` shaped to broadcast against ``(..., 3)`` vectors: ``()`` or ``(N, 1)``."""
    g = np.asarray(params.g, dtype=np.float64)
    return g if g.ndim == 0 else g[:, None]


def specific_force_C(x: np.ndarray, omega: np.ndarray, params: QuadParams, *, in_g: bool = False) -> np.ndarray:
    """Accelerometer truth ``f_C = R_NC^T (r'' + g n_z)``, body axes, ``(..., 3)``.

    ``x`` is ``(..., 13)``, ``omega`` ``(..., 4)`` motor speeds (rad/s). In m/s^2, or in units
    of the model's ``params.g`` with ``in_g=True``.
    """
    x = np.asarray(x, dtype=np.float64)
    a_N = state_derivative(x, omega, params)[..., V_N]
    g_col = _g_column(params)
    f_N = a_N + g_col * np.array([0.0, 0.0, 1.0])
    q_NC = x[..., Q_NC] / np.linalg.norm(x[..., Q_NC], axis=-1, keepdims=True)
    R_NC = rotmat_from_quat(np.broadcast_to(q_NC, (*f_N.shape[:-1], 4)))
    f_C = np.einsum("...ji,...j->...i", R_NC, f_N)
    if in_g:
        if np.any(g_col == 0):
            raise ValueError("specific force in units of g needs params.g > 0; use in_g=False")
        f_C = f_C / g_col
    return f_C


def gyro_dps(x: np.ndarray) -> np.ndarray:
    """Gyro truth: body rates ``w_C`` of states ``(..., 13)`` in deg/s, ``(..., 3)``."""
    return np.asarray(x, dtype=np.float64)[..., W_C] * _DEG_PER_RAD


# -------------------------------------------------------------------------------------------------
# Noise, quantisation, registers.


def noise_sigmas(config: SensorConfig, params: QuadParams) -> tuple[np.ndarray, np.ndarray]:
    """Noise standard deviations ``(accel_sigma_g, gyro_sigma_dps)`` of ``config``.

    Each is ``()``, or ``(N, 1)`` for per-vehicle ``params.g``: the author's accelerometer sigma
    is in m/s^2 and is divided by the model's g.
    """
    g_col = _g_column(params)
    if config.noise == "none":
        return np.zeros_like(g_col), np.zeros_like(g_col)
    if config.noise == "datasheet":
        root_bw = math.sqrt(config.noise_bandwidth_hz)
        return (
            np.full_like(g_col, ACCEL_NOISE_DENSITY_G_RTHZ * root_bw),
            np.full_like(g_col, GYRO_NOISE_DENSITY_DPS_RTHZ * root_bw),
        )
    if np.any(g_col == 0):
        raise ValueError("noise='author' has its accelerometer sigma in m/s^2: needs params.g > 0")
    return (
        AUTHOR_ACCEL_SIGMA_M_S2[config.accel_fs_sel] / g_col,
        np.full_like(g_col, AUTHOR_GYRO_SIGMA_DPS[config.gyro_fs_sel]),
    )


def quantize(value: np.ndarray, lsb_per_unit: float) -> np.ndarray:
    """``clamp(round(value * lsb_per_unit), -32768, 32767)`` as int16, ties away from zero.

    Out-of-range values saturate; NaN raises ``ValueError``.
    """
    scaled = np.asarray(value, dtype=np.float64) * lsb_per_unit
    if np.any(np.isnan(scaled)):
        raise ValueError("cannot quantise NaN sensor values (is the state finite?)")
    trunc = np.trunc(scaled)
    with np.errstate(invalid="ignore"):  # inf - inf: infinities saturate below
        tie = np.abs(scaled - trunc) == 0.5
    rounded = np.where(tie, trunc + np.sign(scaled), np.round(scaled))
    return np.clip(rounded, INT16_MIN, INT16_MAX).astype(np.int16)


def register_bytes(accel_counts: np.ndarray, gyro_counts: np.ndarray) -> np.ndarray:
    """Big-endian registers ``(..., 18)`` uint8 (order :data:`REGISTER_NAMES`) of int16 counts.

    ``accel_counts`` and ``gyro_counts`` are int16 ``(..., 3)``; the magnetometer bytes are zero.
    """
    accel, gyro = np.asarray(accel_counts), np.asarray(gyro_counts)
    for name, arr in (("accel_counts", accel), ("gyro_counts", gyro)):
        if arr.dtype != np.int16 or arr.shape[-1:] != (3,):
            raise ValueError(f"{name} must be int16 of shape (..., 3) (see quantize), got {arr.dtype} {arr.shape}")
    lead = np.broadcast_shapes(accel.shape[:-1], gyro.shape[:-1])
    parts = [np.broadcast_to(accel, (*lead, 3)), np.broadcast_to(gyro, (*lead, 3))]
    n = np.concatenate([*parts, np.zeros((*lead, 3), np.int16)], axis=-1).astype(np.int32)
    out = np.empty((*lead, NUM_REGISTERS), dtype=np.uint8)
    out[..., 0::2] = (n >> 8) & 0xFF
    out[..., 1::2] = n & 0xFF
    return out


def counts_from_register_bytes(registers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`register_bytes`: ``(accel_counts, gyro_counts)``, int16 ``(..., 3)``."""
    regs = np.asarray(registers)
    if regs.dtype != np.uint8 or regs.shape[-1:] != (NUM_REGISTERS,):
        raise ValueError(f"registers must be uint8 of shape (..., {NUM_REGISTERS}), got {regs.dtype} {regs.shape}")
    words = ((regs[..., 0::2].astype(np.uint16) << 8) | regs[..., 1::2]).view(np.int16)
    return words[..., 0:3].copy(), words[..., 3:6].copy()


class ImuReading(NamedTuple):
    """One batch of ICM-20948 samples; every array has the batch's leading shape."""

    accel_g: np.ndarray  # (..., 3) float64: specific force + noise, units of the model's g
    gyro_dps: np.ndarray  # (..., 3) float64: body rates + noise, deg/s
    accel_counts: np.ndarray  # (..., 3) int16
    gyro_counts: np.ndarray  # (..., 3) int16
    registers: np.ndarray  # (..., 18) uint8, big-endian, order REGISTER_NAMES

    @property
    def saturated(self) -> np.ndarray:
        """``(..., 6)`` bool: which of accel x y z, gyro x y z sit at an int16 limit."""
        counts = np.concatenate([self.accel_counts, self.gyro_counts], axis=-1)
        return (counts == INT16_MIN) | (counts == INT16_MAX)


def measure(
    x: np.ndarray,
    omega: np.ndarray,
    params: QuadParams,
    config: SensorConfig = SensorConfig(),
    rng: np.random.Generator | None = None,
) -> ImuReading:
    """Sample the ICM-20948 on states ``x`` ``(..., 13)`` under motor speeds ``omega`` (rad/s).

    Noise (unless ``config.noise == "none"``) is drawn from ``rng``, which is then required.
    """
    if not isinstance(config, SensorConfig):
        raise ValueError(f"config must be a SensorConfig, got {type(config).__name__}")
    accel_g = specific_force_C(x, omega, params, in_g=True)
    gyro = np.broadcast_to(gyro_dps(x), accel_g.shape).copy()
    if config.noise != "none":
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"noise={config.noise!r} needs rng=np.random.default_rng(seed), got {rng!r}")
        accel_sigma_g, gyro_sigma_dps = noise_sigmas(config, params)
        accel_g = accel_g + accel_sigma_g * rng.standard_normal(accel_g.shape)
        gyro = gyro + gyro_sigma_dps * rng.standard_normal(gyro.shape)
    accel_counts = quantize(accel_g, config.accel_lsb_per_g)
    gyro_counts = quantize(gyro, config.gyro_lsb_per_dps)
    registers = register_bytes(accel_counts, gyro_counts)
    return ImuReading(accel_g, gyro, accel_counts, gyro_counts, registers)
