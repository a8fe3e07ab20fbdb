"""Physical parameters of the quadcopter: one frozen dataclass, four presets, YAML loading.

Every field is in SI units. The hover speed is derived, never stored, and so is the inertia unless it is
given, so a variant made with ``dataclasses.replace`` can never disagree with itself. Numeric fields may
be scalars or ``(N,)`` arrays (one value per vehicle of a vector env); every check and derived value
broadcasts.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from quadcopter_env.layout import P_IXX, P_IZZ, P_LAYOUT_X, PARAMS

#: Field order of the packed parameter array handed to the compiled kernels.
FIELDS: tuple[str, ...] = (
    "mass",
    "arm_length",
    "g",
    "k_force",
    "k_torque",
    "omega_min",
    "omega_max",
    "motor_tau_up_s",
    "motor_tau_down_s",
)
#: Columns of a packed row (:data:`quadcopter_env.layout.PARAMS`): the fields, then the inertia (0: the point
#: mass of m and L) and the layout.
COLUMNS: tuple[str, ...] = PARAMS.names()
assert COLUMNS[: len(FIELDS)] == FIELDS, "layout.PARAMS starts with the QuadParams fields, in order"
#: Airframe layouts: '+' (motors front, left, back, right) and 'x' (the Crazyflie's M1..M4).
LAYOUTS: tuple[str, ...] = ("plus", "x")
#: The motor each of an action's four entries drives, by airframe layout: '+' has them on the body axes, 'x'
#: is the Crazyflie's M1..M4, each L/sqrt(2) off both axes (Bitcraze numbering; the README's Conventions and
#: Realism sections draw both).
MOTOR_ORDER: dict[str, tuple[str, str, str, str]] = {
    "plus": ("front", "left", "back", "right"),
    "x": ("M1 front-right", "M2 back-right", "M3 back-left", "M4 front-left"),
}
#: The action entries of the motors on the front arms, by airframe layout (drawings colour those arms).
FRONT_MOTORS: dict[str, tuple[int, ...]] = {"plus": (0,), "x": (0, 3)}
assert set(MOTOR_ORDER) == set(FRONT_MOTORS) == set(LAYOUTS), "every airframe layout names its motors"

#: Key names of the original author's ``model.yaml`` and the field each one means.
AUTHOR_KEYS: dict[str, str] = {
    "Mass": "mass",
    "Radius": "arm_length",
    "GAccel": "g",
    "kForce": "k_force",
    "kTorque": "k_torque",
}


class Battery(NamedTuple):
    """A battery under load for ``action="pwm"`` with ``battery_voltage_v="sag"`` (model.md section 11.1.1).

    ====================  ====================================================================================
    field                 meaning
    ====================  ====================================================================================
    ``open_circuit_v``    V: the open-circuit voltage at the start of each episode (the state's initial value)
    ``resistance_ohm``    Ohm: the drop under load, ``V = V_oc - R I_f``
    ``lag_s``             s: the first-order time constant of ``I_f`` behind the current ``I`` (0: none)
    ``charge_per_volt_c`` A s per V: the discharge, ``dV_oc/dt = -I / C``
    ``idle_current_a``    A: the current with the motors off (``I = I_0 + sum_j (a1 d_j + a2 d_j^2)``)
    ``motor_current_a``   A: ``a1``, per motor and unit duty ``d_j = pwm_j / 65535``
    ``motor_current2_a``  A: ``a2``, per motor and unit duty squared
    ====================  ====================================================================================
    """

    open_circuit_v: float
    resistance_ohm: float
    lag_s: float
    charge_per_volt_c: float
    idle_current_a: float
    motor_current_a: float
    motor_current2_a: float

    def current_a(self, duty: Any) -> Any:
        """The current (A) drawn at the duties ``(..., 4)`` (``pwm / 65535``)."""
        d = np.asarray(duty, dtype=np.float64)
        return self.idle_current_a + np.sum(self.motor_current_a * d + self.motor_current2_a * d * d, axis=-1)


def battery_from(value: Any, where: str = "") -> Battery | None:
    """A :class:`Battery` of None, a mapping of its fields or 7 numbers in its order; ``ValueError`` in one line."""
    if value is None:
        return None
    names = Battery._fields
    try:
        numbers = [value[n] for n in names] if isinstance(value, Mapping) else list(value)
        extra = sorted(set(value) - set(names)) if isinstance(value, Mapping) else []
        array = np.asarray(numbers, dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        array, extra = np.full(1, np.nan), []
    ok = array.shape == (len(names),) and not extra and np.all(np.isfinite(array)) and not _is_bool(numbers)
    if ok:
        battery = Battery(*(float(v) for v in array))
        ok = battery.open_circuit_v > 0 and battery.resistance_ohm >= 0 and battery.lag_s >= 0
        ok = ok and battery.charge_per_volt_c > 0
    if not ok:
        raise ValueError(
            f"QuadParams.battery{where} must be None or a mapping of {', '.join(names)} (finite; open_circuit_v and "
            f"charge_per_volt_c > 0, resistance_ohm and lag_s >= 0), got {value!r}"
        )
    return battery


def _is_bool(values: Any) -> bool:
    try:
        return any(isinstance(v, bool) for v in values)
    except TypeError:
        return False


# Fields that must be strictly positive, with their units; the others must be >= 0.
_POSITIVE = {"mass": "kg", "arm_length": "m", "k_force": "N/(rad/s)^2"}

CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs"


@dataclasses.dataclass(frozen=True, eq=False)
class QuadParams:
    """Parameters of the quadcopter of model.md sections 2, 6 and 11.

    Attributes:
        mass: total mass m (kg).
        arm_length: distance L from the centre to each rotor (m).
        g: gravitational acceleration (m/s^2), along -n_z.
        k_force: thrust coefficient k, thrust = k * omega^2 (N/(rad/s)^2).
        k_torque: drag-torque coefficient k_tau, yaw torque = k_tau * omega^2 (N m/(rad/s)^2).
        omega_min: lowest motor speed (rad/s); actions are clipped to it.
        omega_max: highest motor speed (rad/s); actions are clipped to it.
        motor_tau_up_s: time constant of the first-order motor response while speeding up (s); 0 with
            ``motor_tau_down_s`` 0: the motors reach each command at once (the paper).
        motor_tau_down_s: the same while slowing down (s).
        layout: ``"plus"`` (rotors on the body axes, order front, left, back, right) or ``"x"`` (rotors
            at 45 degrees, the Bitcraze order M1 front-right, M2 back-right, M3 back-left, M4 front-left).
        inertia: None for the paper's point mass (``I_xx = I_yy = m L^2 / 2``, ``I_zz = m L^2``), or the
            diagonal body inertia ``(I_xx, I_yy, I_zz)`` (kg m^2).
        pwm_curve: None for Bitcraze's 2015 PWM-to-thrust table under ``action="pwm"``, or the steady rotor
            speed of a PWM command identified on a thrust stand, ``(c0, c1, c2)`` of
            ``w = c0 + c1 V_m + c2 V_m^2`` (rad/s, rad/s/V, rad/s/V^2), ``V_m = pwm / 65535 * V_battery``
            (:mod:`quadcopter_env.actuators.pwm`).
        battery: None, or the :class:`Battery` under load that ``battery_voltage_v="sag"`` simulates with a
            stand PWM curve (a mapping of its fields or 7 numbers in their order).
    """

    mass: float
    arm_length: float
    g: float
    k_force: float
    k_torque: float
    omega_min: float
    omega_max: float
    motor_tau_up_s: float = 0.0
    motor_tau_down_s: float = 0.0
    layout: str = "plus"
    inertia: Any = None
    pwm_curve: Any = None
    battery: Any = None
    source: str = dataclasses.field(default="", compare=False)

    def __post_init__(self) -> None:
        where = f" in {self.source}" if self.source else ""
        for name in FIELDS:
            value = getattr(self, name)
            array = np.asarray(value, dtype=np.float64)
            if array.ndim > 1:
                raise ValueError(f"QuadParams.{name}{where} must be a scalar or a 1-D array, got shape {array.shape}")
            if not np.all(np.isfinite(array)):
                raise ValueError(f"QuadParams.{name}{where} must be finite, got {value!r}")
            if name in _POSITIVE and np.any(array <= 0):
                raise ValueError(f"QuadParams.{name}{where} must be > 0 ({_POSITIVE[name]}), got {value!r}")
            if name not in _POSITIVE and np.any(array < 0):
                raise ValueError(f"QuadParams.{name}{where} must be >= 0, got {value!r}")
            object.__setattr__(self, name, float(array) if array.ndim == 0 else array.copy())
        if np.any(np.asarray(self.omega_max) <= np.asarray(self.omega_min)):
            raise ValueError(
                f"QuadParams.omega_max{where} must exceed omega_min "
                f"(got omega_min={self.omega_min!r}, omega_max={self.omega_max!r})"
            )
        sizes = {np.size(getattr(self, n)) for n in FIELDS if np.ndim(getattr(self, n)) == 1}
        if len(sizes) > 1:
            raise ValueError(f"QuadParams{where}: per-vehicle arrays must share one length, got {sorted(sizes)}")
        if np.any((np.asarray(self.motor_tau_up_s) > 0) != (np.asarray(self.motor_tau_down_s) > 0)):
            raise ValueError(
                f"QuadParams.motor_tau_up_s and motor_tau_down_s{where} must both be > 0 (motor lag) or both 0 "
                f"(instant motors), got {self.motor_tau_up_s!r}, {self.motor_tau_down_s!r}"
            )
        if self.layout not in LAYOUTS:
            raise ValueError(
                f"QuadParams.layout{where} must be one of {', '.join(map(repr, LAYOUTS))}, got {self.layout!r}"
            )
        if self.inertia is not None:
            try:
                inertia = np.asarray(self.inertia, dtype=np.float64)
            except (TypeError, ValueError):
                inertia = np.full(1, np.nan)
            if inertia.shape != (3,) or not np.all(np.isfinite(inertia)) or np.any(inertia <= 0):
                raise ValueError(
                    f"QuadParams.inertia{where} must be None or 3 positive numbers (I_xx, I_yy, I_zz) in kg m^2, "
                    f"got {self.inertia!r}"
                )
            object.__setattr__(self, "inertia", tuple(float(v) for v in inertia))
        if self.pwm_curve is not None:
            try:
                curve = np.asarray(self.pwm_curve, dtype=np.float64)
            except (TypeError, ValueError):
                curve = np.full(1, np.nan)
            if curve.shape != (3,) or not np.all(np.isfinite(curve)) or curve[1] <= 0:
                raise ValueError(
                    f"QuadParams.pwm_curve{where} must be None or 3 numbers (c0, c1, c2) of w = c0 + c1 V_m + c2 V_m^2 "
                    f"with c1 > 0 (rad/s, rad/s/V, rad/s/V^2), got {self.pwm_curve!r}"
                )
            object.__setattr__(self, "pwm_curve", tuple(float(v) for v in curve))
        object.__setattr__(self, "battery", battery_from(self.battery, where))

    def check_can_lift(self) -> QuadParams:
        """``self`` if full throttle lifts the vehicle (``omega_max`` above the hover speed), else ``ValueError``.

        Models and envs require it (a hover action beyond full throttle makes no task); the plain dataclass
        does not, so physics studies may take any values.
        """
        if np.any(np.asarray(self.omega_max) <= np.asarray(self.omega_hover)):
            where = f" in {self.source}" if self.source else ""
            raise ValueError(
                f"omega_max{where} must exceed the hover speed {np.round(self.omega_hover, 2)} rad/s "
                f"(4 k omega_max^2 > m g), got {self.omega_max!r}: at full throttle the vehicle cannot lift itself"
            )
        return self

    # Derived values (model.md sections 2 and 5).
    @property
    def inertia_t(self) -> float | np.ndarray:
        """Transverse moment of inertia about c_x (kg m^2): I_t = m L^2 / 2 for the point mass, else I_xx."""
        return self.mass * self.arm_length**2 / 2.0 if self.inertia is None else self.inertia[0]

    @property
    def inertia_z(self) -> float | np.ndarray:
        """Axial moment of inertia about the thrust axis c_z (kg m^2): I_z = m L^2 for the point mass."""
        return self.mass * self.arm_length**2 if self.inertia is None else self.inertia[2]

    @property
    def inertia_diag(self) -> tuple[Any, Any, Any]:
        """``(I_xx, I_yy, I_zz)`` (kg m^2): the given inertia, or the point mass's."""
        if self.inertia is None:
            return self.inertia_t, self.inertia_t, self.inertia_z
        return self.inertia

    @property
    def has_motor_lag(self) -> bool:
        """Whether the motors follow their commands with a first-order lag."""
        return bool(np.any(np.asarray(self.motor_tau_up_s) > 0))

    @property
    def omega_hover(self) -> float | np.ndarray:
        """Motor speed at which four motors carry the weight: 4 k w_h^2 = m g (rad/s)."""
        return 0.5 * np.sqrt(self.mass * self.g / self.k_force)

    @property
    def num_vehicles(self) -> int | None:
        """Length of the per-vehicle arrays, or None when every field is a scalar."""
        for name in FIELDS:
            if np.ndim(getattr(self, name)) == 1:
                return int(np.size(getattr(self, name)))
        return None

    def as_array(self, n: int | None = None) -> np.ndarray:
        """Pack the model (column order :data:`COLUMNS`) into a C-contiguous float64 ``(n, 13)`` array.

        The inertia columns are 0 for the point mass: the kernel derives it from the row's m and L, so a
        row whose mass or arm is drawn anew stays consistent.
        """
        rows = self.num_vehicles if n is None else n
        rows = 1 if rows is None else rows
        if self.num_vehicles not in (None, rows):
            raise ValueError(f"QuadParams holds {self.num_vehicles} vehicles, but {rows} were asked for")
        packed = np.zeros((rows, len(COLUMNS)), dtype=np.float64)
        for j, name in enumerate(FIELDS):
            packed[:, j] = getattr(self, name)
        if self.inertia is not None:
            packed[:, P_IXX : P_IZZ + 1] = self.inertia
        packed[:, P_LAYOUT_X] = 1.0 if self.layout == "x" else 0.0
        return packed

    def to_dict(self) -> dict[str, Any]:
        """The physical fields as plain Python values (lists for per-vehicle arrays and the inertia); the
        airframe and motor fields only where they differ from the paper's defaults."""
        out: dict[str, Any] = {}
        for name in FIELDS:
            value = getattr(self, name)
            if name.startswith("motor_tau") and not self.has_motor_lag:
                continue
            out[name] = value.tolist() if isinstance(value, np.ndarray) else value
        if self.layout != "plus":
            out["layout"] = self.layout
        if self.inertia is not None:
            out["inertia"] = list(self.inertia)
        if self.pwm_curve is not None:
            out["pwm_curve"] = list(self.pwm_curve)
        if self.battery is not None:
            out["battery"] = self.battery._asdict()
        return out

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, QuadParams):
            return NotImplemented
        same = all(np.array_equal(getattr(self, n), getattr(other, n)) for n in FIELDS)
        return (
            same
            and self.layout == other.layout
            and self.inertia == other.inertia
            and self.pwm_curve == other.pwm_curve
            and self.battery == other.battery
        )

    def __hash__(self) -> int:
        fields = (np.asarray(getattr(self, n)).tobytes() for n in FIELDS)
        return hash((*fields, self.layout, self.inertia, self.pwm_curve, self.battery))


