"""Micro-SD log and thrust-stand readers on synthetic files written here."""

import math

import numpy as np
import pytest

from quadcopter_env.real.thrust_stand import ThrustStandError, read_thrust_stand
from quadcopter_env.real.usd_log import UsdLogError, read_usd_log, write_usd_log

EVENTS = [
    (0xFFFF, "fixedFrequency", [("gyro.x", "f"), ("acc.z", "f"), ("rpm.m1", "H"), ("pm.vbatMV", "H"), ("x.y", "b")]),
    (8, "estPose", [("locSrv.x", "f")]),
]
RECORDS = [(0xFFFF, 10, (180.0, 1.0, 60000, 3700, -3)), (8, 11, (0.5,)), (0xFFFF, 12, (-90.0, 0.5, 30000, 3650, 4))]


@pytest.mark.parametrize(("version", "tick_s"), [(1, 1e-3), (2, 1e-6)])
def test_versions_and_units(tmp_path, version, tick_s):
    log = read_usd_log(write_usd_log(tmp_path / "log", EVENTS, RECORDS, version=version))
    ff = log.event("fixedFrequency")
    assert log.version == version
    np.testing.assert_allclose(ff["time_s"], [10 * tick_s, 12 * tick_s])
    np.testing.assert_allclose(ff["gyro_x_rad_s"], [math.pi, -math.pi / 2], rtol=1e-6)
    np.testing.assert_allclose(ff["acc_z_m_s2"], [9.81, 4.905], rtol=1e-6)
    np.testing.assert_allclose(ff["rotor_speed_m1_rad_s"], [2000 * math.pi, 1000 * math.pi])
    np.testing.assert_allclose(ff["vbat_V"], [3.7, 3.65])
    np.testing.assert_array_equal(ff["x_y"], [-3, 4])  # no known unit: raw value, name without the dot
    np.testing.assert_allclose(log.event("estPose")["mocap_pos_x_m"], [0.5])


def test_missing_field_and_event(tmp_path):
    log = read_usd_log(write_usd_log(tmp_path / "log", EVENTS, RECORDS))
    with pytest.raises(UsdLogError, match=r"lacks the field.*gyro_y_rad_s"):
        log.require("fixedFrequency", ("gyro_y_rad_s",))
    with pytest.raises(UsdLogError, match="no records of event 'foo'"):
        log.event("foo")


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: write_usd_log(p, EVENTS, RECORDS, corrupt_crc=True), "CRC mismatch"),
        (lambda p: write_usd_log(p, EVENTS, RECORDS, version=3), "unknown log version 3"),
        (lambda p: p.write_bytes(b"weight,pwm\n1,2\n"), "not a Crazyflie micro-SD log"),
        (lambda p: p.write_bytes(write_usd_log(p, EVENTS, RECORDS).read_bytes()[:-9]), "truncated|CRC"),
        (lambda p: p.write_bytes(write_usd_log(p, EVENTS, RECORDS).read_bytes()[:40]), "truncated"),
        (lambda p: None, "cannot read"),
    ],
)
def test_bad_input_one_line(tmp_path, make, message):
    path = tmp_path / "log"
    make(path)
    with pytest.raises(UsdLogError, match=message) as err:
        read_usd_log(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_thrust_stand(tmp_path):
    path = tmp_path / "stand.csv"
    path.write_text(
        "weight[g],pwm,vbat[V],rpm1,rpm2,rpm3,rpm4,v[V]\n-1,0,3.9,0,0,0,0,3.9\n9,20000,3.8,6000,6000,6000,6000,3.8\n"
    )
    stand = read_thrust_stand(path)
    np.testing.assert_allclose(stand.thrust_total_N, [0.0, 10e-3 * 9.81])
    np.testing.assert_allclose(stand.rotor_speed_rad_s[1], 6000 * 2 * math.pi / 60)
    np.testing.assert_allclose(stand.vbat_V, [3.9, 3.8])
    path.write_text("weight[g],pwm\n1,2\n")
    with pytest.raises(ThrustStandError, match=r"missing column.*vbat"):
        read_thrust_stand(path)


def test_cli_bad_data_is_one_line(tmp_path, capsys):
    from quadcopter_env.real import figures, identify, validate

    assert identify.main(["--data", str(tmp_path)]) == 2
    assert validate.main(["--data", str(tmp_path)]) == 2
    assert figures.main(["--data", str(tmp_path), "--out", str(tmp_path / "fig")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("error: ") for line in err)
    assert "cf2.1-stock-prop.csv: no such file" in err[0]  # names the missing file
