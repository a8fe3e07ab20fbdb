"""The options that bring in what the firmware and the radio do around the ``ctbr`` rate loop.

=============================  ==========================================================================
option                         checked against
=============================  ==========================================================================
``gyro_lpf_hz``                the biquad's transfer function (DC gain, the -3 dB point at the cut-off,
                               the steady response to sines), SciPy's ``lfilter`` of the 1000 Hz samples
                               the rate loop feeds it, and the filter's effect in flight
``setpoint_thrust_cap``        crtp_commander_rpyt.c's limits on the thrust command, a numeric cap
``observation_delay_steps``    ``"radio"``: the steps of :data:`~quadcopter_env.sim.realism.RADIO_LATENCY_S`
                               and the same observations as that integer
=============================  ==========================================================================

The firmware's own compiled filter is compared in tests/test_firmware_golden.py.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from scipy import signal

import quadcopter_env  # noqa: F401 (registers Quadcopter-v0)
from quadcopter_env.actuators import crazyflie_firmware as fw
from quadcopter_env.actuators import ctbr as actuator_ctbr
from quadcopter_env.engine.settings import EnvSettings
from quadcopter_env.layout import C_TASK
from quadcopter_env.physics.params import PRESETS
from quadcopter_env.sim import realism

CF2X = PRESETS["cf2x"]
AT_REST = {"position": [0.0, 0.0, 1.0], "velocity": [0.0, 0.0, 0.0], "euler": [0.0, 0.0, 0.0], "body_rates": [0, 0, 0]}


def _actuator_row(**kwargs) -> tuple[np.ndarray, np.ndarray]:
    """The ctbr row of the env's constants and the nominal vehicle row of ``kwargs``."""
    settings = EnvSettings.from_kwargs(model="cf2x", action="ctbr", **kwargs)
    row = settings.constants(1)[C_TASK + settings.task_component.ROW_SIZE :]
    return row, settings.vehicle_rows(1)[0]


def _response(coefficients, frequency_hz: float) -> complex:
    """H(e^{j w}) of ``b0 (1 + 2 z^-1 + z^-2) / (1 + a1 z^-1 + a2 z^-2)`` at ``frequency_hz`` (1000 Hz samples)."""
    a1, a2, b0, b1, b2 = coefficients
    z = np.exp(-1j * 2.0 * math.pi * frequency_hz / fw.GYRO_LPF_SAMPLE_HZ)
    return (b0 + b1 * z + b2 * z * z) / (1.0 + a1 * z + a2 * z * z)


@pytest.mark.parametrize("cutoff_hz", [80.0, 30.0, 200.0])
def test_the_filter_is_a_butterworth_low_pass_with_its_minus_3_db_point_at_the_cutoff(cutoff_hz):
    coefficients = fw.lpf2p_coefficients(fw.GYRO_LPF_SAMPLE_HZ, cutoff_hz)
    assert abs(_response(coefficients, 0.0)) == pytest.approx(1.0, abs=1e-12)
    assert abs(_response(coefficients, cutoff_hz)) == pytest.approx(1.0 / math.sqrt(2.0), abs=1e-12)
    assert abs(_response(coefficients, 499.999)) < 1e-6  # the bilinear transform's zero at Nyquist
    # Its steady response to a sine: the transfer function's gain and phase.
    delay = np.zeros(2)
    for frequency_hz in (10.0, cutoff_hz, 2.0 * cutoff_hz):
        t = np.arange(4000) / fw.GYRO_LPF_SAMPLE_HZ
        wave = np.sin(2 * math.pi * frequency_hz * t)
        out = np.array([fw.lpf2p_apply_s(np.array(coefficients), delay, float(s)) for s in wave])
        h = _response(coefficients, frequency_hz)
        expected = abs(h) * np.sin(2 * math.pi * frequency_hz * t + np.angle(h))
        np.testing.assert_allclose(out[2000:], expected[2000:], atol=1e-9)