# Preset values and their sources: model.md section 6.
_SEED = {
    "mass": 1.0,
    "arm_length": 1.0,
    "g": 1.0,
    "k_force": 1.0,
    "k_torque": 1.0,
    "omega_min": 0.0,
}
# omega_max = 2 w_h = 1.0 is not in the author's yaml; it lets the 'high' controller run unclipped.
_SEED["omega_max"] = 2.0 * 0.5 * math.sqrt(_SEED["mass"] * _SEED["g"] / _SEED["k_force"])

_CRAZYFLIE = {
    "mass": 0.027,  # Bitcraze spec: 27 g takeoff weight
    "arm_length": 0.0397,  # gym-pybullet-drones cf2p.urdf, props at +-0.0397 m
    "g": 9.81,
    "k_force": 2.8816e-8,  # cf2p.urdf kf = 3.16e-10 N/rpm^2 * (60/2pi)^2
    "k_torque": 7.2404e-10,  # cf2p.urdf km = 7.94e-12 N m/rpm^2 * (60/2pi)^2
    "omega_min": 0.0,
}
# omega_max = sqrt(2.25) w_h: cf2p.urdf thrust-to-weight ratio 2.25.
_CRAZYFLIE["omega_max"] = 1.5 * 0.5 * math.sqrt(_CRAZYFLIE["mass"] * _CRAZYFLIE["g"] / _CRAZYFLIE["k_force"])

