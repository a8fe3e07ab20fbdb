"""The realism options of ``Quadcopter-v0``: parsing, validation and packing for the compiled step.

Each option is off by default, and with all of them off the env is exactly the paper's ideal vehicle.
The options are read once at construction into frozen dataclasses (bad values raise one ``ValueError``
line naming the option and what it allows), then packed into one float64 array with the named columns
``O_*`` that the step kernel (:mod:`quadcopter_env.engine.simulator`) reads. The kernel keeps each vehicle's
realism state (the episode's drawn parameters, its disturbance, its motor speeds, its observation
buffers) in one float64 row with the named columns ``V_*``; model.md section 11 gives the equations.

============================  ===========================================================================
keyword                       meaning
============================  ===========================================================================
``disturbance``               None, ``"l2f"`` or a mapping of :class:`Disturbance` fields: a constant
                              force (N, frame N) and torque (N m, frame C) drawn per episode, plus an
                              optional Ornstein-Uhlenbeck gust force
``observation``               ``"euler"`` (default), ``"rotation_matrix"`` or ``"imu"``
``action_history``            K >= 0: the last K actions appended to the observation, oldest first
``position_error_integral``   None, or a bound b > 0 (m s): the integral of the observed position error
                              (``sum e dt`` over the episode, each axis clipped to ``+-b``, 0 at the
                              start) appended after the measurement, before the action history
``position_error_integral_    None, or r > 0 (m): the integral adds the error only while the observed
radius_m``                    position error is within r of the target (conditional integration: no
                              windup while far away, as after a throw); None: always
``observation_noise``         None, ``"l2f"`` or a mapping of :class:`ObservationNoise` fields
``observation_delay_steps``   k >= 0: the policy sees the measurement of k control steps ago; ``"radio"``:
                              the k of a policy flown from a PC over the radio (:func:`radio_delay_steps`)
``randomize``                 None, ``"cf2x"``, ``"cf21"`` or a mapping of parameter name to ``(low, high)``
                              (:data:`RANDOMIZE_PROFILES`)
``imu``                       :class:`~quadcopter_env.sim.sensors.SensorConfig` of the ``"imu"`` observation
``battery_voltage_v``         None, or V > 0: the constant battery voltage of ``action="pwm"`` on a model with
                              a stand PWM curve (``cf21``); None: 3.7 V; ``"sag"``: the model's battery
                              under load (:mod:`quadcopter_env.actuators.pwm`)
``gyro_lpf_hz``               None, ``"firmware"`` (80 Hz) or a cut-off in (0, 500) Hz: ``action="ctbr"``'s
                              rate loop reads the firmware's low-pass-filtered gyro, not the true rates
                              (:mod:`quadcopter_env.actuators.ctbr`)
``setpoint_thrust_cap``       None, ``"rpyt"`` (0 below 1000, at most 60000 counts: the legacy setpoint
                              packet's) or a cap in (0, 65535] counts: ``action="ctbr"``'s thrust command
                              limited as the firmware's commander limits it
============================  ===========================================================================
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from quadcopter_env.actuators.crazyflie_firmware import (
    BATTERY_NOMINAL_V,
    GYRO_LPF_CUTOFF_HZ,
    GYRO_LPF_SAMPLE_HZ,
    RPYT_MAX_THRUST,
    RPYT_MIN_THRUST,
    UINT16_MAX,
)
from quadcopter_env.layout import (  # noqa: F401 (V_* re-exported: the vehicle columns the envs read here)
    MEASUREMENT_SIZES,
    MEASUREMENTS,
    OBSERVATION_MODES,
    OPTIONS,
    RANDOMIZABLE,
    V_DIST,
    V_HOVER_ACTION,
    V_MOTOR,
    V_OMEGA_HOVER,
    Layout,
    observation_layout,
    vehicle_width,
)
from quadcopter_env.physics.params import CF21_UNCERTAINTY, PRESETS, QuadParams
from quadcopter_env.sim.sensors import SensorConfig, noise_sigmas

#: Entries of each mode's measurement, by name (units in the names): :data:`quadcopter_env.layout.MEASUREMENTS`.
MEASUREMENT_NAMES: dict[str, tuple[str, ...]] = {mode: m.names() for mode, m in MEASUREMENTS.items()}

#: Quantities ``randomize`` can draw, each uniformly in its ``(low, high)`` per episode, in draw order.
#: ``inertia_scale`` multiplies the nominal inertia; ``thrust_to_weight`` sets ``omega_max`` so that four
#: motors at full speed lift that multiple of the drawn weight.
# RANDOMIZABLE and the packed rows (OPTIONS, its columns O_*; VEHICLE, its columns V_*) are declared in
# quadcopter_env.layout.


def _number(value: Any, name: str, what: str, lower: float = 0.0, strict: bool = False) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if ok:
        value = float(value)
        ok = math.isfinite(value) and (value > lower if strict else value >= lower)
    if not ok:
        bound = ">" if strict else ">="
        raise ValueError(f"{name} must be a finite number {bound} {lower:g} ({what}), got {value!r}")
    return value


def _integral_radius(radius: Any, bound: Any) -> float | None:
    if radius is None:
        return None
    if bound is None:
        raise ValueError(
            "position_error_integral_radius_m needs position_error_integral (the integral it conditions): "
            f"give position_error_integral=b, or leave the radius None (got {radius!r})"
        )
    return _number(
        radius,
        "position_error_integral_radius_m",
        "the distance to the target within which the integral adds the error, m; None: always",
        strict=True,
    )


def _count(value: Any, name: str, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be an integer >= 0 ({what}), got {value!r}")
    return int(value)


#: A cflib log block at 100 Hz (``LogConfig(period_in_ms=10)``): the firmware sends the block at each period
#: (log.c, its timer), so a policy on its own clock reads a sample up to one period old (s).
RADIO_LOG_PERIOD_S = 0.010
#: The radio's round trip, the log packet down and the setpoint up (s): the bound the firmware's maintainers
#: expect of the echo test (bitcraze/crazyflie-firmware issue #435, "less than 10 ms", with outliers to 80-90 ms).
RADIO_ROUND_TRIP_S = 0.010
#: What ``observation_delay_steps="radio"`` assumes from the measurement to the setpoint's effect (s).
RADIO_LATENCY_S = RADIO_LOG_PERIOD_S + RADIO_ROUND_TRIP_S


def radio_delay_steps(control_hz: float) -> int:
    """``observation_delay_steps="radio"``: :data:`RADIO_LATENCY_S` in control steps at ``control_hz``, rounded
    (half up), at least 1 (2 at 100 Hz)."""
    return max(1, math.floor(RADIO_LATENCY_S * control_hz + 0.5))


def _delay_steps(value: Any, control_hz: Any) -> int:
    if isinstance(value, str):
        if value != "radio":
            raise ValueError(f"observation_delay_steps must be an integer >= 0 or 'radio', got {value!r}")
        hz = _number(control_hz, "control_hz", "the control rate that 'radio' delays are counted in, Hz", strict=True)
        return radio_delay_steps(hz)
    return _count(value, "observation_delay_steps", "control steps, or 'radio'")


def _gyro_lpf_hz(value: Any) -> float | None:
    if value is None:
        return None
    if value == "firmware":
        return GYRO_LPF_CUTOFF_HZ
    nyquist = GYRO_LPF_SAMPLE_HZ / 2.0
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if not ok or not (0.0 < float(value) < nyquist):
        raise ValueError(
            f"gyro_lpf_hz must be None, 'firmware' ({GYRO_LPF_CUTOFF_HZ:g} Hz) or a cut-off in (0, {nyquist:g}) Hz "
            f"(the filter samples at {GYRO_LPF_SAMPLE_HZ:g} Hz), got {value!r}"
        )
    return float(value)


def _thrust_cap(value: Any) -> tuple[float, float] | None:
    if value is None:
        return None
    if value == "rpyt":
        return RPYT_MIN_THRUST, RPYT_MAX_THRUST
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if not ok or not (0.0 < float(value) <= UINT16_MAX):
        raise ValueError(
            f"setpoint_thrust_cap must be None, 'rpyt' (the legacy setpoint packet: 0 below "
            f"{RPYT_MIN_THRUST:.0f}, at most {RPYT_MAX_THRUST:.0f} counts) or a cap in (0, 65535] counts, got {value!r}"
        )
    return 0.0, float(value)


def _fields_from(cls: type, value: Any, name: str, profiles: Mapping[str, Any]) -> Any:
    """None, a profile name, an instance of ``cls`` or a mapping of its fields -> an instance or None."""
    if value is None or isinstance(value, cls):
        return value
    if isinstance(value, str):
        if value not in profiles:
            raise ValueError(
                f"{name} must be None, one of {', '.join(map(repr, profiles))} or a mapping, got {value!r}"
            )
        return profiles[value]
    if not isinstance(value, Mapping):
        raise ValueError(f"{name} must be None, one of {', '.join(map(repr, profiles))} or a mapping, got {value!r}")
    known = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(value) - set(known))
    if unknown:
        raise ValueError(f"unknown {name} key(s) {unknown}; known keys: {', '.join(known)}")
    return cls(**value)


@dataclasses.dataclass(frozen=True)
class Disturbance:
    """External force and torque (model.md section 11.4).

    Attributes:
        force_sigma_N: sigma of each axis of the constant force (N, frame N), drawn at each reset.
        torque_sigma_Nm: sigma of each axis of the constant torque (N m, frame C), drawn at each reset.
        gust_sigma_N: stationary sigma of the Ornstein-Uhlenbeck gust force per axis (N, frame N); 0: none.
        gust_tau_s: correlation time of the gust (s).
        relative_force: if True, ``force_sigma_N`` is a fraction of the nominal weight ``m g``.
    """

    force_sigma_N: float = 0.0
    torque_sigma_Nm: float = 0.0
    gust_sigma_N: float = 0.0
    gust_tau_s: float = 1.0
    relative_force: bool = False

    def __post_init__(self) -> None:
        for name, what in (("force_sigma_N", "N"), ("torque_sigma_Nm", "N m"), ("gust_sigma_N", "N")):
            object.__setattr__(self, name, _number(getattr(self, name), f"disturbance {name}", what))
        object.__setattr__(self, "gust_tau_s", _number(self.gust_tau_s, "disturbance gust_tau_s", "s", strict=True))
        if not isinstance(self.relative_force, bool):
            raise ValueError(f"disturbance relative_force must be True or False, got {self.relative_force!r}")


#: Learning-to-Fly's disturbance: force sigma 5% of the weight (0.027 * 9.81 / 20 N for its 27 g
#: vehicle), torque sigma 2.65e-5 N m, both constant per episode; no gust.
DISTURBANCE_PROFILES: dict[str, Disturbance] = {
    "l2f": Disturbance(force_sigma_N=0.05, torque_sigma_Nm=2.65e-5, relative_force=True),
}


@dataclasses.dataclass(frozen=True)
class ObservationNoise:
    """Gaussian measurement noise added each step (sigma per entry; model.md section 11.5).

    Attributes:
        position_m: position error entries (m).
        orientation: Euler angles (rad) or rotation-matrix entries (unitless); unused by ``"imu"``.
        velocity_m_s: velocity entries (m/s).
        angular_velocity_rad_s: Euler rates or body rates (rad/s); the ``"imu"`` gyro has its own noise.
    """

    position_m: float = 0.0
    orientation: float = 0.0
    velocity_m_s: float = 0.0
    angular_velocity_rad_s: float = 0.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _number(getattr(self, f.name), f"observation_noise {f.name}", "sigma"))


#: Learning-to-Fly's observation noise (its parameters.h): 1 mm, 1e-3, 2 mm/s, 2e-3 rad/s.
NOISE_PROFILES: dict[str, ObservationNoise] = {
    "l2f": ObservationNoise(position_m=1e-3, orientation=1e-3, velocity_m_s=2e-3, angular_velocity_rad_s=2e-3),
}

#: How many standard deviations of the identification the ``"cf21"`` ranges span on each side.
IDENTIFIED_SIGMAS = 3.0


def identified_ranges(
    params: QuadParams, uncertainty: dict[str, float], sigmas: float = IDENTIFIED_SIGMAS
) -> dict[str, tuple[float, float]]:
    """The ``randomize`` ranges of an identified model: ``n exp(-+ k s / n)`` with ``k = sigmas``.

    ====================  ======================================  ==========================================
    quantity              nominal ``n``                           relative sigma ``s / n``
    ====================  ======================================  ==========================================
    ``k_force``,          the model's field                       the field's uncertainty over ``n``
    ``k_torque``,
    ``motor_tau_up_s``,
    ``motor_tau_down_s``
    ``thrust_to_weight``  ``(omega_max / omega_hover)^2``         ``2 x`` omega_max's uncertainty over it
    ====================  ======================================  ==========================================

    The uncertainty is the spread across flights (or stand resamples), so the range covers the flights; taken on
    the log it stays positive where ``k`` sigmas exceed the value (the motor time constants) and is ``n -+ k s``
    to first order where they are small. Quantities without an uncertainty (mass, arm, inertia) are not drawn.
    """
    relative = {name: uncertainty[name] / float(getattr(params, name)) for name in RANDOMIZABLE if name in uncertainty}
    nominal = {name: float(getattr(params, name)) for name in relative}
    if "omega_max" in uncertainty:
        relative["thrust_to_weight"] = 2.0 * uncertainty["omega_max"] / float(params.omega_max)
        nominal["thrust_to_weight"] = float(params.omega_max / params.omega_hover) ** 2
    return {
        name: (nominal[name] * math.exp(-sigmas * relative[name]), nominal[name] * math.exp(sigmas * relative[name]))
        for name in RANDOMIZABLE
        if name in relative
    }


#: Named ranges: ``"cf2x"``, Crazyflie-scale ranges of rl-tools' l2f ``parameters/default.h`` comments (mass, motor
#: time constants, thrust-to-weight) and RotorPy's k_eta range (+-8.7% around its nominal) applied to k_force;
#: ``"cf21"``, the ``cf21`` preset's identification (:func:`identified_ranges` of
#: :data:`~quadcopter_env.physics.params.CF21_UNCERTAINTY`).
RANDOMIZE_PROFILES: dict[str, dict[str, tuple[float, float]]] = {
    "cf2x": {
        "mass": (0.027, 0.031),
        "k_force": (2.8816e-8 * 2.1 / 2.3, 2.8816e-8 * 2.5 / 2.3),
        "motor_tau_up_s": (0.05, 0.09),
        "motor_tau_down_s": (0.07, 0.3),
        "thrust_to_weight": (1.5, 2.0),
    },
    "cf21": identified_ranges(PRESETS["cf21"], CF21_UNCERTAINTY),
}


def _randomize(value: Any) -> dict[str, tuple[float, float]] | None:
    if value is None:
        return None
    if isinstance(value, str):
        if value not in RANDOMIZE_PROFILES:
            raise ValueError(f"randomize must be None, one of {', '.join(map(repr, RANDOMIZE_PROFILES))} or a mapping")
        return dict(RANDOMIZE_PROFILES[value])
    if not isinstance(value, Mapping) or not value:
        raise ValueError(
            f"randomize must be None, a profile name or a non-empty mapping of name to (low, high), got {value!r}"
        )
    out: dict[str, tuple[float, float]] = {}
    for key, pair in value.items():
        if key not in RANDOMIZABLE:
            raise ValueError(f"unknown randomize key {key!r}; known keys: {', '.join(RANDOMIZABLE)}")
        try:
            lo, hi = (float(v) for v in pair)
        except (TypeError, ValueError):
            lo, hi = math.nan, math.nan
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
            raise ValueError(f"randomize {key!r} must be a pair (low, high) with 0 < low <= high, got {pair!r}")
        out[key] = (lo, hi)
    return out


#: The ``"imu"`` observation's sensor: +-2000 dps and +-8 g full scale (what a flying vehicle needs;
#: the Crazyflie's firmware runs its gyro at 2000 dps), datasheet noise at the 100 Hz Nyquist band.
DEFAULT_IMU = SensorConfig(gyro_fs_sel=3, accel_fs_sel=2, noise="datasheet")

#: The realism keywords of the env and their defaults.
KEYWORDS: tuple[str, ...] = (
    "disturbance",
    "observation",
    "action_history",
    "position_error_integral",
    "position_error_integral_radius_m",
    "observation_noise",
    "observation_delay_steps",
    "randomize",
    "imu",
    "battery_voltage_v",
    "gyro_lpf_hz",
    "setpoint_thrust_cap",
)
#: The realism keywords only ``action="ctbr"`` reads (its rate loop and its setpoint).
CTBR_KEYWORDS: tuple[str, ...] = ("gyro_lpf_hz", "setpoint_thrust_cap")


@dataclasses.dataclass(frozen=True, eq=False)
class RealismSettings:
    """The validated realism options of one env (all off by default)."""

    disturbance: Disturbance | None = None
    observation: str = "euler"
    action_history: int = 0
    position_error_integral: float | None = None
    position_error_integral_radius_m: float | None = None
    observation_noise: ObservationNoise | None = None
    observation_delay_steps: int = 0
    randomize: dict[str, tuple[float, float]] | None = None
    imu: SensorConfig = DEFAULT_IMU
    battery_voltage_v: float | str | None = None  #: None, volts, or "sag"
    gyro_lpf_hz: float | None = None
    setpoint_thrust_cap: tuple[float, float] | None = None  #: the thrust limits (counts): below the first 0

    @classmethod
    def from_kwargs(
        cls,
        disturbance: Any = None,
        observation: Any = "euler",
        action_history: Any = 0,
        position_error_integral: Any = None,
        position_error_integral_radius_m: Any = None,
        observation_noise: Any = None,
        observation_delay_steps: Any = 0,
        randomize: Any = None,
        imu: Any = DEFAULT_IMU,
        battery_voltage_v: Any = None,
        gyro_lpf_hz: Any = None,
        setpoint_thrust_cap: Any = None,
        control_hz: Any = None,
    ) -> RealismSettings:
        """The validated settings of the realism keywords; ``control_hz`` (the env's, not a realism keyword)
        counts the ``observation_delay_steps="radio"`` delay."""
        if observation not in OBSERVATION_MODES:
            raise ValueError(
                f"observation must be one of {', '.join(map(repr, OBSERVATION_MODES))}, got {observation!r}"
            )
        if not isinstance(imu, SensorConfig):
            raise ValueError(f"imu must be a quadcopter_env.sim.sensors.SensorConfig, got {imu!r}")
        return cls(
            disturbance=_fields_from(Disturbance, disturbance, "disturbance", DISTURBANCE_PROFILES),
            observation=observation,
            action_history=_count(action_history, "action_history", "the number of past actions observed"),
            position_error_integral=None
            if position_error_integral is None
            else _number(
                position_error_integral,
                "position_error_integral",
                "the clip bound of each axis of the observed position error integral, m s; None: off",
                strict=True,
            ),
            position_error_integral_radius_m=_integral_radius(
                position_error_integral_radius_m, position_error_integral
            ),
            observation_noise=_fields_from(ObservationNoise, observation_noise, "observation_noise", NOISE_PROFILES),
            observation_delay_steps=_delay_steps(observation_delay_steps, control_hz),
            randomize=_randomize(randomize),
            imu=imu,
            battery_voltage_v=battery_voltage_v
            if battery_voltage_v is None or (isinstance(battery_voltage_v, str) and battery_voltage_v == "sag")
            else _number(
                battery_voltage_v,
                "battery_voltage_v",
                f"the battery voltage, V; None: {BATTERY_NOMINAL_V:g} V; or 'sag': the model's battery under load",
                strict=True,
            ),
            gyro_lpf_hz=_gyro_lpf_hz(gyro_lpf_hz),
            setpoint_thrust_cap=_thrust_cap(setpoint_thrust_cap),
        )

    @property
    def any(self) -> bool:
        """Whether any option is on (else the kernel runs the paper's path, bit for bit as before)."""
        return (
            self.disturbance is not None
            or self.observation != "euler"
            or self.action_history > 0
            or self.position_error_integral is not None
            or self.observation_noise is not None
            or self.observation_delay_steps > 0
            or self.randomize is not None
        )

    @property
    def measurement_size(self) -> int:
        return MEASUREMENT_SIZES[self.observation]

    @property
    def integral_size(self) -> int:
        """Entries of the position error integral in the observation (3 or 0)."""
        return 0 if self.position_error_integral is None else 3

    @property
    def observation_layout(self) -> Layout:
        """The observation's blocks: one measurement, the position error integral, then the action history."""
        return self.observation_layout_with(None)

    def observation_layout_with(self, task: Layout | None) -> Layout:
        """The observation's blocks with the task's (its ``OBSERVATION``) after the measurement."""
        integral = self.position_error_integral is not None
        return observation_layout(self.observation, integral, self.action_history, task)

    @property
    def obs_size(self) -> int:
        """Observation length: one measurement, the position error integral, then the action history."""
        return self.observation_layout.size

    @property
    def vehicle_width(self) -> int:
        """Columns of a vehicle row (``V_*`` and the buffers)."""
        return vehicle_width(self.measurement_size, self.observation_delay_steps, self.action_history)

    def check_params(self, params: QuadParams) -> None:
        """Reject combinations the options cannot apply to (at construction)."""
        if self.randomize is None:
            return
        taus = {"motor_tau_up_s", "motor_tau_down_s"} & set(self.randomize)
        if taus and len(taus) == 1:
            raise ValueError("randomize: give both motor_tau_up_s and motor_tau_down_s, or neither")

    def options_array(self, params: QuadParams, dt: float) -> np.ndarray:
        """The packed options row (:data:`~quadcopter_env.layout.OPTIONS`, columns ``O_*``) for the kernel."""
        accel_sigma_g, gyro_sigma_dps = noise_sigmas(self.imu, dataclasses.replace(params, g=9.81))
        blocks: dict[str, Any] = {
            "any": 1.0 if self.any else 0.0,
            "observation_mode": OBSERVATION_MODES.index(self.observation),
            "measurement_size": self.measurement_size,
            "delay_steps": self.observation_delay_steps,
            "action_history": self.action_history,
            "accel_lsb_per_g": self.imu.accel_lsb_per_g,
            "gyro_lsb_per_dps": self.imu.gyro_lsb_per_dps,
            "accel_sigma_g": float(np.max(accel_sigma_g)),
            "gyro_sigma_dps": float(np.max(gyro_sigma_dps)),
            "randomize_ranges": np.nan,  # NaN: not drawn
            "integral_bound_m_s": 0.0 if self.position_error_integral is None else self.position_error_integral,
            "integral_radius_m": (
                math.inf if self.position_error_integral_radius_m is None else self.position_error_integral_radius_m
            ),
            "control_dt_s": dt,
        }
        d = self.disturbance
        if d is not None:
            weight = float(np.mean(np.asarray(params.mass) * np.asarray(params.g)))
            decay = math.exp(-dt / d.gust_tau_s)
            blocks.update(
                disturbance=1.0,
                force_sigma_N=d.force_sigma_N * (weight if d.relative_force else 1.0),
                torque_sigma_Nm=d.torque_sigma_Nm,
                gust_sigma_N=d.gust_sigma_N,
                gust_decay=decay,
                gust_drive_N=d.gust_sigma_N * math.sqrt(1.0 - decay * decay),
            )
        n = self.observation_noise
        if n is not None:
            blocks.update(
                noise=1.0,
                noise_position_m=n.position_m,
                noise_orientation=n.orientation,
                noise_velocity_m_s=n.velocity_m_s,
                noise_angular_velocity_rad_s=n.angular_velocity_rad_s,
            )
        if self.randomize is not None:
            ranges = np.full((len(RANDOMIZABLE), 2), np.nan)
            for j, name in enumerate(RANDOMIZABLE):
                if name in self.randomize:
                    ranges[j] = self.randomize[name]
            blocks.update(randomize=1.0, randomize_ranges=ranges.ravel())
        return OPTIONS.pack(**blocks)
