"""ICM-20948 model (model.md section 7 and invariant 9)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quadcopter_env.physics.dynamics import make_state
from quadcopter_env.physics.params import CONFIG_DIR, PRESETS, QuadParams
from quadcopter_env.sim import sensors
from quadcopter_env.sim.sensors import SensorConfig

PRESET_NAMES = ("seed", "crazyflie")
AUTHOR_SENSOR_YAML = CONFIG_DIR / "author_sensor.yaml"  # the author's sensor.yaml, verbatim


def random_states(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """States with random positions, velocities, attitudes (any branch) and large body rates."""
    return make_state(
        p_N=rng.normal(size=(*shape, 3)),
        v_N=rng.normal(size=(*shape, 3)),
        euler=rng.uniform(-np.pi, np.pi, size=(*shape, 3)),
        w_C=rng.normal(scale=5.0, size=(*shape, 3)),
    )


def reg(reading: sensors.ImuReading, name: str) -> int:
    """One register byte of a single reading, by its datasheet name."""
    return int(reading.registers[..., sensors.REGISTER_NAMES.index(name)])


# -------------------------------------------------------------------------------------------------
# Truth.


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_accelerometer_reads_thrust_over_mass_at_any_attitude_and_rate(preset: str) -> None:
    p = PRESETS[preset]
    rng = np.random.default_rng(0)
    x = random_states(rng, (6, 5))
    omega = rng.uniform(0.0, 1.2 * p.omega_max, size=(6, 5, 4))  # some beyond omega_max
    thrust_per_mass = p.k_force * np.sum(np.clip(omega, p.omega_min, p.omega_max) ** 2, -1) / p.mass
    f_C = sensors.specific_force_C(x, omega, p)
    assert f_C.shape == (6, 5, 3)
    scale = p.g * 3.0
    np.testing.assert_allclose(f_C[..., :2], 0.0, atol=1e-14 * scale)
    np.testing.assert_allclose(f_C[..., 2], thrust_per_mass, rtol=1e-14, atol=1e-14 * scale)
    f_g = sensors.specific_force_C(x, omega, p, in_g=True)
    np.testing.assert_allclose(f_g, f_C / p.g, rtol=1e-15)


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_accelerometer_reads_plus_one_g_at_hover_and_zero_in_free_fall(preset: str) -> None:
    p = PRESETS[preset]
    rng = np.random.default_rng(1)
    x = random_states(rng, (20,))
    hover = sensors.specific_force_C(x, np.full(4, p.omega_hover), p, in_g=True)
    np.testing.assert_allclose(hover, np.broadcast_to([0.0, 0.0, 1.0], (20, 3)), atol=1e-14)
    free_fall = sensors.specific_force_C(x, np.zeros(4), p, in_g=True)
    np.testing.assert_allclose(free_fall, 0.0, atol=1e-15)


def test_specific_force_uses_per_vehicle_g() -> None:
    base = PRESETS["crazyflie"]
    g = np.array([9.81, 1.62, 3.71])  # Earth, Moon, Mars
    p = dataclasses.replace(base, g=g, omega_min=np.zeros(3), omega_max=np.full(3, 5000.0))
    x = make_state(euler=np.array([[0.2, -0.4, 1.0]] * 3))
    f_g = sensors.specific_force_C(x, np.asarray(p.omega_hover)[:, None] * np.ones(4), p, in_g=True)
    np.testing.assert_allclose(f_g, [[0.0, 0.0, 1.0]] * 3, atol=1e-14)


def test_specific_force_in_g_needs_gravity() -> None:
    p = dataclasses.replace(PRESETS["seed"], g=0.0)
    with pytest.raises(ValueError, match="in_g=False"):
        sensors.specific_force_C(make_state(), np.ones(4), p, in_g=True)


def test_gyro_equals_body_rates_in_dps() -> None:
    x = random_states(np.random.default_rng(2), (4, 3))
    np.testing.assert_allclose(sensors.gyro_dps(x), np.degrees(x[..., 10:13]), rtol=1e-15)
    assert sensors.gyro_dps(make_state(w_C=(np.pi, 0.0, -np.pi / 2))).tolist() == [180, 0, -90]


# -------------------------------------------------------------------------------------------------
# Counts and bytes.


def test_one_g_reads_40_00_at_fs0_and_scales_with_fs_sel() -> None:
    p = PRESETS["crazyflie"]
    x, omega = make_state(), np.full(4, p.omega_hover)
    reading = sensors.measure(x, omega, p)
    assert (reg(reading, "ACCEL_Z_H"), reg(reading, "ACCEL_Z_L")) == (0x40, 0x00)
    assert reading.registers.tolist() == [0, 0, 0, 0, 0x40, 0] + [0] * 12
    for fs_sel, word in enumerate((0x4000, 0x2000, 0x1000, 0x0800)):
        counts = sensors.measure(x, omega, p, SensorConfig(accel_fs_sel=fs_sel)).accel_counts
        assert counts.tolist() == [0, 0, word]


def test_minus_one_dps_reads_ff_7d() -> None:
    p = PRESETS["seed"]
    x = make_state(w_C=(np.radians(-1.0), np.radians(1.0), 0.0))
    reading = sensors.measure(x, np.full(4, p.omega_hover), p)
    assert reading.gyro_counts.tolist() == [-131, 131, 0]
    assert (reg(reading, "GYRO_X_H"), reg(reading, "GYRO_X_L")) == (0xFF, 0x7D)
    assert (reg(reading, "GYRO_Y_H"), reg(reading, "GYRO_Y_L")) == (0x00, 0x83)


def test_register_layout_is_big_endian_twos_complement_with_zero_magnetometer() -> None:
    accel = np.array([-32768, 32767, -1], dtype=np.int16)
    gyro = np.array([256, -256, 1], dtype=np.int16)
    regs = sensors.register_bytes(accel, gyro)
    assert regs.dtype == np.uint8
    assert regs.tolist() == [0x80, 0, 0x7F, 0xFF, 0xFF, 0xFF, 1, 0, 0xFF, 0, 0, 1] + [0] * 6
    assert sensors.REGISTER_NAMES[:2] == ("ACCEL_X_H", "ACCEL_X_L")
    assert sensors.REGISTER_NAMES[6] == "GYRO_X_H" and sensors.REGISTER_NAMES[-1] == "MAG_Z_L"


def test_register_bytes_round_trip_batched() -> None:
    rng = np.random.default_rng(3)
    accel = rng.integers(-32768, 32768, size=(7, 2, 3)).astype(np.int16)
    gyro = rng.integers(-32768, 32768, size=(7, 2, 3)).astype(np.int16)
    regs = sensors.register_bytes(accel, gyro)
    assert regs.shape == (7, 2, 18)
    back_accel, back_gyro = sensors.counts_from_register_bytes(regs)
    np.testing.assert_array_equal(back_accel, accel)
    np.testing.assert_array_equal(back_gyro, gyro)


def test_register_bytes_reject_unquantised_input() -> None:
    with pytest.raises(ValueError, match="int16"):
        sensors.register_bytes(np.zeros(3), np.zeros(3, np.int16))
    with pytest.raises(ValueError, match="uint8"):
        sensors.counts_from_register_bytes(np.zeros(17, np.uint8))


def test_quantize_rounds_half_away_from_zero_and_saturates() -> None:
    values = np.array([0.49, 0.5, 1.5, 2.5, -0.5, -2.5, -0.49, 1e9, -1e9, np.inf, -np.inf])
    counts = sensors.quantize(values, 1.0)
    assert counts.dtype == np.int16
    assert counts.tolist() == [0, 1, 2, 3, -1, -3, 0, 32767, -32768, 32767, -32768]
    assert sensors.quantize(250.0, 131.0) == 32750
    assert sensors.quantize(250.2, 131.0) == 32767  # 32776 clamps
    with pytest.raises(ValueError, match="NaN"):
        sensors.quantize(np.array([0.0, np.nan]), 131.0)


def test_ten_rad_s_tumble_saturates_gyro_at_fs0_only() -> None:
    p = PRESETS["crazyflie"]
    x = make_state(w_C=(10.0, -10.0, 3.0))  # 573 dps on x and y
    omega = np.full(4, p.omega_hover)
    fs0 = sensors.measure(x, omega, p, SensorConfig(gyro_fs_sel=0))
    assert fs0.gyro_counts.tolist() == [32767, -32768, round(np.degrees(3.0) * 131)]
    assert fs0.saturated.tolist() == [False, False, False, True, True, False]
    fs2 = sensors.measure(x, omega, p, SensorConfig(gyro_fs_sel=2))
    assert not fs2.saturated.any()
    assert fs2.gyro_counts[0] == round(np.degrees(10.0) * 32.8)


def test_crazyflie_full_throttle_saturates_accelerometer_at_fs0() -> None:
    p = PRESETS["crazyflie"]  # omega_max = 1.5 omega_hover: T/m = 2.25 g > 2 g
    reading = sensors.measure(make_state(), np.full(4, p.omega_max), p)
    assert reading.accel_counts[2] == 32767
    wide = sensors.measure(make_state(), np.full(4, p.omega_max), p, SensorConfig(accel_fs_sel=1))
    assert wide.accel_counts[2] == round(2.25 * 8192)


def test_measure_is_batched() -> None:
    p = PRESETS["seed"]
    rng = np.random.default_rng(4)
    x = random_states(rng, (3, 5))
    omega = rng.uniform(0.0, p.omega_max, size=(3, 5, 4))
    batch = sensors.measure(x, omega, p)
    assert batch.accel_g.shape == batch.gyro_dps.shape == (3, 5, 3)
    assert batch.accel_counts.shape == batch.gyro_counts.shape == (3, 5, 3)
    assert batch.registers.shape == (3, 5, 18)
    one = sensors.measure(x[1, 2], omega[1, 2], p)
    np.testing.assert_array_equal(batch.registers[1, 2], one.registers)


# -------------------------------------------------------------------------------------------------
# Noise.


@pytest.mark.parametrize(
    ("noise", "accel_sigma_g", "gyro_sigma_dps"),
    [
        ("datasheet", 230e-6 * np.sqrt(50.0), 0.015 * np.sqrt(50.0)),
        ("author", 0.5 / 9.81, 6.38),
    ],
)
def test_noise_statistics_with_seeded_generator(noise: str, accel_sigma_g: float, gyro_sigma_dps: float) -> None:
    p = PRESETS["crazyflie"]
    n = 20_000
    x = np.broadcast_to(make_state(w_C=(0.5, -0.2, 0.1)), (n, 13))
    omega = np.full(4, p.omega_hover)
    config = SensorConfig(noise=noise)
    reading = sensors.measure(x, omega, p, config, rng=np.random.default_rng(5))
    accel_err = reading.accel_g - [0.0, 0.0, 1.0]
    gyro_err = reading.gyro_dps - np.degrees([0.5, -0.2, 0.1])
    for err, sigma in ((accel_err, accel_sigma_g), (gyro_err, gyro_sigma_dps)):
        # Mean within 4 standard errors, sigma within 4 standard errors (sigma/sqrt(2n) = 0.5 %).
        np.testing.assert_array_less(np.abs(err.mean(axis=0)), 4 * sigma / np.sqrt(n))
        np.testing.assert_allclose(err.std(axis=0), sigma, rtol=4 / np.sqrt(2 * n))
        corr = np.corrcoef(err.T)
        np.testing.assert_array_less(np.abs(corr - np.eye(3)), 4 / np.sqrt(n))
    accel_s, gyro_s = sensors.noise_sigmas(config, p)
    np.testing.assert_allclose([accel_s, gyro_s], [accel_sigma_g, gyro_sigma_dps], rtol=1e-12)


def test_author_accel_sigma_is_in_m_s2_of_the_model_g() -> None:
    accel_s, gyro_s = sensors.noise_sigmas(SensorConfig(gyro_fs_sel=3, accel_fs_sel=2, noise="author"), PRESETS["seed"])
    assert (accel_s, gyro_s) == (2.0, 51.0)  # seed g = 1 m/s^2


def test_datasheet_sigma_follows_bandwidth() -> None:
    config = SensorConfig(noise="datasheet", noise_bandwidth_hz=400.0)
    accel_s, gyro_s = sensors.noise_sigmas(config, PRESETS["crazyflie"])
    np.testing.assert_allclose([accel_s, gyro_s], [230e-6 * 20.0, 0.015 * 20.0], rtol=1e-12)


def test_noise_is_reproducible_and_never_uses_global_rng() -> None:
    p = PRESETS["crazyflie"]
    x = np.broadcast_to(make_state(), (50, 13))
    omega = np.full(4, p.omega_hover)
    config = SensorConfig(noise="datasheet")
    np.random.seed(123)
    global_state = np.random.get_state()[1].copy()
    first = sensors.measure(x, omega, p, config, rng=np.random.default_rng(7))
    again = sensors.measure(x, omega, p, config, rng=np.random.default_rng(7))
    other = sensors.measure(x, omega, p, config, rng=np.random.default_rng(8))
    np.testing.assert_array_equal(first.registers, again.registers)
    assert not np.array_equal(first.gyro_counts, other.gyro_counts)
    np.testing.assert_array_equal(np.random.get_state()[1], global_state)
    quiet = sensors.measure(x, omega, p)  # noise "none" needs no generator and adds nothing
    assert (quiet.gyro_counts == 0).all() and (quiet.accel_counts == [0, 0, 16384]).all()


def test_noise_without_generator_is_an_error() -> None:
    p = PRESETS["seed"]
    with pytest.raises(ValueError, match="default_rng"):
        sensors.measure(make_state(), np.zeros(4), p, SensorConfig(noise="author"))
    with pytest.raises(ValueError, match="default_rng"):
        sensors.measure(make_state(), np.zeros(4), p, SensorConfig(noise="author"), rng=42)


# -------------------------------------------------------------------------------------------------
# Configuration.


def test_full_scale_tables_follow_the_datasheet() -> None:
    assert sensors.ACCEL_LSB_PER_G == (16384.0, 8192.0, 4096.0, 2048.0)
    for fs_sel in range(4):
        config = SensorConfig(gyro_fs_sel=fs_sel, accel_fs_sel=fs_sel)
        assert config.accel_range_g * config.accel_lsb_per_g == 32768.0
        # Gyro sensitivities are rounded in the datasheet: range * LSB within 0.3 % of 2^15.
        assert config.gyro_range_dps * config.gyro_lsb_per_dps == pytest.approx(32768, rel=3e-3)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"gyro_fs_sel": 4}, r"gyro_fs_sel must be an integer FS_SEL in 0\.\.3, got 4"),
        ({"accel_fs_sel": -1}, r"accel_fs_sel must be an integer FS_SEL in 0\.\.3"),
        ({"accel_fs_sel": 1.0}, r"accel_fs_sel must be an integer"),
        ({"gyro_fs_sel": True}, r"gyro_fs_sel must be an integer"),
        ({"noise": "gaussian"}, r"noise must be one of 'none', 'datasheet', 'author'"),
        ({"noise_bandwidth_hz": 0.0}, r"noise_bandwidth_hz must be a finite number of Hz > 0"),
        ({"noise_bandwidth_hz": float("nan")}, r"noise_bandwidth_hz"),
        ({"noise_bandwidth_hz": "50"}, r"noise_bandwidth_hz"),
    ],
)
def test_bad_config_errors_name_the_field_and_the_fix(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        SensorConfig(**kwargs)


def test_config_is_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        SensorConfig().noise = "author"  # type: ignore[misc]


def test_loads_the_authors_sensor_yaml() -> None:
    assert sensors.load_sensor_config(AUTHOR_SENSOR_YAML) == SensorConfig()


def test_config_from_mapping_checks_keys_and_tables() -> None:
    config = sensors.sensor_config_from_mapping({"GYRO_FS_SEL": 2, "noise": "datasheet"})
    assert config == SensorConfig(gyro_fs_sel=2, noise="datasheet")
    with pytest.raises(ValueError, match=r"unknown key 'GYRO_FSSEL' in x\.yaml"):
        sensors.sensor_config_from_mapping({"GYRO_FSSEL": 1}, source="x.yaml")
    with pytest.raises(ValueError, match=r"'Gyro_Scale'.*datasheet fixes it"):
        sensors.sensor_config_from_mapping({"Gyro_Scale": [131, 65, 33, 16]})
    with pytest.raises(ValueError, match=r"gyro_fs_sel.*0\.\.3.*\(in y\.yaml\)"):
        sensors.sensor_config_from_mapping({"GYRO_FS_SEL": 7}, source="y.yaml")
    with pytest.raises(ValueError, match="second time"):
        sensors.sensor_config_from_mapping({"GYRO_FS_SEL": 1, "gyro_fs_sel": 1})


def test_measure_rejects_a_non_config() -> None:
    p = QuadParams(1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="SensorConfig"):
        sensors.measure(make_state(), np.zeros(4), p, {"noise": "none"})  # type: ignore[arg-type]