# The Crazyflie 2.x as flown (model.md section 11.1, each value with its source).
_RPM = 2.0 * math.pi / 60.0  # rad/s per rpm
_CF2X = {
    "mass": 0.027,  # Bitcraze spec 27 g; learning-to-fly and gym-pybullet-drones cf2x.urdf use 0.027
    "arm_length": 0.046,  # Bitcraze firmware ARM_LENGTH (centre to rotor), 92 mm motor-to-motor diagonal
    "g": 9.81,
    "k_force": 3.16e-10 / _RPM**2,  # 3.16e-10 N/rpm^2 (Foerster 2015 via gym-pybullet-drones, learning-to-fly)
    "omega_min": 0.0,
    "omega_max": 21702.0 * _RPM,  # 21,702 rpm (learning-to-fly, gym-pybullet-drones): T/W 2.25
    "motor_tau_up_s": 0.0555,  # rl-tools crazyflie parameters (2025 identification), rising
    "motor_tau_down_s": 0.2494,  # the same, falling
    "layout": "x",  # Bitcraze motor numbering, power_distribution_quadrotor.c
    "inertia": (16.571710e-6, 16.655602e-6, 29.261652e-6),  # Foerster 2015, firmware controller_lee.c
}
_CF2X["k_torque"] = 0.005965 * _CF2X["k_force"]  # torque/thrust ratio 0.005965 m (Foerster via learning-to-fly)

