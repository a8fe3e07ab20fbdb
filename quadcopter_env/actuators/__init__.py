"""The actuators, one module per command interface with the compiled actuator interface (docs/extending.md):
:mod:`.motor_speeds` (the default, ``action="motor_speeds"``), :mod:`.ctbr` (thrust and body rates through the
Crazyflie's rate loop), :mod:`.pwm` (the Crazyflie's motor commands); :mod:`.crazyflie_firmware` is the firmware
path the last two share."""

from quadcopter_env._moved import forward_names

# Until the move into subpackages this path was the motor-speed actuator's module; its names are still found here.
__getattr__ = forward_names(__name__, "quadcopter_env.actuators", "quadcopter_env.actuators.motor_speeds")
