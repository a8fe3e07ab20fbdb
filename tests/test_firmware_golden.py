"""The ``ctbr`` actuator against the Crazyflie firmware's own compiled C code: golden vectors.

tests/data/firmware_golden.npz holds what the firmware's Python bindings (``cffirmware``, built from
bitcraze/crazyflie-firmware at :data:`~quadcopter_env.actuators.crazyflie_firmware.FIRMWARE_COMMIT`) returned for random
inputs; tools/firmware_golden_vectors.py wrote it and says how. The project computes in float64 where the firmware
has float32, so an integer it truncates can differ by one count where the exact value lies within float32
rounding of an integer; the tolerances say how far:

=========================================  =================================================================
compared                                   tolerance
=========================================  =================================================================
rate PID outputs before truncation (both   :data:`MISS_COUNTS` from the integer the firmware chose (the
the Numba functions and the Python         distance to its truncation interval); saturated outputs exact
reference), against control.roll/pitch/yaw
int16 outputs                              one count, at :data:`FLIP_SHARE` of them at most
motor commands of the ``ctbr`` rate loop   :data:`MOTOR_COUNTS` per motor, at :data:`MOTOR_SHARE` of the
                                           commands at most (each output flip moves a motor by one count)
mixing + cap, thrust in whole counts       exact (the ``ctbr`` actuator's thrusts are whole counts)
mixing + cap, fractional thrust            one count, and only where the float32 sum rounds across an integer
cap alone, against the Python reference    exact
control.thrust                             exact (the setpoint's, held between rate updates)
lpf2pInit coefficients (the gyro filter)   three float32 ulps
lpf2pReset + lpf2pApply outputs            :data:`LPF_RELATIVE_TOLERANCE` of the sequence's largest input;
                                           the NaN guard's NaN outputs at the same samples
=========================================  =================================================================

The firmware's yaw differs from the project's model: in rate mode controllerPid integrates the yaw rate setpoint
into a yaw angle setpoint and its yaw *attitude* PID (``PID_YAW_K*``: 6, 1, 0.35) sets the yaw rate PID's
setpoint, where the ``ctbr`` actuator feeds the yaw rate setpoint to the yaw rate PID directly (docs/export.md
lists it among the differences). The vectors record the yaw rate setpoint the firmware's yaw rate PID had
(``pid_yaw_rate_desired_dps``), so the rate loop is compared on it;
:func:`test_the_firmware_yaw_rate_setpoint_is_not_the_commanded_rate` records the difference.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import firmware_reference as ref
import numpy as np
import pytest

from quadcopter_env.actuators import crazyflie_firmware as fw
from quadcopter_env.actuators import ctbr as actuator_ctbr

GOLDEN_PATH = Path(__file__).parent / "data" / "firmware_golden.npz"
GOLDEN = dict(np.load(GOLDEN_PATH))
META = json.loads(str(GOLDEN["meta"]))
DEG_PER_RAD = 180.0 / math.pi
#: controllerPid runs the rate update when the 1000 Hz tick is a multiple of 2 (RATE_DO_EXECUTE).
TICKS_PER_RATE_UPDATE = 2
#: Largest distance (counts) of a rate PID's float64 output from the firmware's truncation interval: float32
#: rounds terms of up to ~1e5 counts (Kp times the error) by ~1e5 * 2^-24 = 0.006 counts (measured: 0.0013).
MISS_COUNTS = 0.01
#: Largest share of the rate PIDs' int16 outputs that differ by their one count (measured: 5 of 10,650).
FLIP_SHARE = 0.002
#: Largest difference (counts) of a motor command of the rate loop: each of the three outputs that flips moves
#: a motor by one count at most (roll and pitch halved, then truncated); measured: 2 counts.
MOTOR_COUNTS = 3.0
#: Largest share of the motor commands that differ (measured: 18 of 30,400).
MOTOR_SHARE = 0.002
#: float32's unit roundoff: a sum of magnitude m is within m * EPS32 of the exact one.
EPS32 = 2.0**-24


def _sequences():
    """(start, stop) of each recorded sequence of controllerPid calls."""
    return list(itertools.pairwise([*GOLDEN["pid_sequence_start"], len(GOLDEN["pid_tick"])]))


def _numba_rate_loop(kp, ki, kd):
    """A rate loop of the project's Numba functions (rate_pid_s per axis), as a reference's ``tick``."""
    pids = np.zeros((3, 2))  # per axis: integral (deg), previous measurement (deg/s)

    def reset():
        pids[:] = 0.0

    def tick(desired, measured):
        return [
            fw.rate_pid_s(desired[a], measured[a], pids[a], kp[a], ki[a], kd[a], fw.RATE_INTEGRATION_LIMIT[a])
            for a in range(3)
        ]

    return reset, tick, pids


def _reference_rate_loop():
    """tests/firmware_reference.py's rate PIDs, one pid_update per axis."""
    controller = ref.RateController()

    def tick(desired, measured):
        out = []
        for pid, d, m in zip((controller.roll, controller.pitch, controller.yaw), desired, measured, strict=True):
            pid.desired = d
            out.append(ref.pid_update(pid, m))
        return out

    return controller.reset, tick, None