def test_the_rate_loop_reads_the_filtered_gyro_of_two_samples_per_tick():
    """substep_s with ``gyro_lpf_hz="firmware"``: the rate PIDs' measurement is SciPy's lfilter of the 1000 Hz
    samples (the midpoint of two ticks' rates, then the tick's), started at rest at the first rate."""
    row, v = _actuator_row(gyro_lpf_hz="firmware")
    state, cmd, x = np.zeros(actuator_ctbr.STATE_SIZE), np.zeros(4), np.zeros(13)
    actuator_ctbr.begin_s(row, state, v)
    state[actuator_ctbr.STATE["thrust_counts"]] = 30000.0
    rng = np.random.default_rng(3)
    rates = np.cumsum(rng.normal(0.0, 0.3, (300, 3)), axis=0) + np.array([2.0, -1.0, 0.5])  # rad/s
    measured = []
    for w in rates:
        x[10:13] = w
        actuator_ctbr.substep_s(row, state, v, x, cmd)
        measured.append(state[actuator_ctbr.STATE["pid_previous_dps"]] * np.array([1.0, -1.0, 1.0]))
    measured = np.array(measured) / (180.0 / math.pi)
    samples = np.empty((2 * len(rates) - 1, 3))
    samples[0::2] = rates
    samples[1::2] = 0.5 * (rates[:-1] + rates[1:])
    a1, a2, b0, b1, b2 = fw.lpf2p_coefficients(fw.GYRO_LPF_SAMPLE_HZ, fw.GYRO_LPF_CUTOFF_HZ)
    initial = signal.lfilter_zi([b0, b1, b2], [1.0, a1, a2])
    for axis in range(3):
        y, _ = signal.lfilter([b0, b1, b2], [1.0, a1, a2], samples[:, axis], zi=initial * rates[0, axis])
        np.testing.assert_allclose(measured[:, axis], y[0::2], rtol=0.0, atol=1e-12)
    assert np.max(np.abs(measured - rates)) > 0.05  # the filter lags the rates


@pytest.mark.parametrize(("frequency_hz", "bound"), [(5.0, 3e-4), (20.0, 5e-3), (50.0, 0.025)])
def test_two_samples_per_tick_filter_a_rate_as_the_1000_hz_sensor_does(frequency_hz, bound):
    """The midpoint sample stands for the 1 ms sample the env does not have: against the filter of the exact
    1000 Hz samples of a sine rate, the rate loop's gyro is off by at most ``bound`` of the sine's amplitude
    (measured: 0.0002, 0.0039, 0.0229; the rate loop's bandwidth is well below 50 Hz)."""
    row, v = _actuator_row(gyro_lpf_hz="firmware")
    state, cmd, x = np.zeros(actuator_ctbr.STATE_SIZE), np.zeros(4), np.zeros(13)
    actuator_ctbr.begin_s(row, state, v)
    state[actuator_ctbr.STATE["thrust_counts"]] = 30000.0  # a thrust: the PIDs run and record their measurement
    t_ms = np.arange(4000)
    exact = np.sin(2.0 * math.pi * frequency_hz * t_ms / 1000.0)
    measured = []
    for w in exact[0::2]:  # the ticks at every 2 ms
        x[10] = w
        actuator_ctbr.substep_s(row, state, v, x, cmd)
        measured.append(state[actuator_ctbr.STATE["pid_previous_dps"]][0] / (180.0 / math.pi))
    a1, a2, b0, b1, b2 = fw.lpf2p_coefficients(fw.GYRO_LPF_SAMPLE_HZ, fw.GYRO_LPF_CUTOFF_HZ)
    sensor = signal.lfilter([b0, b1, b2], [1.0, a1, a2], exact)[0::2]
    error = np.max(np.abs(np.array(measured) - sensor)[500:])  # after 1 s: the start's transient has gone
    assert error <= bound, error


def test_the_filtered_loop_still_holds_a_hover_and_changes_the_flight():
    kwargs = {"action": "ctbr", "model": "cf2x", "episode_seconds": 2.0}
    true_rates = gym.make("Quadcopter-v0", **kwargs)
    filtered = gym.make("Quadcopter-v0", gyro_lpf_hz="firmware", **kwargs)
    hover = actuator_ctbr.hover_action(CF2X)
    start = {**AT_REST, "body_rates": [2.0, -1.5, 1.0]}  # a steady turn the loop must stop
    a, b = true_rates.reset(seed=4, options=start)[0], filtered.reset(seed=4, options=start)[0]
    np.testing.assert_array_equal(a, b)
    for _ in range(200):
        a, _, ta, _, ia = true_rates.step(hover)
        b, _, tb, _, ib = filtered.step(hover)
        assert not (ta or tb)
    assert np.max(np.abs(ib["state"][10:13])) < 0.05  # the rates settle with the filter in the loop
    assert not np.array_equal(ia["state"], ib["state"])


def test_without_the_options_the_row_leaves_the_loop_as_it_was():
    row, _ = _actuator_row()
    layout = actuator_ctbr.ROW
    assert row[layout["gyro_lpf"]][0] == 0.0 and row[layout["thrust_min_counts"]][0] == 0.0
    assert row[layout["thrust_max_counts"]][0] == fw.UINT16_MAX
    np.testing.assert_array_equal(row, actuator_ctbr.row(CF2X))


