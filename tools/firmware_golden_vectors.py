"""Golden vectors of the Crazyflie firmware's rate controller and power distribution, from its own compiled C code.

Imports the firmware's Python bindings (the SWIG module ``cffirmware`` that bitcraze/crazyflie-firmware builds
with ``make bindings_python``, for the CF2 platform: ``make cf2_defconfig`` first), drives them with random
inputs drawn from a fixed seed and writes what they return to ``tests/data/firmware_golden.npz``, which
tests/test_firmware_golden.py compares the project's transcription with. It imports nothing of the project,
so the vectors are the firmware's alone::

    tools/build_firmware_bindings.sh            # prints <firmware>/build
    PYTHONPATH=<firmware>/build python tools/firmware_golden_vectors.py

============================  =============================================================================
vectors (npz key or prefix)   what they hold
============================  =============================================================================
``pid_``                      ``controllerPid`` calls, one per main-loop tick (1000 Hz), in sequences that
                              carry the controller's state (its statics) and the caller's ``control_t``
                              between calls: the inputs (tick, setpoint thrust and roll/pitch/yaw rates in
                              modeVelocity, gyro, estimated yaw), the outputs (``control``'s thrust and int16
                              roll, pitch, yaw) and the motors of ``powerDistribution`` +
                              ``powerDistributionCap`` of that control
``pid_yaw_rate_desired_dps``  the yaw rate (deg/s) the firmware's yaw rate PID was set to at each executed
                              tick (NaN between): in rate mode controllerPid integrates the yaw rate setpoint
                              into a yaw angle and its yaw *attitude* PID makes the rate; reconstructed here
                              in float32 (:class:`_Shadow`), which must give the firmware's int16 outputs bit
                              for bit or the script stops
``mix_``                      ``powerDistribution`` (controlModeLegacy) of random controls, then
                              ``powerDistributionCap``: uncapped int32 motors, capped PWM, the cap flag
``cap_``                      ``powerDistributionCap`` alone, of random uncapped int32 motors
``lpf_``                      the sensor drivers' gyro filter (filter.c): ``lpf2pInit`` at 1000 Hz and each
                              cut-off of ``lpf_cutoff_hz`` (its coefficients a1, a2, b0, b1, b2), then one
                              sequence of samples per cut-off through ``lpf2pApply`` (the first through
                              ``lpf2pReset``; steps, a chirp, noise and one NaN). The bindings compile filter.c
                              into the module but do not wrap it, so it is called through ctypes
``meta``                      JSON: the firmware commit, the functions, the seed, every input the script sets
============================  =============================================================================

Every sequence starts with a tick at thrust 0: the commit has no ``controllerPidReset``, and a call whose thrust
is 0 is what resets the controller (controllerPidReinitialize, the yaw setpoint to the estimate), so each
sequence starts from a known state whatever ran before. The gains are the compiled defaults of
``platform_defaults_cf2.h`` (the bindings cannot set parameters); ``meta`` records every input the script sets.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import sys
from pathlib import Path

import numpy as np

#: The commit the project's transcription follows (quadcopter_env.actuators.crazyflie_firmware.FIRMWARE_COMMIT).
FIRMWARE_COMMIT = "2a18fc299d7b48cf094d26c38a79f33dec64b5d7"

try:
    import cffirmware
except ImportError:
    sys.exit(
        "build the firmware's Python bindings (bitcraze/crazyflie-firmware, `make bindings_python`, commit "
        f"{FIRMWARE_COMMIT}) and put it on PYTHONPATH"
    )

SEED = 20260432
OUT_PATH = Path(__file__).resolve().parents[1] / "tests" / "data" / "firmware_golden.npz"
F32 = np.float32
#: controller_pid.c ATTITUDE_UPDATE_DT: (float)(1.0f / ATTITUDE_RATE), s.
DT_S = F32(1.0) / F32(500.0)
#: The executed ticks: RATE_DO_EXECUTE(ATTITUDE_RATE, tick) with RATE_MAIN_LOOP 1000 Hz.
TICKS_PER_RATE_UPDATE = 2
#: The rate-mode maxima of crtp_commander_generic.c (deg/s), the setpoints' range.
MAX_RATE_DPS = (720.0, 720.0, 400.0)
#: platform_defaults_cf2.h: the rate PIDs (kp, ki, kd, integral limit) and the yaw attitude PID.
RATE_GAINS = ((250.0, 500.0, 2.5, 33.3), (250.0, 500.0, 2.5, 33.3), (120.0, 16.7, 0.0, 166.7))
YAW_ATTITUDE_GAINS = (6.0, 1.0, 0.35, 360.0)
INT16_MAX = 32767
UINT32_SPAN = 2**32


class _Pid32:
    """pid.c's pidUpdate in float32, the D filter off and no feed-forward (the CF2 defaults), to check the
    reconstruction of the yaw rate setpoint against the firmware's outputs."""

    def __init__(self, gains: tuple[float, float, float, float], yaw_angle: bool) -> None:
        self.kp, self.ki, self.kd, self.i_limit = (F32(g) for g in gains)
        self.yaw_angle = yaw_angle
        self.reset(F32(0.0))

    def reset(self, actual: np.float32) -> None:
        self.previous, self.integ = F32(actual), F32(0.0)

    def update(self, desired: np.float32, measured: np.float32) -> np.float32:
        error = F32(desired - measured)
        if self.yaw_angle:
            error = _wrap180(error)
        output = F32(0.0) + F32(self.kp * error)
        delta = F32(-(measured - self.previous))
        if self.yaw_angle:
            delta = _wrap180(delta)
        deriv = F32(delta / DT_S)
        if np.isnan(deriv):
            deriv = F32(0.0)
        output = F32(output + F32(self.kd * deriv))
        self.integ = F32(self.integ + F32(error * DT_S))
        self.integ = min(self.i_limit, max(-self.i_limit, self.integ))
        output = F32(output + F32(self.ki * self.integ))
        self.previous = F32(measured)
        return output