def _replay(reset, tick):
    """The controller of ``(reset, tick)`` over every recorded call: its float outputs (NaN where the firmware
    zeroes them), the firmware's int16 outputs, at each executed rate update with thrust."""
    ticks, thrusts = GOLDEN["pid_tick"], GOLDEN["pid_thrust"]
    rates, gyro, yaw_desired = GOLDEN["pid_rate_dps"], GOLDEN["pid_gyro_dps"], GOLDEN["pid_yaw_rate_desired_dps"]
    ours, theirs = [], []
    for start, stop in _sequences():
        reset()
        for j in range(start, stop):
            if ticks[j] % TICKS_PER_RATE_UPDATE != 0:
                continue
            desired = (float(rates[j, 0]), float(rates[j, 1]), float(yaw_desired[j]))
            measured = (float(gyro[j, 0]), -float(gyro[j, 1]), float(gyro[j, 2]))  # controller_pid.c: -gyro.y
            out = tick(desired, measured)
            if thrusts[j] == 0.0:
                reset()
                continue
            control = GOLDEN["pid_control_rpy"][j].astype(float)
            ours.append((out[0], out[1], out[2]))
            theirs.append((control[0], control[1], -control[2]))  # controllerPid negates the yaw output
    return np.array(ours), np.array(theirs)


def _miss_counts(ours: np.ndarray, theirs: np.ndarray) -> np.ndarray:
    """How far (counts) each float output lies from the values saturateSignedInt16 turns into the firmware's int16:
    [k, k + 1) for k > 0, (k - 1, k] for k < 0, (-1, 1) for 0, beyond +-32767 for +-32767."""
    low = np.where(theirs > 0, theirs, theirs - 1.0)
    high = np.where(theirs < 0, theirs, theirs + 1.0)
    low = np.where(theirs == -fw.INT16_LIMIT, -np.inf, low)
    high = np.where(theirs == fw.INT16_LIMIT, np.inf, high)
    return np.maximum(0.0, np.maximum(low - ours, ours - high))


def test_the_vectors_are_of_the_transcribed_commit():
    assert META["firmware_commit"] == fw.FIRMWARE_COMMIT
    assert isinstance(META["seed"], int)
    assert set(META["functions"]) == {
        "controllerPidInit", "controllerPid (rate mode)", "powerDistribution (controlModeLegacy)",
        "powerDistributionCap", "lpf2pInit", "lpf2pReset", "lpf2pApply (through ctypes)",
    }  # fmt: skip
    assert META["idle_thrust"] == 0  # powerDistributionCap raises every motor to it: the project's 0


def test_the_vectors_cover_resets_saturation_and_skipped_ticks():
    ticks, thrusts = GOLDEN["pid_tick"], GOLDEN["pid_thrust"]
    executed = ticks % TICKS_PER_RATE_UPDATE == 0
    assert np.sum(executed & (thrusts == 0)) > 100 and np.sum(~executed) > 1000
    assert np.any(np.diff(ticks.astype(np.int64)) < 0)  # the uint32 tick wraps
    assert np.all(np.sum(np.abs(GOLDEN["pid_control_rpy"]) == fw.INT16_LIMIT, axis=0) > 500)
    reset, tick, pids = _numba_rate_loop(fw.RATE_KP, fw.RATE_KI, fw.RATE_KD)
    limits = np.array(fw.RATE_INTEGRATION_LIMIT)
    at_limit = np.zeros(3, dtype=int)

    def tick_counting(desired, measured):
        out = tick(desired, measured)
        at_limit[:] += np.isclose(np.abs(pids[:, 0]), limits, rtol=0, atol=1e-9)
        return out

    _replay(reset, tick_counting)
    assert np.all(at_limit > 100), at_limit  # the integral saturation of each axis, many times