# The Crazyflie 2.1 identified from real flights (docs/real-data.md; configs/cf21.yaml, which
# quadcopter_env.real.identify writes from IMRCLab/crazyflie-data-collection commit
# 4d777a5aef86ec45fb957f70dddb5b7fec2dfbe5). "+-": the spread across flights (or stand bootstrap resamples).
_CF21 = {
    "mass": 3.470000e-02,  # brushed_flights/README.md: 34.7 g with the RPM and micro-SD decks
    "arm_length": 4.600000e-02,  # Bitcraze firmware ARM_LENGTH, as cf2x
    "g": 9.810000e00,
    "k_force": 1.985843e-08,  # flights jana00-06, 20, 23-25 (thrust k w^2 on the logged rotor speeds)
    "k_torque": 1.058953e-10,  # the same flights' yaw acceleration
    "omega_min": 0.0,
    "omega_max": 3.011119e03,  # largest motor trim x the stand curve at full PWM and 3.7 V
    "motor_tau_up_s": 6.013995e-02,  # first-order lag of the logged rotor speeds on the PWM curve, rising
    "motor_tau_down_s": 1.101811e-01,  # the same, falling
    "layout": "x",  # Bitcraze motor numbering M1..M4
    "inertia": (2.338986e-05, 2.510613e-05, 4.130086e-05),  # I_xx, I_yy from the flights; I_zz: cf2x's I_zz/I_xx
    "pwm_curve": (4.199425e02, 5.531770e02, 4.360102e01),  # stand system-id/data/cf21_bitcraze2021/cf2.1-stock-prop.csv
    # battery_voltage_v="sag" (quadcopter_env.real.battery): the stand's current, the flights' pm.vbatMV
    "battery": Battery(
        open_circuit_v=3.875712e00,  # mean start of jana00-04 (jana05, 06: PWM not driving rotors; jana20 on: no vbat)
        resistance_ohm=1.638924e-01,  # the flights' sag above 0.5 Hz
        lag_s=2.000000e-02,  # the voltage's lag behind the current (lowers the sag's RMS by 21 %)
        charge_per_volt_c=2.162284e03,  # the flights' drift against the charge drawn
        idle_current_a=2.653808e-01,  # the stand's i[A] against its PWM
        motor_current_a=1.934090e-01,
        motor_current2_a=7.978151e-01,
    ),
}
#: The cf21 preset's identification uncertainties (configs/cf21.yaml's ``+-``, same units as the fields): the
#: standard deviation across flights (or stand bootstrap resamples) of each identified field.
CF21_UNCERTAINTY: dict[str, float] = {
    "k_force": 2.31e-10,
    "k_torque": 2.98e-11,
    "omega_max": 21.7,
    "motor_tau_up_s": 0.0249,
    "motor_tau_down_s": 0.0583,
}