def _wrap180(angle: np.float32) -> np.float32:
    """pidUpdate's single wrap of a yaw angle error into [-180, 180] (deg)."""
    if angle > F32(180.0):
        return F32(angle - F32(360.0))
    if angle < F32(-180.0):
        return F32(angle + F32(360.0))
    return angle


def _cap_angle(angle: np.float32) -> np.float32:
    """controller_pid.c capAngle (deg)."""
    while angle > F32(180.0):
        angle = F32(angle - F32(360.0))
    while angle < F32(-180.0):
        angle = F32(angle + F32(360.0))
    return angle


def _saturate_int16(value: np.float32) -> int:
    """attitude_pid_controller.c saturateSignedInt16."""
    return INT16_MAX if value > INT16_MAX else -INT16_MAX if value < -INT16_MAX else int(value)


class _Shadow:
    """controllerPid's rate-mode path in float32: the yaw angle setpoint, the yaw attitude PID, the rate PIDs."""

    def __init__(self) -> None:
        self.rate = [_Pid32(g, yaw_angle=False) for g in RATE_GAINS]
        self.yaw_attitude = _Pid32(YAW_ATTITUDE_GAINS, yaw_angle=True)
        self.yaw_desired_deg = F32(0.0)
        self.actuator_thrust = F32(0.0)
        self.outputs = (0, 0, 0)

    def reset(self, yaw_deg: np.float32) -> None:
        for pid in self.rate:
            pid.reset(F32(0.0))
        self.yaw_attitude.reset(yaw_deg)

    def call(self, tick: int, thrust, rates_dps, gyro_dps, yaw_deg) -> tuple[float, tuple[int, int, int]]:
        """One controllerPid call: the yaw rate setpoint of an executed tick (NaN otherwise) and the outputs."""
        yaw_rate_desired = F32(np.nan)
        if tick % TICKS_PER_RATE_UPDATE == 0:
            self.yaw_desired_deg = _cap_angle(_cap_angle(F32(self.yaw_desired_deg + F32(rates_dps[2] * DT_S))))
            yaw_rate_desired = self.yaw_attitude.update(self.yaw_desired_deg, yaw_deg)
            self.actuator_thrust = thrust
            desired = (rates_dps[0], rates_dps[1], yaw_rate_desired)
            measured = (gyro_dps[0], F32(-gyro_dps[1]), gyro_dps[2])
            pids = zip(self.rate, desired, measured, strict=True)
            roll, pitch, yaw = (_saturate_int16(p.update(d, m)) for p, d, m in pids)
            self.outputs = (roll, pitch, -yaw)
        if self.actuator_thrust == 0:
            self.outputs = (0, 0, 0)
            self.reset(yaw_deg)
            self.yaw_desired_deg = yaw_deg
        return yaw_rate_desired, self.outputs