@pytest.mark.parametrize("implementation", ["numba", "reference"])
def test_the_rate_pids_follow_controllerPid(implementation):
    loop = _numba_rate_loop(fw.RATE_KP, fw.RATE_KI, fw.RATE_KD) if implementation == "numba" else _reference_rate_loop()
    ours, theirs = _replay(*loop[:2])
    assert len(ours) > 3000
    miss = _miss_counts(ours, theirs)
    assert miss.max() <= MISS_COUNTS, f"{miss.max():.4g} counts from the firmware's integer"
    ints = np.array([[fw.saturate_int16_s(v) for v in row] for row in ours])
    flips = np.abs(ints - theirs)
    assert flips.max() <= 1.0 and np.mean(flips > 0) <= FLIP_SHARE, f"{np.sum(flips > 0)} outputs differ"


@pytest.mark.parametrize(("gain", "factor"), [("kp", 1.0001), ("ki", 1.001), ("kd", 1.001)])
def test_a_gain_off_by_a_hair_fails_the_comparison(gain, factor):
    gains = {"kp": list(fw.RATE_KP), "ki": list(fw.RATE_KI), "kd": list(fw.RATE_KD)}
    gains[gain][0] *= factor  # roll only
    ours, theirs = _replay(*_numba_rate_loop(gains["kp"], gains["ki"], gains["kd"])[:2])
    assert _miss_counts(ours, theirs)[:, 0].max() > 10 * MISS_COUNTS


def test_the_ctbr_rate_loop_gives_the_firmware_motor_commands():
    """actuator_ctbr.rate_loop_s, one call per executed tick and held between, against powerDistribution +
    powerDistributionCap of each call's control."""
    layout = actuator_ctbr.STATE
    ticks, thrusts, rates = GOLDEN["pid_tick"], GOLDEN["pid_thrust"], GOLDEN["pid_rate_dps"]
    gyro, yaw_desired, expected = GOLDEN["pid_gyro_dps"], GOLDEN["pid_yaw_rate_desired_dps"], GOLDEN["pid_motors"]
    motors = np.zeros(expected.shape)
    for start, stop in _sequences():
        state = np.zeros(actuator_ctbr.STATE_SIZE)
        actuator_ctbr.begin_s(np.zeros(0), state, np.zeros(0))
        for j in range(start, stop):
            if ticks[j] % TICKS_PER_RATE_UPDATE == 0:
                state[layout["thrust_counts"]] = thrusts[j]
                state[layout["rate_setpoint_dps"]] = (rates[j, 0], rates[j, 1], yaw_desired[j])
                g_rad_s = gyro[j].astype(float) / DEG_PER_RAD  # the env's state holds rad/s
                actuator_ctbr.rate_loop_s(state, g_rad_s[0], g_rad_s[1], g_rad_s[2])
            motors[j] = state[layout["motor_counts"]]
    difference = np.abs(motors - expected)
    assert difference.max() <= MOTOR_COUNTS and np.mean(difference > 0) <= MOTOR_SHARE, (
        f"max {difference.max():.0f} counts, {np.mean(difference > 0):.2%} of the commands differ"
    )


def test_control_thrust_is_the_setpoint_held_between_rate_updates():
    ticks, thrusts, got = GOLDEN["pid_tick"], GOLDEN["pid_thrust"], GOLDEN["pid_control_thrust"]
    for start, stop in _sequences():
        held = 0.0
        for j in range(start, stop):
            if ticks[j] % TICKS_PER_RATE_UPDATE == 0:
                held = float(thrusts[j])
            assert got[j] == held, j


def _mix(thrust: float, rpy: np.ndarray) -> np.ndarray:
    motors = np.zeros(4)
    fw.mix_x_s(float(thrust), float(rpy[0]), float(rpy[1]), float(rpy[2]), motors)
    return motors


def test_mixing_and_cap_follow_powerDistribution():
    thrust, rpy, expected = GOLDEN["mix_thrust"], GOLDEN["mix_control_rpy"], GOLDEN["mix_motors"].astype(float)
    motors = np.array([_mix(t, c) for t, c in zip(thrust, rpy, strict=True)])
    whole = thrust == np.round(thrust)
    assert whole.sum() > 400 and GOLDEN["mix_capped"].sum() > 400
    np.testing.assert_array_equal(motors[whole], expected[whole])
    # A fractional thrust: the firmware's float32 sum thrust - r + p + yaw may round across an integer.
    difference = np.abs(motors - expected)
    assert difference.max() <= 1.0
    r, p = np.trunc(rpy[:, 0] / 2.0), np.trunc(rpy[:, 1] / 2.0)
    yaw = rpy[:, 2].astype(float)
    exact = np.stack([thrust - r + p + yaw, thrust - r - p - yaw, thrust + r - p + yaw, thrust + r + p - yaw], 1)
    near_integer = np.abs(exact - np.round(exact)) <= np.abs(exact) * EPS32
    flipped_rows = np.any(difference > 0, axis=1)
    assert np.all(np.any(near_integer, axis=1)[flipped_rows])