PRESETS: dict[str, QuadParams] = {
    "seed": QuadParams(**_SEED, source="preset 'seed'"),
    # The '+' variant of the Crazyflie with the paper's point-mass inertia and instant motors.
    "crazyflie": QuadParams(**_CRAZYFLIE, source="preset 'crazyflie'"),
    "cf2x": QuadParams(**_CF2X, source="preset 'cf2x'"),
    "cf21": QuadParams(**_CF21, source="preset 'cf21'"),
}


# Keys that are not one number: QuadParams checks them and names the source.
_NON_NUMERIC = ("layout", "inertia", "pwm_curve", "battery")


def params_from_mapping(values: Mapping[str, Any], source: str = "mapping") -> QuadParams:
    """Build :class:`QuadParams` from a mapping of field names (or the author's ``model.yaml`` names).

    Unknown keys, missing keys and non-numeric values raise ``ValueError`` naming the key and ``source``.
    ``omega_max`` is required, except in the original author's ``model.yaml`` format (only its keys), which
    has no motor limit: there the motors may spin up to twice the hover speed (model.md section 6).
    """
    fields: dict[str, Any] = {}
    for key, value in values.items():
        name = AUTHOR_KEYS.get(key, key)
        if name not in (*FIELDS, *_NON_NUMERIC):
            known = ", ".join((*FIELDS, *_NON_NUMERIC, *AUTHOR_KEYS))
            raise ValueError(f"unknown key {key!r} in {source}; known keys: {known}")
        if name in fields:
            raise ValueError(f"key {key!r} in {source} sets {name!r} a second time")
        if name in _NON_NUMERIC:
            fields[name] = value  # QuadParams checks them and names the source
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(
                f"key {key!r} in {source} must be a number, got {value!r} "
                "(write exponents with a dot, e.g. 1.0e-3, so YAML reads a float)"
            )
        if not math.isfinite(value):
            raise ValueError(f"key {key!r} in {source} must be finite, got {value!r}")
        fields[name] = float(value)
    missing = [n for n in ("mass", "arm_length", "g", "k_force", "k_torque") if n not in fields]
    if missing:
        raise ValueError(f"{source} is missing the key(s) {', '.join(missing)}")
    fields.setdefault("omega_min", 0.0)
    defaulted = "omega_max" not in fields
    if defaulted:
        # The author's file has no motor limit: allow 2 w_h = sqrt(m g / k) (model.md section 6).
        m, g, k = fields["mass"], fields["g"], fields["k_force"]
        if m > 0 and k > 0 and g == 0:
            raise ValueError(f"{source} needs omega_max: with g = 0 there is no hover speed to default to")
        # With a bad mass, g or k_force, QuadParams below names that key (it checks omega_max last).
        fields["omega_max"] = math.sqrt(m * g / k) if m > 0 and k > 0 and g > 0 else math.nan
    params = QuadParams(**fields, source=source)  # names a bad value first
    if defaulted and not set(values) <= set(AUTHOR_KEYS):
        raise ValueError(
            f"{source} has no omega_max, the motors' top speed (rad/s): add it (twice the hover speed would be "
            f"omega_max: {2 * params.omega_hover:.6g}); only the author's model.yaml format defaults it"
        )
    return params.check_can_lift()