def _segments(rng: np.random.Generator, calls: int, hold: tuple[int, int], draw) -> np.ndarray:
    """``calls`` rows of values from ``draw(rng)``, each held for a random number of calls in ``hold``."""
    rows = []
    while len(rows) < calls:
        rows.extend([draw(rng)] * int(rng.integers(*hold)))
    return np.asarray(rows[:calls], dtype=np.float32)


def _sequence(rng: np.random.Generator, kind: str, calls: int) -> dict[str, np.ndarray]:
    """The inputs of one sequence of controllerPid calls (deg/s, deg, counts)."""
    max_rate = np.array(MAX_RATE_DPS)
    start = int(rng.integers(0, UINT32_SPAN // 2)) * 2  # even: the first call runs the rate update, and resets
    steps = np.ones(calls, dtype=np.int64)
    if kind == "ticks":  # the loop's step jumps (a late task): odd and even gaps
        steps = rng.choice([1, 1, 1, 2, 3, 7, 10], size=calls)
    if kind == "wrap":  # stabilizerStep_t is uint32: through its wrap
        start = UINT32_SPAN - calls // 2
    ticks = (start + np.cumsum(steps) - steps[0]) % UINT32_SPAN
    if kind == "hover":  # small rate errors: nothing saturates, the float arithmetic shows
        rates = _segments(rng, calls, (20, 200), lambda r: r.uniform(-60.0, 60.0, 3))
        gyro = rates * np.float32(0.9) + rng.normal(0.0, 8.0, (calls, 3)).astype(np.float32)
        gyro[:, 1] = -gyro[:, 1]  # the firmware's pitch is -gyro.y
        thrust = _segments(rng, calls, (50, 400), lambda r: float(r.integers(25000, 50000)))
    elif kind == "windup":  # long runs of large rate errors: the integrals at their limits, then reversed
        rates = _segments(rng, calls, (300, 700), lambda r: r.choice([-1.0, 1.0], 3) * max_rate * r.uniform(0.5, 1, 3))
        gyro = rng.normal(0.0, 5.0, (calls, 3)).astype(np.float32)
        thrust = _segments(rng, calls, (calls, calls + 1), lambda r: float(r.integers(30000, 40000)))
    else:  # "random", "resets", "ticks", "wrap": anything in range, held for a few calls
        rates = _segments(rng, calls, (1, 60), lambda r: r.uniform(-max_rate, max_rate))
        if kind == "random":  # any gyro reading: mostly saturated outputs
            gyro = _segments(rng, calls, (1, 10), lambda r: r.uniform(-1000.0, 1000.0, 3))
        else:  # a vehicle that follows 10 calls late, with noise: errors of tens of deg/s
            gyro = np.roll(rates, 10, axis=0) * np.float32(0.95) + rng.normal(0.0, 20.0, (calls, 3)).astype(F32)
            gyro[:, 1] = -gyro[:, 1]
        thrust = _segments(rng, calls, (5, 120), lambda r: float(r.integers(1, 65536)))
    if kind == "resets":  # thrust 0 now and then, and the extremes of the range
        thrust = _segments(rng, calls, (2, 60), lambda r: float(r.choice([0, 0, 1, 2, 65535, r.integers(1, 65536)])))
    thrust[0] = 0.0  # each sequence starts with the reset of a thrust-0 call
    # The estimate's yaw: the gyro's integral at 1000 Hz from a random heading, wrapped to [-180, 180).
    yaw = rng.uniform(-180.0, 180.0) + np.cumsum(gyro[:, 2] * 1e-3) + rng.normal(0.0, 0.02, calls)
    yaw = ((yaw + 180.0) % 360.0 - 180.0).astype(np.float32)
    return {"tick": ticks.astype(np.uint32), "thrust": thrust, "rate_dps": rates, "gyro_dps": gyro, "yaw_deg": yaw}


def _motors(control) -> tuple[list[int], list[int], bool]:
    """powerDistribution then powerDistributionCap of ``control``: uncapped motors, PWM, the cap flag."""
    uncapped = cffirmware.motors_thrust_uncapped_t()
    cffirmware.powerDistribution(control, uncapped)
    pwm = cffirmware.motors_thrust_pwm_t()
    capped = cffirmware.powerDistributionCap(uncapped, pwm)
    u, p = uncapped.motors, pwm.motors
    return [u.m1, u.m2, u.m3, u.m4], [p.m1, p.m2, p.m3, p.m4], bool(capped)


def _run_controller(sequences: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Every call of every sequence through controllerPid; the outputs, and the float32 check of each call."""
    cffirmware.controllerPidInit()
    setpoint, sensors, state = cffirmware.setpoint_t(), cffirmware.sensorData_t(), cffirmware.state_t()
    for axis in ("roll", "pitch", "yaw"):
        setattr(setpoint.mode, axis, cffirmware.modeVelocity)  # rates; x, y, z, quat stay modeDisable
    out: dict[str, list] = {k: [] for k in ("control_thrust", "control_rpy", "motors", "yaw_rate_desired")}
    for seq in sequences:
        control, shadow = cffirmware.control_t(), _Shadow()  # the stabilizer's control_t lives across calls
        for j in range(len(seq["tick"])):
            tick, thrust = int(seq["tick"][j]), seq["thrust"][j]
            rates, gyro, yaw = seq["rate_dps"][j], seq["gyro_dps"][j], seq["yaw_deg"][j]
            setpoint.thrust = float(thrust)
            setpoint.attitudeRate.roll, setpoint.attitudeRate.pitch, setpoint.attitudeRate.yaw = map(float, rates)
            sensors.gyro.x, sensors.gyro.y, sensors.gyro.z = map(float, gyro)
            state.attitude.yaw = float(yaw)
            cffirmware.controllerPid(control, setpoint, sensors, state, tick)
            yaw_rate_desired, expected = shadow.call(tick, thrust, rates, gyro, yaw)
            got = (control.roll, control.pitch, control.yaw)
            if j > 0 and got != expected:  # the first call of a sequence resets whatever ran before
                sys.exit(f"the float32 reconstruction disagrees with controllerPid at call {j}: {expected} != {got}")
            out["control_thrust"].append(control.thrust)
            out["control_rpy"].append(got)
            out["motors"].append(_motors(control)[1])
            out["yaw_rate_desired"].append(yaw_rate_desired)
    return {
        "control_thrust": np.array(out["control_thrust"], dtype=np.float32),
        "control_rpy": np.array(out["control_rpy"], dtype=np.int16),
        "motors": np.array(out["motors"], dtype=np.uint16),
        "yaw_rate_desired_dps": np.array(out["yaw_rate_desired"], dtype=np.float32),
    }


def _run_mix(rng: np.random.Generator, count: int) -> dict[str, np.ndarray]:
    """powerDistribution (legacy) + Cap of random controls: thrust in counts with fractions, int16 torques."""
    thrust = rng.uniform(0.0, 65535.0, count).astype(np.float32)
    thrust[: count // 4] = np.round(thrust[: count // 4])  # the ctbr actuator's thrusts are whole counts
    thrust[count // 4 : count // 2] = rng.uniform(60000.0, 65535.0, count // 4)  # near the top: capping
    rpy = rng.integers(-INT16_MAX, INT16_MAX + 1, (count, 3))
    rpy[count // 2 :] = rng.integers(-3000, 3001, (count - count // 2, 3))  # small torques
    control = cffirmware.control_t()
    control.controlMode = cffirmware.controlModeLegacy
    uncapped, pwm, capped = [], [], []
    for t, (roll, pitch, yaw) in zip(thrust, rpy, strict=True):
        control.thrust, control.roll, control.pitch, control.yaw = float(t), int(roll), int(pitch), int(yaw)
        u, p, c = _motors(control)
        uncapped.append(u)
        pwm.append(p)
        capped.append(c)
    return {
        "thrust": thrust, "control_rpy": rpy.astype(np.int16), "uncapped": np.array(uncapped, dtype=np.int32),
        "motors": np.array(pwm, dtype=np.uint16), "capped": np.array(capped),
    }  # fmt: skip


def _run_cap(rng: np.random.Generator, count: int) -> dict[str, np.ndarray]:
    """powerDistributionCap of random uncapped motors, below 0 and above 65535."""
    uncapped = rng.integers(-70000, 140000, (count, 4)).astype(np.int32)
    uncapped[: count // 2] = rng.integers(-2000, 67536, (count // 2, 4))
    pwm, capped = [], []
    for row in uncapped:
        u, p = cffirmware.motors_thrust_uncapped_t(), cffirmware.motors_thrust_pwm_t()
        u.motors.m1, u.motors.m2, u.motors.m3, u.motors.m4 = map(int, row)
        capped.append(bool(cffirmware.powerDistributionCap(u, p)))
        pwm.append([p.motors.m1, p.motors.m2, p.motors.m3, p.motors.m4])
    return {"uncapped": uncapped, "motors": np.array(pwm, dtype=np.uint16), "capped": np.array(capped)}


#: The cut-offs (Hz) of the filter vectors: the gyro's (GYRO_LPF_CUTOFF_FREQ of the sensor drivers) first.
LPF_CUTOFFS_HZ = (80.0, 30.0, 200.0, 400.0)
LPF_SAMPLE_HZ = 1000.0
LPF_SAMPLES = 1500


class _Lpf2pData(ctypes.Structure):
    """filter.h lpf2pData."""

    _fields_ = [(name, ctypes.c_float) for name in ("a1", "a2", "b0", "b1", "b2", "delay_element_1", "delay_element_2")]


def _run_lpf(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """lpf2pInit, lpf2pReset and lpf2pApply of the compiled module, through ctypes (not wrapped by SWIG)."""
    lib = ctypes.CDLL(cffirmware._cffirmware.__file__)
    lib.lpf2pInit.argtypes = [ctypes.POINTER(_Lpf2pData), ctypes.c_float, ctypes.c_float]
    lib.lpf2pApply.argtypes = lib.lpf2pReset.argtypes = [ctypes.POINTER(_Lpf2pData), ctypes.c_float]
    lib.lpf2pApply.restype = lib.lpf2pReset.restype = ctypes.c_float
    t = np.arange(LPF_SAMPLES) / LPF_SAMPLE_HZ
    inputs, outputs, coefficients = [], [], []
    for _ in LPF_CUTOFFS_HZ:
        steps = _segments(rng, LPF_SAMPLES, (20, 200), lambda r: r.uniform(-500.0, 500.0, 1))[:, 0]
        chirp = 200.0 * np.sin(2.0 * np.pi * (5.0 + 150.0 * t) * t)  # 5 Hz to 455 Hz over 1.5 s
        x = (steps + chirp + rng.normal(0.0, 20.0, LPF_SAMPLES)).astype(np.float32)
        x[int(rng.integers(100, LPF_SAMPLES - 100))] = np.nan  # the filter's guard against non-finite values
        inputs.append(x)
    for cutoff, x in zip(LPF_CUTOFFS_HZ, inputs, strict=True):
        data = _Lpf2pData()
        lib.lpf2pInit(ctypes.byref(data), LPF_SAMPLE_HZ, cutoff)
        coefficients.append([data.a1, data.a2, data.b0, data.b1, data.b2])
        y = [lib.lpf2pReset(ctypes.byref(data), float(x[0]))]
        y += [lib.lpf2pApply(ctypes.byref(data), float(v)) for v in x[1:]]
        outputs.append(y)
    return {
        "cutoff_hz": np.array(LPF_CUTOFFS_HZ, dtype=np.float32),
        "coefficients": np.array(coefficients, dtype=np.float32),
        "input": np.array(inputs, dtype=np.float32),
        "output": np.array(outputs, dtype=np.float32),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT_PATH, help="the npz to write")
    parser.add_argument("--firmware-commit", default=FIRMWARE_COMMIT, help="the commit the bindings were built at")
    args = parser.parse_args()
    if cffirmware.powerDistributionGetMaxThrust() != np.float32(4 * 0.12):  # platform_defaults_cf2.h THRUST_MAX
        sys.exit("the bindings are not built for the CF2 (4 x THRUST_MAX != 0.48 N): run `make cf2_defconfig` first")
    rng = np.random.default_rng(SEED)
    kinds = ["hover"] * 4 + ["random"] * 2 + ["windup"] * 2 + ["resets"] * 2 + ["ticks", "wrap"]
    sequences = [_sequence(rng, kind, 800 if kind == "windup" else 600) for kind in kinds]
    pid = _run_controller(sequences)
    mix, cap = _run_mix(rng, 2000), _run_cap(rng, 1000)
    lpf = _run_lpf(rng)
    meta = {
        "firmware_commit": args.firmware_commit,
        "seed": SEED,
        "functions": [
            "controllerPidInit", "controllerPid (rate mode)", "powerDistribution (controlModeLegacy)",
            "powerDistributionCap", "lpf2pInit", "lpf2pReset", "lpf2pApply (through ctypes)",
        ],
        "lpf_sample_hz": LPF_SAMPLE_HZ,
        "platform": "CF2 (make cf2_defconfig): gains of platform_defaults_cf2.h, compiled in",
        "sequence_kinds": kinds,
        "setpoint": "mode.roll/pitch/yaw = modeVelocity, mode.x/y/z/quat = modeDisable, attitude 0, thrust counts",
        "state": "attitude.yaw = the sequence's yaw_deg, everything else 0",
        "sensors": "gyro = the sequence's gyro_dps, everything else 0",
        "idle_thrust": int(cffirmware.powerDistributionGetIdleThrust()),
        "battery_compensation": "not applied: stabilizer.c's batteryCompensation is not in the bindings",
        "first_call_of_each_sequence": "thrust 0: controllerPid resets (this commit has no controllerPidReset)",
    }  # fmt: skip
    data = {"meta": np.array(json.dumps(meta))}
    data["pid_sequence_start"] = np.cumsum([0] + [len(s["tick"]) for s in sequences])[:-1].astype(np.int32)
    for key in sequences[0]:
        data[f"pid_{key}"] = np.concatenate([s[key] for s in sequences])
    data.update({f"pid_{k}": v for k, v in pid.items()})
    data.update({f"mix_{k}": v for k, v in mix.items()})
    data.update({f"cap_{k}": v for k, v in cap.items()})
    data.update({f"lpf_{k}": v for k, v in lpf.items()})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out, **data)
    calls, executed = len(data["pid_tick"]), int(np.sum(data["pid_tick"] % TICKS_PER_RATE_UPDATE == 0))
    print(
        f"{args.out}: {len(sequences)} sequences, {calls} controllerPid calls ({executed} rate updates), "
        f"{len(mix['thrust'])} mixes, {len(cap['uncapped'])} caps, {lpf['input'].size} filter samples, "
        f"{args.out.stat().st_size / 1024:.0f} KiB"
    )


if __name__ == "__main__":
    main()
