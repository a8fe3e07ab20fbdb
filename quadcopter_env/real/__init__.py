"""Real Crazyflie 2.1 data in, parameters out: micro-SD log and thrust-stand readers, identification, validation.

| module | public API | CLI (``python ...``) |
|---|---|---|
| :mod:`.usd_log` | ``read_usd_log``, ``UsdLog``, ``UsdLogError``, ``write_usd_log`` | |
| :mod:`.thrust_stand` | ``read_thrust_stand``, ``ThrustStand``, ``ThrustStandError`` | |
| :mod:`.flight` | ``load_flight``, ``load_flights``, ``Flight``, ``FIT_FLIGHTS``, ``HELD_OUT_FLIGHTS`` | |
| :mod:`.rigid` | ``RigidModel``, ``model_from_params``, ``rollout``, ``rollout_path``, ``DRONE_MODELS_CF2X_L250`` | |
| :mod:`.identify` | ``identify``, ``Identification``, ``Estimate``, ``fit_*`` | ``-m quadcopter_env.real.identify`` |
| :mod:`.validate` | ``validate``, ``Validation``, ``one_step``, ``drift`` | ``-m quadcopter_env.real.validate`` |
| :mod:`.figures` | ``make_figures`` | ``-m quadcopter_env.real.figures`` |
| :mod:`.replay` | ``replay``, ``fly_twin``, ``Twin``, ``write_twin_recording`` | ``-m quadcopter_env.real.replay`` |
| :mod:`.synthetic` | ``write_synthetic_data``, ``simulate_flight``, ``TRUTH`` (a clone from known constants) | |

Every CLI takes ``--data <clone of IMRCLab/crazyflie-data-collection>`` and reports bad input in one line.
"""

from quadcopter_env.real.thrust_stand import ThrustStand, ThrustStandError, read_thrust_stand
from quadcopter_env.real.usd_log import UsdLog, UsdLogError, read_usd_log, write_usd_log

__all__ = [
    "ThrustStand",
    "ThrustStandError",
    "UsdLog",
    "UsdLogError",
    "read_thrust_stand",
    "read_usd_log",
    "write_usd_log",
]
