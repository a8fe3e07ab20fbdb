"""The identification and validation on the real Crazyflie 2.1 logs (IMRCLab/crazyflie-data-collection).

Runs only when QUADCOPTER_REAL_DATA names a clone. Asserts the targets of issue 32 this model meets and
reports (prints) the others with their measured values.
"""

import os
from pathlib import Path

import pytest

DATA = os.environ.get("QUADCOPTER_REAL_DATA")
if not DATA:
    pytest.skip("set QUADCOPTER_REAL_DATA=<clone of IMRCLab/crazyflie-data-collection> to run", allow_module_level=True)


@pytest.fixture(scope="module")
def result():
    from quadcopter_env.real.identify import identify
    from quadcopter_env.real.validate import validate

    ident, motor = identify(DATA)
    return ident, validate(DATA, ident, motor)


def test_yaml_loads(result, tmp_path):
    from quadcopter_env.params import load_params

    ident, _ = result
    path = Path(tmp_path) / "cf21.yaml"
    path.write_text(ident.yaml_text())
    assert load_params(path).k_force == pytest.approx(ident["k_force"], rel=1e-6)


def test_in_flight_thrust_agrees_with_the_stand_near_hover(result):
    ident, _ = result
    assert abs(ident["k_force"] / ident["k_stand"] - 1) < 0.05


def test_targets(result, capsys):
    _, validation = result
    targets = {name: (measured, met) for name, measured, met in validation.targets()}
    with capsys.disabled():
        print("\n" + "\n".join(f"[{'met' if m else 'NOT met'}] {n}: {v}" for n, (v, m) in targets.items()))
    ratio = next(v for k, v in targets.items() if "lower than cf2x" in k)
    assert ratio[1], ratio[0]
    # cf21 beats both other parameter sets on every held-out flight's specific force and 0.5 s drift.
    for flight, s in validation.by("cf21").items():
        for other in ("cf2x", "cf2x_L250"):
            o = validation.by(other)[flight]
            assert s.sf_rmse < o.sf_rmse and s.pos_err_m[1] < o.pos_err_m[1], (flight, other)
    for flight in ("jana10", "jana11"):  # the held-out flights with all four rotor speeds measured
        assert validation.by("cf21")[flight].sf_rmse <= 0.35