def test_the_reference_mixing_and_cap_follow_the_firmware():
    uncapped = GOLDEN["mix_uncapped"]
    whole = GOLDEN["mix_thrust"] == np.round(GOLDEN["mix_thrust"])
    for t, c, u in zip(GOLDEN["mix_thrust"][whole], GOLDEN["mix_control_rpy"][whole], uncapped[whole], strict=True):
        assert ref.power_distribution_legacy(float(t), int(c[0]), int(c[1]), int(c[2])) == list(u)
    for u, m in zip(GOLDEN["cap_uncapped"], GOLDEN["cap_motors"], strict=True):
        assert ref.power_distribution_cap([int(v) for v in u]) == list(m)
    for u, capped in ((GOLDEN["mix_uncapped"], GOLDEN["mix_capped"]), (GOLDEN["cap_uncapped"], GOLDEN["cap_capped"])):
        np.testing.assert_array_equal(u.max(axis=1) > fw.UINT16_MAX, capped)  # powerDistributionCap's flag


def test_the_firmware_yaw_rate_setpoint_is_not_the_commanded_rate():
    """In rate mode the firmware's yaw rate PID does not get the yaw rate setpoint (its yaw attitude PID does, as
    an integrated angle): the ``ctbr`` actuator's yaw, which feeds the setpoint straight in, is a model of it."""
    executed = (GOLDEN["pid_tick"] % TICKS_PER_RATE_UPDATE == 0) & (GOLDEN["pid_thrust"] > 0)
    commanded = GOLDEN["pid_rate_dps"][executed, 2]
    firmware = GOLDEN["pid_yaw_rate_desired_dps"][executed]
    assert np.all(np.isfinite(firmware))
    assert np.median(np.abs(firmware - commanded)) > 1.0


#: Largest difference of the filter's float64 transcription from the firmware's float32 outputs, relative to the
#: largest input of a sequence: float32 rounds each of its ~10 operations by 2^-24 of values up to ~2 x the input.
LPF_RELATIVE_TOLERANCE = 2e-6


def test_lpf2p_coefficients_are_the_firmware_lpf2pinit_ones():
    """lpf2pSetCutoffFreq at 1000 Hz and each cut-off: the transcription's float64 coefficients round to the
    firmware's float32 ones (one float32 ulp: the firmware's tanf, cosf and divisions round each)."""
    for cutoff, golden in zip(GOLDEN["lpf_cutoff_hz"], GOLDEN["lpf_coefficients"], strict=True):
        ours = np.array(fw.lpf2p_coefficients(META["lpf_sample_hz"], float(cutoff)))
        np.testing.assert_allclose(ours, golden, rtol=3 * 2.0**-23, atol=0.0)
    assert GOLDEN["lpf_cutoff_hz"][0] == fw.GYRO_LPF_CUTOFF_HZ and META["lpf_sample_hz"] == fw.GYRO_LPF_SAMPLE_HZ


def test_lpf2p_apply_follows_the_firmware_filter():
    """lpf2pReset then lpf2pApply over steps, a 5-455 Hz chirp, noise and a NaN: the Numba transcription gives the
    firmware's outputs to float32 rounding, and its NaN guard the same NaN outputs (the NaN sample and the two
    after it, while it is in the delay line)."""
    for cutoff, x, golden in zip(GOLDEN["lpf_cutoff_hz"], GOLDEN["lpf_input"], GOLDEN["lpf_output"], strict=True):
        coefficients = np.array(fw.lpf2p_coefficients(fw.GYRO_LPF_SAMPLE_HZ, float(cutoff)))
        delay = np.zeros(2)
        ours = [fw.lpf2p_reset_s(coefficients, delay, float(x[0]))]
        ours += [fw.lpf2p_apply_s(coefficients, delay, float(v)) for v in x[1:]]
        ours = np.array(ours)
        assert np.array_equal(np.isnan(ours), np.isnan(golden)) and np.sum(np.isnan(golden)) == 3
        finite = ~np.isnan(golden)
        scale = float(np.nanmax(np.abs(x)))
        error = np.max(np.abs(ours[finite] - golden[finite]))
        assert error <= LPF_RELATIVE_TOLERANCE * scale, (cutoff, error / scale)
        assert ours[0] == pytest.approx(float(x[0]), rel=1e-12)  # lpf2pReset: at rest at the sample
