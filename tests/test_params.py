"""Parameters: presets against model.md section 6, YAML loading, and validation messages."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from quadcopter_env.physics.params import (
    AUTHOR_KEYS,
    COLUMNS,
    FIELDS,
    PRESETS,
    QuadParams,
    load_params,
    params_from_mapping,
    resolve_params,
)

SEED = PRESETS["seed"]
CRAZYFLIE = PRESETS["crazyflie"]

# The original author's model.yaml, verbatim (tests do not read files outside the repo).
AUTHOR_MODEL_YAML = """\
Mass: 1 # kg
Radius: 1 # m
GAccel: 1 # m/s^2
kForce: 1 # kg*m
kTorque: 1 # kg*m^2
"""

OUR_KEYS = {
    "mass": 0.5,
    "arm_length": 0.2,
    "g": 9.81,
    "k_force": 1.0e-6,
    "k_torque": 2.0e-8,
    "omega_min": 10.0,
    "omega_max": 2000.0,
}

RPM_TO_RAD_S = 2 * math.pi / 60


def write_yaml(tmp_path: Path, values: dict, name: str = "model.yaml") -> Path:
    path = tmp_path / name
    path.write_text("".join(f"{k}: {_yaml_number(v)}\n" for k, v in values.items()))
    return path


def _yaml_number(v) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, float) and math.isnan(v):
        return ".nan"
    if isinstance(v, float) and math.isinf(v):
        return ".inf" if v > 0 else "-.inf"
    text = repr(float(v))
    mantissa, _, exponent = text.partition("e")
    if exponent and "." not in mantissa:
        text = f"{mantissa}.0e{exponent}"  # PyYAML reads 1e-06 as a string, 1.0e-06 as a float
    return text


# ------------------------------------------------------------------------------------------------
# Presets (model.md section 6).


def test_seed_preset_matches_model_md():
    assert SEED.to_dict() == {
        "mass": 1.0,
        "arm_length": 1.0,
        "g": 1.0,
        "k_force": 1.0,
        "k_torque": 1.0,
        "omega_min": 0.0,
        "omega_max": 1.0,
    }
    assert SEED.omega_hover == 0.5  # exact: 0.5 * sqrt(1)
    assert SEED.omega_max == 2 * SEED.omega_hover
    assert (SEED.inertia_t, SEED.inertia_z) == (0.5, 1.0)


def test_crazyflie_preset_matches_model_md():
    c = CRAZYFLIE
    assert (c.mass, c.arm_length, c.g, c.k_force, c.k_torque, c.omega_min) == (
        0.027,
        0.0397,
        9.81,
        2.8816e-8,
        7.2404e-10,
        0.0,
    )
    # model.md prints 5 significant digits: half a unit of the last digit.
    assert c.omega_hover == pytest.approx(1515.9, abs=0.05)
    assert c.omega_hover / RPM_TO_RAD_S == pytest.approx(14476, abs=0.5)
    # model.md prints 2273.9 = 1.5 x the rounded 1515.9; 1.5 x 1515.896 = 2273.845 rounds to 2273.8.
    assert c.omega_max == pytest.approx(2273.84, abs=0.005)
    assert c.omega_max == pytest.approx(math.sqrt(2.25) * c.omega_hover, rel=1e-15)
    # Printed to 3 significant digits.
    assert c.inertia_t == pytest.approx(2.13e-5, abs=0.005e-5)
    assert c.inertia_z == pytest.approx(4.26e-5, abs=0.005e-5)


def test_crazyflie_coefficients_follow_from_cf2p_urdf_units():
    """kf = 3.16e-10 N/rpm^2 and km = 7.94e-12 N m/rpm^2 converted to rad/s (5 printed digits)."""
    per_rad_s = (60 / (2 * math.pi)) ** 2
    assert 3.16e-10 * per_rad_s == pytest.approx(CRAZYFLIE.k_force, rel=5e-5)
    assert 7.94e-12 * per_rad_s == pytest.approx(CRAZYFLIE.k_torque, rel=5e-5)


@pytest.mark.parametrize("params", [SEED, CRAZYFLIE], ids=["seed", "crazyflie"])
def test_derived_values(params):
    m, L, k = params.mass, params.arm_length, params.k_force
    assert 4 * k * params.omega_hover**2 == pytest.approx(m * params.g, rel=1e-15)  # hover: 4 k w^2 = m g
    assert params.inertia_t == pytest.approx(m * L**2 / 2, rel=1e-15)
    assert params.inertia_z == pytest.approx(m * L**2, rel=1e-15)
    assert params.num_vehicles is None
    assert params.as_array().shape == (1, len(COLUMNS))
    assert params.as_array(3).shape == (3, len(COLUMNS))
    assert params.as_array()[0, : len(FIELDS)].tolist() == [getattr(params, f) for f in FIELDS]
    assert params.as_array()[0, len(FIELDS) :].tolist() == [0.0, 0.0, 0.0, 0.0]  # point mass, '+' layout


def test_params_are_frozen_and_replace_rederives():
    with pytest.raises(dataclasses.FrozenInstanceError):
        SEED.mass = 2.0  # type: ignore[misc]
    heavy = dataclasses.replace(SEED, mass=4.0)
    assert heavy.omega_hover == 1.0 and heavy.inertia_t == 2.0
    assert heavy != SEED and dataclasses.replace(heavy, mass=1.0) == SEED
    assert hash(dataclasses.replace(heavy, mass=1.0)) == hash(SEED)
    with pytest.raises(ValueError, match="mass"):
        dataclasses.replace(SEED, mass=-1.0)


def test_per_vehicle_fields():
    p = dataclasses.replace(SEED, mass=np.array([1.0, 4.0, 9.0]), omega_max=np.array([1.0, 2.0, 3.0]))
    assert p.num_vehicles == 3
    np.testing.assert_allclose(p.omega_hover, [0.5, 1.0, 1.5])
    np.testing.assert_allclose(p.inertia_z, [1.0, 4.0, 9.0])
    packed = p.as_array()
    assert packed.shape == (3, len(COLUMNS)) and packed.flags.c_contiguous
    np.testing.assert_array_equal(packed[:, FIELDS.index("mass")], [1.0, 4.0, 9.0])
    np.testing.assert_array_equal(packed[:, FIELDS.index("g")], [1.0, 1.0, 1.0])
    assert p.to_dict()["mass"] == [1.0, 4.0, 9.0]
    with pytest.raises(ValueError, match="3 vehicles"):
        p.as_array(2)
    with pytest.raises(ValueError, match="one length"):
        dataclasses.replace(p, g=np.ones(2))
    with pytest.raises(ValueError, match="1-D"):
        dataclasses.replace(SEED, mass=np.ones((2, 2)))
    with pytest.raises(ValueError, match="mass"):
        dataclasses.replace(SEED, mass=np.array([1.0, 0.0]))
    with pytest.raises(ValueError, match="omega_max"):
        dataclasses.replace(SEED, omega_min=np.array([0.0, 2.0]), omega_max=np.array([1.0, 1.5]))


# ------------------------------------------------------------------------------------------------
# YAML loading.


def test_load_our_keys(tmp_path):
    path = tmp_path / "ours.yaml"
    path.write_text(
        "mass: 0.5  # kg\narm_length: 0.2\ng: 9.81\nk_force: 1.0e-6\nk_torque: 2.0e-8\n"
        "omega_min: 10.0\nomega_max: 2000\n"
    )
    p = load_params(path)
    assert p == QuadParams(**OUR_KEYS)
    assert p.source == str(path)
    assert resolve_params(path) == p and resolve_params(str(path)) == p


def test_load_author_model_yaml(tmp_path):
    path = tmp_path / "model.yaml"
    path.write_text(AUTHOR_MODEL_YAML)
    p = load_params(path)
    assert p == SEED  # omega_max defaults to 2 w_h = 1.0, omega_min to 0
    assert set(AUTHOR_KEYS) == {"Mass", "Radius", "GAccel", "kForce", "kTorque"}


def test_author_keys_mix_with_ours(tmp_path):
    path = tmp_path / "mixed.yaml"
    path.write_text(AUTHOR_MODEL_YAML + "omega_max: 3.0\n")
    assert load_params(path) == dataclasses.replace(SEED, omega_max=3.0)
    path.write_text(AUTHOR_MODEL_YAML + "mass: 2.0\n")
    with pytest.raises(ValueError, match=r"'mass'.*second time") as err:
        load_params(path)
    assert str(path) in str(err.value)


def test_a_model_file_of_our_keys_needs_omega_max(tmp_path):
    values = {k: v for k, v in OUR_KEYS.items() if k not in ("omega_min", "omega_max")}
    path = write_yaml(tmp_path, values)
    with pytest.raises(ValueError, match=r"has no omega_max.*twice the hover speed would be omega_max: 2214") as err:
        load_params(path)
    assert str(path) in str(err.value)
    p = load_params(write_yaml(tmp_path, {**values, "omega_max": 3000.0}))
    assert p.omega_min == 0.0 and p.omega_max == 3000.0


def test_a_model_whose_full_throttle_cannot_lift_it_is_refused(tmp_path):
    path = write_yaml(tmp_path, {**OUR_KEYS, "omega_max": 1000.0})  # hover needs 1107 rad/s
    with pytest.raises(ValueError, match=r"omega_max.*must exceed the hover speed 1107.* cannot lift") as err:
        load_params(path)
    assert str(path) in str(err.value)
    heavy = dataclasses.replace(CRAZYFLIE, omega_max=np.array([3000.0, 1000.0]))  # a physics study may
    with pytest.raises(ValueError, match="cannot lift"):
        gym.make("Quadcopter-v0", model=heavy)  # an env may not


def test_a_key_given_twice_in_a_yaml_file_is_refused(tmp_path):
    path = tmp_path / "twice.yaml"
    path.write_text("".join(f"{k}: {_yaml_number(v)}\n" for k, v in OUR_KEYS.items()) + "mass: 0.6\n")
    with pytest.raises(ValueError, match=r"twice.yaml is not valid YAML.*key 'mass' is given twice"):
        load_params(path)


def test_unknown_key_names_key_and_file(tmp_path):
    path = write_yaml(tmp_path, {**OUR_KEYS, "mas": 1.0})
    with pytest.raises(ValueError, match="unknown key 'mas'") as err:
        load_params(path)
    assert str(path) in str(err.value)


def test_missing_key_is_named(tmp_path):
    values = {k: v for k, v in OUR_KEYS.items() if k != "k_torque"}
    path = write_yaml(tmp_path, values)
    with pytest.raises(ValueError, match="k_torque") as err:
        load_params(path)
    assert str(path) in str(err.value)


@pytest.mark.parametrize(
    ("key", "with_omega_max"),
    [(k, True) for k in (*FIELDS, *AUTHOR_KEYS)]
    + [(k, False) for k in (*FIELDS, *AUTHOR_KEYS) if k != "omega_max"],  # default omega_max path
)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
def test_non_finite_values_name_key_and_file(tmp_path, key, bad, with_omega_max):
    values = dict(OUR_KEYS)
    if key in AUTHOR_KEYS:
        del values[AUTHOR_KEYS[key]]
    if not with_omega_max:
        del values["omega_max"]
    values[key] = bad
    path = write_yaml(tmp_path, values)
    with pytest.raises(ValueError, match=f"'{key}'.*finite") as err:
        load_params(path)
    assert str(path) in str(err.value)


_IN_ANY_FILE = [  # also checked without omega_max, where a default is derived from m, g, k
    ("mass", 0.0, "> 0"),
    ("mass", -1.0, "> 0"),
    ("arm_length", 0.0, "> 0"),
    ("arm_length", -0.1, "> 0"),
    ("k_force", 0.0, "> 0"),
    ("k_force", -1.0e-6, "> 0"),
    ("k_torque", -1.0e-9, ">= 0"),
    ("g", -9.81, ">= 0"),
]
_WITH_LIMITS = [
    ("omega_min", -1.0, ">= 0"),
    ("omega_max", 10.0, "exceed omega_min"),  # equal to omega_min
    ("omega_max", 5.0, "exceed omega_min"),
    ("omega_min", 2500.0, "exceed omega_min"),
]


@pytest.mark.parametrize(
    ("key", "value", "needle", "with_omega_max"),
    [(*case, True) for case in _IN_ANY_FILE + _WITH_LIMITS] + [(*case, False) for case in _IN_ANY_FILE],
)
def test_out_of_range_values_name_key_and_file(tmp_path, key, value, needle, with_omega_max):
    values = {**OUR_KEYS, key: value}
    if not with_omega_max:
        del values["omega_max"]
    path = write_yaml(tmp_path, values)
    with pytest.raises(ValueError, match=key) as err:
        load_params(path)
    assert needle in str(err.value)
    assert str(path) in str(err.value)


@pytest.mark.parametrize(("key", "field"), list(AUTHOR_KEYS.items()))
def test_author_key_out_of_range_names_field_and_file(tmp_path, key, field):
    path = tmp_path / "model.yaml"
    path.write_text(AUTHOR_MODEL_YAML.replace(f"{key}: 1", f"{key}: -1"))
    with pytest.raises(ValueError, match=field) as err:
        load_params(path)
    assert str(path) in str(err.value)


def test_zero_drag_torque_and_zero_gravity_are_allowed(tmp_path):
    assert load_params(write_yaml(tmp_path, {**OUR_KEYS, "k_torque": 0.0})).k_torque == 0.0
    assert load_params(write_yaml(tmp_path, {**OUR_KEYS, "g": 0.0})).g == 0.0
    values = {k: v for k, v in OUR_KEYS.items() if k != "omega_max"}
    path = write_yaml(tmp_path, {**values, "g": 0.0})
    with pytest.raises(ValueError, match="omega_max") as err:  # no hover speed to default to
        load_params(path)
    assert str(path) in str(err.value)


@pytest.mark.parametrize("text", ["k_force: 1e-6", "k_force: one", "k_force: true", "k_force: [1, 2]"])
def test_non_numbers_name_key_and_file(tmp_path, text):
    path = tmp_path / "model.yaml"
    # PyYAML (YAML 1.1) reads 1e-6 without a dot as a string: the message says how to write it.
    lines = [f"{k}: {_yaml_number(v)}\n" for k, v in OUR_KEYS.items() if k != "k_force"]
    path.write_text("".join(lines) + text + "\n")
    with pytest.raises(ValueError, match=r"'k_force'.*number") as err:
        load_params(path)
    assert str(path) in str(err.value)
    if "e-6" in text:
        assert "1.0e-3" in str(err.value)


@pytest.mark.parametrize("text", ["", "- 1\n- 2\n", "just text\n"])
def test_non_mapping_yaml_names_file(tmp_path, text):
    path = tmp_path / "model.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match="mapping") as err:
        load_params(path)
    assert str(path) in str(err.value)


def test_invalid_yaml_names_file(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("mass: [1.0\n")
    with pytest.raises(ValueError, match="not valid YAML") as err:
        load_params(path)
    assert str(path) in str(err.value)


def test_params_from_mapping_names_source():
    with pytest.raises(ValueError, match="unknown key 'Massa' in my-dict"):
        params_from_mapping({"Massa": 1.0}, source="my-dict")
    assert params_from_mapping({"Mass": 1, "Radius": 1, "GAccel": 1, "kForce": 1, "kTorque": 1}) == SEED


def test_resolve_params():
    assert resolve_params("seed") is SEED
    assert resolve_params("crazyflie") is CRAZYFLIE
    assert resolve_params(CRAZYFLIE) is CRAZYFLIE
    with pytest.raises(ValueError, match="preset"):
        resolve_params("crazyfly")
    with pytest.raises(ValueError, match="does not exist"):
        resolve_params("/nonexistent/model.yaml")