def read_yaml_mapping(path: str | Path, what: str) -> Mapping[str, Any]:
    """The top-level mapping of a YAML file; ``ValueError`` naming the file if it is not one."""
    import yaml

    path = Path(path)
    try:
        data = yaml.load(path.read_text(), Loader=_unique_key_loader())
    except yaml.YAMLError as err:
        raise ValueError(f"{path} is not valid YAML: {' '.join(str(err).split())}") from err
    if not isinstance(data, Mapping):
        raise ValueError(f"{path} must hold a mapping of {what}, got {type(data).__name__}")
    return data


_UNIQUE_KEY_LOADER: Any = None


def _unique_key_loader() -> Any:
    """A ``yaml.SafeLoader`` that refuses a mapping with a key given twice (PyYAML keeps the last silently)."""
    global _UNIQUE_KEY_LOADER
    if _UNIQUE_KEY_LOADER is None:
        import yaml

        class UniqueKeyLoader(yaml.SafeLoader):
            def construct_mapping(self, node: Any, deep: bool = False) -> Any:
                seen = set()
                for key_node, _ in node.value:
                    key = self.construct_object(key_node, deep=deep)
                    if key in seen:
                        raise yaml.constructor.ConstructorError(
                            None, None, f"key {key!r} is given twice (remove one)", key_node.start_mark
                        )
                    seen.add(key)
                return super().construct_mapping(node, deep)

        _UNIQUE_KEY_LOADER = UniqueKeyLoader
    return _UNIQUE_KEY_LOADER


def load_params(path: str | Path) -> QuadParams:
    """Load :class:`QuadParams` from a YAML file (our field names or the author's ``model.yaml`` names)."""
    return params_from_mapping(read_yaml_mapping(path, "parameter names to numbers"), source=str(path))


def resolve_params(model: str | Path | QuadParams) -> QuadParams:
    """Turn a preset name, a YAML path or a :class:`QuadParams` into :class:`QuadParams`."""
    if isinstance(model, QuadParams):
        return model
    if isinstance(model, str) and model in PRESETS:
        return PRESETS[model]
    if isinstance(model, (str, Path)) and Path(model).suffix in (".yaml", ".yml"):
        if not Path(model).is_file():
            raise ValueError(f"model file {model!s} does not exist")
        return load_params(model)
    raise ValueError(f"model={model!r} is neither a preset ({', '.join(PRESETS)}), a .yaml path, nor a QuadParams")