@pytest.mark.parametrize(
    ("cap", "action", "counts"),
    [
        (None, 1.0, 65535.0),
        ("rpyt", 1.0, 60000.0),  # MAX_THRUST
        ("rpyt", 2.0 * 60001.0 / 65535.0 - 1.0, 60000.0),
        ("rpyt", 2.0 * 59999.0 / 65535.0 - 1.0, 59999.0),
        ("rpyt", 2.0 * 999.0 / 65535.0 - 1.0, 0.0),  # below MIN_THRUST: the motors stop
        ("rpyt", 2.0 * 1000.0 / 65535.0 - 1.0, 1000.0),
        (None, 2.0 * 999.0 / 65535.0 - 1.0, 999.0),
        (50000, 1.0, 50000.0),
        (50000, 2.0 * 500.0 / 65535.0 - 1.0, 500.0),
    ],
)
def test_the_setpoint_thrust_cap_limits_the_thrust_command(cap, action, counts):
    row, v = _actuator_row(setpoint_thrust_cap=cap)
    state, cmd = np.zeros(actuator_ctbr.STATE_SIZE), np.zeros(4)
    actuator_ctbr.command_s(row, state, v, np.array([action, 0.0, 0.0, 0.0]), cmd)
    assert state[actuator_ctbr.STATE["thrust_counts"]][0] == counts


def test_the_rpyt_cap_flies_a_full_thrust_command_as_a_60000_count_one():
    kwargs = {"action": "ctbr", "model": "cf2x", "episode_seconds": 1.0}
    full = np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32)
    at_cap = full.copy()
    at_cap[0] = 2.0 * 60000.0 / 65535.0 - 1.0  # float32: its counts round to 60000
    free, capped = gym.make("Quadcopter-v0", **kwargs), gym.make("Quadcopter-v0", setpoint_thrust_cap="rpyt", **kwargs)
    reference = gym.make("Quadcopter-v0", **kwargs)
    for env in (free, capped, reference):
        env.reset(seed=0, options=AT_REST)
    for _ in range(20):
        ia, ib, ic = free.step(full)[4], capped.step(full)[4], reference.step(at_cap)[4]
        np.testing.assert_array_equal(ib["state"], ic["state"])
    assert np.all(ia["motor_speeds_rad_s"] > ib["motor_speeds_rad_s"])


@pytest.mark.parametrize(("control_hz", "steps"), [(100.0, 2), (50.0, 1), (250.0, 5), (500.0, 10), (10.0, 1)])
def test_the_radio_delay_preset_counts_its_latency_in_control_steps(control_hz, steps):
    assert realism.RADIO_LATENCY_S == pytest.approx(0.020)  # noqa: SIM300 (the constant under test on the left)
    assert realism.radio_delay_steps(control_hz) == steps
    settings = EnvSettings.from_kwargs(model="cf2x", control_hz=control_hz, observation_delay_steps="radio")
    assert settings.realism.observation_delay_steps == steps


def test_the_radio_delay_gives_the_observations_of_its_integer():
    radio = gym.make("Quadcopter-v0", observation_delay_steps="radio", episode_seconds=0.5)
    two = gym.make("Quadcopter-v0", observation_delay_steps=2, episode_seconds=0.5)
    np.testing.assert_array_equal(radio.reset(seed=5)[0], two.reset(seed=5)[0])
    action = np.array([0.1, -0.1, 0.05, 0.0], dtype=np.float32)
    for _ in range(10):
        np.testing.assert_array_equal(radio.step(action)[0], two.step(action)[0])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"action": "ctbr", "gyro_lpf_hz": 500.0}, r"^gyro_lpf_hz must be None, 'firmware' \(80 Hz\) or a cut-off in"),
        ({"action": "ctbr", "gyro_lpf_hz": True}, r"^gyro_lpf_hz must be"),
        ({"action": "ctbr", "setpoint_thrust_cap": 0}, r"^setpoint_thrust_cap must be None, 'rpyt'"),
        ({"action": "ctbr", "setpoint_thrust_cap": "generic"}, r"^setpoint_thrust_cap must be"),
        ({"observation_delay_steps": "wifi"}, r"^observation_delay_steps must be an integer >= 0 or 'radio'"),
        ({"gyro_lpf_hz": "firmware"}, r"^gyro_lpf_hz sets the firmware's rate loop of action='ctbr'"),
        ({"action": "pwm", "setpoint_thrust_cap": "rpyt"}, r"^setpoint_thrust_cap sets the firmware's rate loop"),
    ],
)
def test_bad_option_values_give_one_line(kwargs, message):
    with pytest.raises(ValueError, match=message):
        EnvSettings.from_kwargs(model="cf2x", **kwargs)
