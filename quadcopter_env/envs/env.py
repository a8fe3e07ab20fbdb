"""``Quadcopter-v0``: hover a quadcopter at a target point (or track a moving reference), on the exact analytic
model."""

from __future__ import annotations

import numbers
import types
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from quadcopter_env.engine.core import (  # noqa: F401 (any_strides_example, params_from_row: re-exported, their old home)
    HOVER_INFO_KEYS,
    SimulationCore,
    any_strides_example,
    budget_spec,
    check_action_shape,
    check_render_mode,
    kernel_action,
    params_from_row,
    reward_keys,
)
from quadcopter_env.engine.settings import (  # noqa: F401 (re-exported: the settings' old home)
    DEFAULT_SUBSTEPS,
    MAX_RK4_STEP_S,
    RESET_OPTIONS,
    EnvSettings,
    check_substeps,
    substeps_for,
)
from quadcopter_env.engine.simulator import compiled_entry
from quadcopter_env.layout import W_OMEGA, W_TERMS, Layout, observation_low
from quadcopter_env.physics.params import QuadParams
from quadcopter_env.sim.realism import RealismSettings


def _max_episode_steps_of_make(frame: types.FrameType) -> int | None:
    """``max_episode_steps=K`` of the ``gym.make`` call now setting the env's spec, or None.

    ``gym.make`` keeps K to itself: it wraps a ``TimeLimit`` outside the env and hands the env a spec
    without it. The env truncates itself after ``episode_seconds``, so a K longer than that would be cut
    short while ``env.spec`` claimed K. ``make`` sets the spec from its own frame (``frame``, the one that
    set it), so K is read there; from any other caller the env keeps its own budget.
    """
    if frame.f_code is not gym.envs.registration.make.__code__:
        return None
    given = frame.f_locals.get("max_episode_steps")
    if isinstance(given, numbers.Integral) and not isinstance(given, bool) and given > 0:
        return int(given)
    return None  # None, or -1 (no TimeLimit): the env's own budget


class QuadcopterEnv(gym.Env[np.ndarray, np.ndarray]):
    """
    ## Description

    A '+'-layout quadcopter (motors front, left, back, right) must fly to and hover at a target point
    1 m above the origin with yaw 0. The model is the exact analytic rigid-body model of the paper
    "quadcopter package" (dinay-kingkiller), corrected: thrust ``k w^2`` per motor along the body z axis,
    roll/pitch moments ``k L (w_l^2 - w_r^2)``, ``k L (w_b^2 - w_f^2)``, yaw moment
    ``k_tau (w_f^2 + w_b^2 - w_l^2 - w_r^2)``, gravity along ``-n_z``, point-mass inertia. It is integrated
    with classical RK4 on a 13-value quaternion state (no gimbal lock) with ``substeps`` steps per control
    period, motor speeds held constant over the period; the substep count follows ``control_hz`` so that no
    RK4 step exceeds :data:`MAX_RK4_STEP_S` (2.5 ms, the accuracy study of benchmarks/substep_error.py).
    There is no noise, drag or ground contact.

    Frames: N is inertial with z up; C is the body with ``c_x`` to the front motor, ``c_y`` to the left
    motor, ``c_z`` the thrust axis. Euler angles are the paper's roll ``a`` about x, then pitch ``b`` about
    the new y, then yaw ``c`` about the new z (intrinsic X-Y'-Z'', not aerospace Z-Y-X).

    ## Action Space

    ``Box(-1, 1, (ACTION_SIZE,), float32)`` (the actuator's ``ACTION_SIZE``: 4 for every shipped one), in every
    mode of the ``action`` keyword; values outside [-1, 1] are clipped.
    By default (``action="motor_speeds"``): motor speed commands mapped affinely to ``[omega_min, omega_max]``
    of the model (rad/s). A NaN/inf, a wrongly shaped action, or one of
    booleans, complex numbers or text raises ``ValueError``. For the default ``crazyflie`` model the hover
    action is 1/3 on every motor.

    | Num | Action         | Unit of the mapped value | Min         | Max         |
    |-----|----------------|--------------------------|-------------|-------------|
    | 0   | front motor    | rad/s                    | omega_min   | omega_max   |
    | 1   | left motor     | rad/s                    | omega_min   | omega_max   |
    | 2   | back motor     | rad/s                    | omega_min   | omega_max   |
    | 3   | right motor    | rad/s                    | omega_min   | omega_max   |

    Front and back rotors spin clockwise seen from above, left and right counter-clockwise.

    ``action="pwm"`` (:mod:`quadcopter_env.actuators.pwm`): the four 16-bit motor commands the Crazyflie's
    firmware writes, in the airframe's motor order (M1..M4 on ``cf2x``): ``round((a + 1) / 2 * 65535)``, 0 to
    65535; each becomes the thrust of Bitcraze's 2015 PWM-to-thrust table (per motor, 0 to 0.157 N), then the
    model's motor speed of that thrust (``k w^2``, clipped to its range). No battery sag. Models that need
    more than 0.157 N per motor to hover are refused. A model with a ``pwm_curve`` (``cf21``) flies its thrust
    stand's curve instead: PWM and the constant ``battery_voltage_v`` (default 3.7 V) give the rotor speed, or
    with ``battery_voltage_v="sag"`` PWM and the model's battery under load (``info["battery_voltage_v"]``).

    ``action="ctbr"`` (:mod:`quadcopter_env.actuators.ctbr`): collective thrust and body rates through the
    firmware's rate controller (its PIDs at 500 Hz inside the RK4 steps, which must then be 2 ms: 5 substeps
    at 100 Hz; its X mixer; battery compensation as ideal), on the true body rates:

    | Num | Action                         | Unit      | at -1 | at 1  |
    |-----|--------------------------------|-----------|-------|-------|
    | 0   | thrust command (all motors)    | counts    | 0     | 65535 (0.12 N per motor) |
    | 1   | roll rate ``w_x`` (frame C)    | deg/s     | -720  | 720   |
    | 2   | pitch rate ``w_y`` (frame C)   | deg/s     | -720  | 720   |
    | 3   | yaw rate ``w_z`` (frame C)     | deg/s     | -400  | 400   |

    The firmware's pitch-rate setpoint is ``-w_y``. Only the X layout (``model="cf2x"``) is accepted.
    ``actuator_pwm.hover_action(params)`` and ``actuator_ctbr.hover_action(params)`` give the hover action;
    docs/model.md section 12 gives every constant's source.

    ## Observation Space

    ``Box(float32, (12,))``, the paper's 12-value state relative to the target:

    | Num | Observation                    | Unit  | Frame | Min    | Max   |
    |-----|--------------------------------|-------|-------|--------|-------|
    | 0   | roll ``a``                     | rad   | -     | -pi    | pi    |
    | 1   | pitch ``b``                    | rad   | -     | -pi/2  | pi/2  |
    | 2   | yaw ``c``                      | rad   | -     | -pi    | pi    |
    | 3   | roll rate ``a_dot``            | rad/s | -     | -inf   | inf   |
    | 4   | pitch rate ``b_dot``           | rad/s | -     | -inf   | inf   |
    | 5   | yaw rate ``c_dot``             | rad/s | -     | -inf   | inf   |
    | 6   | ``x - x*``                     | m     | N     | -inf   | inf   |
    | 7   | ``y - y*``                     | m     | N     | -inf   | inf   |
    | 8   | ``z - z*``                     | m     | N     | -inf   | inf   |
    | 9   | ``vx``                         | m/s   | N     | -inf   | inf   |
    | 10  | ``vy``                         | m/s   | N     | -inf   | inf   |
    | 11  | ``vz``                         | m/s   | N     | -inf   | inf   |

    Euler rates are ``J^-1 w_C``; termination at ``max_tilt_rad < pi/2`` keeps ``|b|`` away from gimbal lock.

    ``observation="rotation_matrix"`` (18 entries: no gimbal lock, so tilts up to pi can be flown) and
    ``observation="imu"`` (12 entries: what the vehicle's ICM-20948 measures, through its noise and int16
    registers, :mod:`quadcopter_env.sim.sensors`) replace the attitude entries; position error and velocity stay
    the last six entries of every mode:

    | Num (rotation_matrix) | Observation                                   | Unit  | Frame  |
    |-----------------------|-----------------------------------------------|-------|--------|
    | 0-8                   | ``R_NC`` row-major: ``R_00, R_01, ..., R_22`` | -     | N <- C |
    | 9-11                  | body rates ``w_C`` (x, y, z)                  | rad/s | C      |
    | 12-14                 | ``x - x*``, ``y - y*``, ``z - z*``            | m     | N      |
    | 15-17                 | ``vx``, ``vy``, ``vz``                        | m/s   | N      |

    | Num (imu) | Observation                                                     | Unit  | Frame |
    |-----------|-----------------------------------------------------------------|-------|-------|
    | 0-2       | accelerometer: specific force ``(0, 0, T/m) + R_NC^T F_dist / m`` | m/s^2 | C     |
    | 3-5       | gyroscope: body rates ``w_C``                                   | rad/s | C     |
    | 6-8       | ``x - x*``, ``y - y*``, ``z - z*``                              | m     | N     |
    | 9-11      | ``vx``, ``vy``, ``vz``                                          | m/s   | N     |

    The realism keywords extend it, in this order: the measurement of ``observation`` (12 or 18 entries),
    then with ``position_error_integral=b`` three entries, then with ``action_history=K`` the last K actions
    (4 K entries, oldest first):

    | Num          | Observation                                              | Unit | Frame | Min | Max |
    |--------------|----------------------------------------------------------|------|-------|-----|-----|
    | M, M+1, M+2  | ``sum dt (x - x*)``, ``... (y - y*)``, ``... (z - z*)``  | m s  | N     | -b  | b   |

    (M = 12, or 18 with ``"rotation_matrix"``.) With ``task="track"`` (see Tracking) the task's own block sits
    right after the measurement, before these two, and the measurement's position error is taken to the
    reference position ``p*(t)``:

    | Num (track)   | Observation                                | Unit  | Frame | Min  | Max |
    |---------------|--------------------------------------------|-------|-------|------|-----|
    | M, M+1, M+2   | ``vx - vx*``, ``vy - vy*``, ``vz - vz*``   | m/s   | N     | -inf | inf |
    | M+3, M+4, M+5 | ``ax*``, ``ay*``, ``az*``                  | m/s^2 | N     | -inf | inf |

    | M+6+3(k-1) .. M+8+3(k-1) | ``p*(t + k dt_la) - p_N``, k = 1..K         | m     | N     | -inf | inf |

    The velocity error to the reference velocity ``v*(t)`` is taken from the true state (no noise or
    delay); ``a*(t)`` is the reference's acceleration, the feed-forward a tracking controller needs. With
    ``reference_lookahead=K`` (0, none, by default) the block ends with the look-ahead: the reference K times
    ahead, ``dt_la = reference_lookahead_spacing_s`` apart, relative to the true position (blocks
    ``lookahead_<k>_m``).

    Each entry of the position error integral adds the position error the policy observes
    (after noise and delay, as in the measurement) times the control period at every step, clipped to
    ``+-b`` (anti-windup); it is 0 in the first observation of every episode. A vehicle's firmware computes
    the same sum from its state estimate.

    ## Tracking

    ``task="track"`` (:mod:`quadcopter_env.tasks.track`) follows a reference that moves with episode time:
    ``reference="figure8"`` (``x = s_x sin(w t), y = s_y sin(2 w t)``, the default), ``"circle"``,
    ``"lissajous"`` or ``"waypoints"`` (straight segments at ``speed_m_s`` through waypoints drawn per episode),
    each shifted by a time offset drawn per episode (``random_phase``). Its reward terms are ``alive``,
    ``position_error``, ``velocity_error``, ``attitude``, ``yaw``, ``body_rate``, ``effort`` and ``crash``
    (:class:`~quadcopter_env.tasks.track.TrackWeights`); an episode also terminates further than
    ``max_position_error_m`` from the reference position (``"flight_volume"``). Its criterion: not terminated
    and RMS position error over the last 5 s under 0.1 m. Its keywords:

    | Keyword (track)       | Default              | Meaning                                                   |
    |-----------------------|----------------------|-----------------------------------------------------------|
    | reference             | ``"figure8"``        | ``"circle"``, ``"figure8"``, ``"lissajous"``, ``"waypoints"`` |
    | size_m                | 1.0                  | half extents ``(s_x, s_y)`` of the periodic paths (m), 1 or 2 |
    | period_s              | 10.0                 | period of the periodic paths (s): peak speed 1.40 m/s (figure8) |
    | lissajous_ratio       | (3, 2)               | frequencies ``(a, b)`` of ``"lissajous"`` in units of ``w`` |
    | lissajous_phase_rad   | pi/2                 | phase of x of ``"lissajous"`` (rad)                       |
    | speed_m_s             | 1.0                  | speed along the waypoint loop (m/s)                       |
    | num_waypoints         | 4                    | waypoints per loop, 2 to 8                                |
    | waypoint_box_m        | (1, 1, 0.3)          | waypoints uniform in ``centre_N +-`` this (m), scalar or 3 |
    | centre_N              | (0, 0, 1)            | centre of the path (m, N); the periodic paths' height     |
    | random_phase          | True                 | a time offset per episode (uniform over one period/loop)  |
    | max_position_error_m  | 1.5                  | terminate further than this from the reference (m)        |
    | max_tilt_rad          | 1.0                  | tilt that terminates (rad)                                |
    | ground_z_m            | 0.0                  | ground height (m)                                         |
    | start_position_m      | 0.2                  | start position range around the reference's (m), scalar or 3 |
    | start_euler_rad       | (0.2, 0.2, 0.3)      | start roll, pitch, yaw range (rad)                        |
    | start_velocity_m_s    | 0.2                  | start velocity range around the reference's (m/s), scalar or 3 |
    | start_body_rate_rad_s | 0.5                  | start body-rate range (rad/s), scalar or 3                |
    | reference_lookahead   | 0                    | future reference positions observed, 0 to 20              |
    | reference_lookahead_spacing_s | 0.1          | time between two look-ahead points (s)                    |

    ## Rewards

    The reward is the sum of named, weighted terms (weights from ``reward_weights``; each term is also in
    ``info["reward_<name>"]``):

    | Term        | Value per step                                        | Default weight |
    |-------------|-------------------------------------------------------|----------------|
    | alive       | ``+w`` while not terminated                           | 1.5            |
    | position    | ``-w min(|p - p*|, 1)`` (m)                           | 1.0            |
    | velocity    | ``-w min(|v|, 2)`` (m/s)                              | 0.06           |
    | attitude    | ``-w tilt`` (rad, c_z against n_z)                    | 0.1            |
    | yaw         | ``-w min(|c|, 1)`` (rad)                              | 0.1            |
    | body_rate   | ``-w min(|w_C|, 5)`` (rad/s)                          | 0.02           |
    | effort      | ``-w min(|action - hover_action|^2, 1)``              | 0.01           |
    | crash       | ``-w`` on the terminating step                        | 10.0           |

    Surviving always pays: with the default weights the penalties of a step sum to at most 1.43 while flying
    (the caps bound them; the tilt is below ``max_tilt_rad``), less than the alive bonus, so every step alive
    earns at least 0.07 and the step a crash ends at most -10. The return rises with every step survived and,
    at equal length, the closer the vehicle holds the target. The caps lie beyond the start distribution.

    ## Starting State

    Position ``target_N`` + uniform ``+-start_position_m`` per axis (default 0.5 m), roll and pitch uniform
    in ``+-0.35`` rad, yaw ``+-0.5`` rad (``start_euler_rad``), velocity ``+-0.5`` m/s per axis
    (``start_velocity_m_s``), body rates ``+-1`` rad/s per axis (``start_body_rate_rad_s``), all from the
    seeded generator. ``reset(options=...)`` sets any of ``position`` (m, N), ``velocity`` (m/s, N),
    ``euler`` (rad), and ``euler_rates`` (rad/s) or ``body_rates`` (rad/s, C) exactly; the rest is drawn. A
    start state that would already terminate raises ``ValueError`` naming the reason. ``step`` before the
    first ``reset`` raises: through ``gym.make`` Gymnasium's ``OrderEnforcing`` wrapper raises
    ``gymnasium.error.ResetNeeded``; the bare class raises ``RuntimeError``.

    ## Episode End

    ### Termination (the physics failed)
    1. The centre of mass is at or below ``ground_z_m`` (default 0 m): the vehicle hit the ground.
    2. Any position axis is further than ``flight_half_width_m`` (default 2 m) from the target.
    3. The tilt exceeds ``max_tilt_rad`` (default 1.0 rad).
    4. The state is not finite.

    ``info["termination"]`` names the reason (``""`` while flying).

    ### Truncation (time only)
    After ``episode_seconds`` (default 10 s, i.e. 1000 steps at 100 Hz); ``env.spec.max_episode_steps``
    shows this budget in steps. ``gym.make(..., max_episode_steps=K)`` makes every episode K steps long
    instead, shorter or longer (the env takes K from ``make`` and ``make``'s ``TimeLimit`` agrees with it),
    as ``gym.make_vec(..., max_episode_steps=K)`` does for the vector env.

    ## Information

    ``info`` holds ``reward_<term>`` for each term, ``state`` (the true 13-value state
    ``p_N, v_N, q_NC [w x y z], w_C``, float64) and ``motor_speeds_rad_s`` (the applied speeds, float64).

    ## Arguments

    | Keyword                 | Default              | Meaning                                               |
    |-------------------------|----------------------|-------------------------------------------------------|
    | model                   | ``"crazyflie"``      | preset (``"crazyflie"``, ``"seed"``, ``"cf2x"``,      |
    |                         |                      | ``"cf21"``), YAML path, or QuadParams                 |
    | control_hz              | 100.0                | control rate (Hz)                                     |
    | substeps                | None (4 at 100 Hz)   | RK4 steps per control period; None: the fewest within |
    |                         |                      | MAX_RK4_STEP_S; more may be given, fewer are refused  |
    | allow_coarse_rk4        | False                | True: accept fewer substeps (larger error), e.g. one  |
    |                         |                      | RK4 step per control step for a comparison            |
    | episode_seconds         | 10.0                 | episode length before truncation (s)                  |
    | task                    | ``"hover"``          | a registered task (docs/extending.md); its keywords follow |
    | action                  | ``"motor_speeds"``   | ``"motor_speeds"``, ``"pwm"`` or ``"ctbr"`` (Action Space) |
    | target_N                | (0, 0, 1)            | target position (m, N)                                |
    | max_tilt_rad            | 1.0                  | tilt that terminates (rad), in (0, pi/2); up to pi    |
    |                         |                      | (never) with a non-Euler observation                  |
    | flight_half_width_m     | 2.0                  | flight volume half width around the target (m), scalar or 3 |
    | ground_z_m              | 0.0                  | ground height (m)                                     |
    | start_position_m        | 0.5                  | start position range (m), scalar or 3                 |
    | start_euler_rad         | (0.35, 0.35, 0.5)    | start roll, pitch, yaw range (rad)                    |
    | start_velocity_m_s      | 0.5                  | start velocity range (m/s), scalar or 3               |
    | start_body_rate_rad_s   | 1.0                  | start body-rate range (rad/s), scalar or 3            |
    | reward_weights          | see Rewards          | mapping of term name to weight, or ``RewardWeights``  |
    | render_mode             | None                 | None; ``"rgb_array"``: ``render()`` returns an RGB frame; |
    |                         |                      | ``"human"``: a pygame window shows every step         |
    | disturbance             | None                 | None, ``"l2f"``, mapping: constant force, torque, OU gust |
    | observation             | ``"euler"``          | ``"euler"`` (12), ``"rotation_matrix"`` (18) or ``"imu"`` (12) |
    | action_history          | 0                    | the last K actions appended to the observation, oldest first |
    | position_error_integral | None                 | None, or b > 0 (m s): the observed position error's   |
    |                         |                      | integral appended, each axis clipped to +-b           |
    | position_error_integral | None                 | None, or r > 0 (m): the integral adds the error only  |
    | _radius_m               |                      | while the observed error is within r (no windup far away) |
    | observation_noise       | None                 | None, ``"l2f"`` or a mapping of Gaussian sigmas per component |
    | observation_delay_steps | 0                    | the policy sees the measurement of k control steps ago; |
    |                         |                      | ``"radio"``: 20 ms of PC radio link (2 steps at 100 Hz) |
    | randomize               | None                 | None, ``"cf2x"``, ``"cf21"``, mapping name -> (low, high) |
    | imu                     | ±2000 dps, ±8 g      | ``SensorConfig`` of the ``"imu"`` observation          |
    | battery_voltage_v       | None                 | None (3.7 V), V > 0 or "sag": ``action="pwm"``'s battery |
    |                         |                      | on a stand PWM curve (``cf21``)                        |
    | gyro_lpf_hz             | None                 | None, ``"firmware"`` (80 Hz) or a cut-off in (0, 500) Hz: |
    |                         |                      | ``action="ctbr"``'s loop reads the filtered gyro       |
    | setpoint_thrust_cap     | None                 | None, ``"rpyt"`` (0 below 1000, cut at 60000 counts) or |
    |                         |                      | a cap (counts): ``action="ctbr"``'s thrust command     |

    The realism keywords (docs/model.md section 11, :mod:`quadcopter_env.sim.realism`) are off by default. With
    ``model="cf2x"`` (X layout) the actions are the Bitcraze motors M1 front-right, M2 back-right, M3
    back-left, M4 front-left. With them, ``info`` also holds ``disturbance`` (force N, frame N; torque N m,
    frame C) and ``episode_params`` (the drawn model, ``params.COLUMNS`` order); ``state`` stays the truth.

    Unknown keywords and bad values raise at construction, naming the keyword; numbers must be real numbers
    (not text or booleans), counts integers.

    ## Version History

    - v0: initial version.
    - v0, later: the native vector env's default autoreset mode is Gymnasium's default ``NEXT_STEP`` (was
      ``SAME_STEP``; the SB3 adapter asks for ``SAME_STEP`` itself, so training is unchanged) and
      ``DISABLED`` is supported; ``max_episode_steps`` given to ``gym.make`` or ``gym.make_vec`` sets the
      episode length. ``substeps`` defaults to the fewest within :data:`MAX_RK4_STEP_S` for the
      ``control_hz`` given (4 at the default 100 Hz, so the default physics is bit for bit unchanged).
    - v0, later: realism options as keywords (``disturbance``, ``observation``, ``action_history``,
      ``observation_noise``, ``observation_delay_steps``, ``randomize``, ``imu``) and the ``cf2x`` preset, all
      off by default: the default trajectories are bit for bit unchanged (tests/test_regression.py).
    - v0, later, reward revision: alive bonus 0.6 -> 1.5 and every penalty quantity capped (distance 1 m, speed
      2 m/s, yaw 1 rad, body rate 5 rad/s, effort 1), so that every step alive earns more than a crash. Under
      the first weights (unbounded penalties) an agent more than 0.6 m from the target earned more by
      crashing at once than by flying on. Same terms, info keys, spaces and dynamics.
    - v0, later: in the native vector env, ``infos["termination"]`` of a step that reports no reason (all
      ``""``) is one read-only array shared by such steps, as the masks of one step are one read-only array.
    - v0, later: the realism option ``position_error_integral`` (the clipped integral of the observed position
      error, 3 entries after the measurement, before the action history), off by default: the default
      trajectories and every existing option's observations are bit for bit unchanged.
    - v0, later: in the native vector env, the all-True info mask is one read-only array shared by every step
      (it was one per step).
    - v0, later: the tracking task ``task="track"`` (references ``"circle"``, ``"figure8"``, ``"lissajous"``,
      ``"waypoints"``, a time offset drawn per episode; the velocity error to the reference and the
      reference's acceleration observed after the measurement; reward terms of its own). The task
      interface's ``initial_s`` draws a task's reference with the start state; the native vector env and the
      SB3 adapter report a task's own reward terms and termination reasons. The hover task's draws and
      trajectories are bit for bit unchanged.
    - v0, later: the ``action`` keyword: ``"motor_speeds"`` (the default, unchanged), ``"pwm"`` (the
      Crazyflie's 16-bit motor commands through Bitcraze's PWM-to-thrust table) and ``"ctbr"`` (thrust and
      body rates through the firmware's 500 Hz rate PIDs and X mixer). The hover action, the effort penalty's
      reference and the action history's start, is now one value per action entry; the default trajectories
      are bit for bit unchanged.
    - v0, later: the realism option ``position_error_integral_radius_m`` (conditional integration: the
      position error integral holds while the observed error is farther than r from the target), off by
      default: the default trajectories and every existing option's observations are bit for bit unchanged.
    - v0, later: the ``cf21`` preset (the Crazyflie 2.1 identified from real flights, configs/cf21.yaml), its
      ``randomize="cf21"`` range, and ``action="pwm"`` on its 2021 thrust-stand curve with the realism keyword
      ``battery_voltage_v``; every other model's ``pwm`` and the default trajectories are bit for bit unchanged.
    - v0, later: ``battery_voltage_v="sag"``: ``action="pwm"`` on a stand curve with the model's battery under
      load (``QuadParams.battery``, identified for ``cf21``: sag, lag, discharge), its loaded voltage in
      ``info["battery_voltage_v"]``; off by default, the default and every constant-voltage trajectory bit for
      bit unchanged.
    - v0, later: the realism options ``gyro_lpf_hz`` and ``setpoint_thrust_cap`` of ``action="ctbr"`` (the
      firmware's gyro filter in its rate loop, the commander's thrust limits) and ``observation_delay_steps=
      "radio"``, all off by default: the default trajectories and ``ctbr``'s without them are bit for bit
      unchanged.
    - v0, later: the tracking task's look-ahead ``reference_lookahead=K`` (K future reference positions
      relative to the vehicle, ``reference_lookahead_spacing_s`` apart, after the task's block), off by
      default: the default trajectories and every tracking observation without it are bit for bit unchanged.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"], "render_fps": 100}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        self.settings = EnvSettings.from_kwargs(**kwargs)
        self.settings.realism.check_params(self.settings.params)
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": self.settings.control_hz}
        self._window: Any = None
        if render_mode == "human":
            from quadcopter_env.viz.render import HumanWindow

            self._window = HumanWindow(self.settings.control_hz)
        self._action_shape = (self.settings.actuator_component.ACTION_SIZE,)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=self._action_shape, dtype=np.float32)
        self.observation_space = observation_space(self.settings.realism, self.settings.task_observation)

        s = self.settings
        self._core = SimulationCore(s, 1, s.max_steps)
        self._work = np.zeros(W_TERMS + s.task_component.NUM_TERMS)  # W_* columns, then the reward terms
        task = s.task_component
        self._reasons = task.TERMINATION_REASONS
        # The reward terms' info keys of a task other than hover (whose info step() spells out), else None.
        keys = reward_keys(task.REWARD_TERMS)
        self._term_keys = None if keys == HOVER_INFO_KEYS[: len(keys)] and task.NUM_TERMS == 8 else keys
        self._reset_info = {**dict.fromkeys(keys, 0.0), "state": None, "motor_speeds_rad_s": None, "termination": ""}
        self._was_reset = False
        self._reset_kernel: Any = None  # the reset kernel's machine code (compiled_entry), resolved once
        self._spec: gym.envs.registration.EnvSpec | None = None
        self._bind_core()

    def _bind_core(self) -> None:
        """The core's arrays and tables the step passes, as attributes of the env (one lookup each per step)."""
        core = self._core
        self._x, self._vehicle, self._constants = core.x, core.vehicle, core.constants
        self._rng_states = core.rng_states
        self._step_kernels = core.step_entries  # by the actions' dtype
        self._info_columns = core.info_columns
        self._obs_size = core.obs_size
        self._next_double: int | None = None  # the generator's C function, set by _bind_rng

    spec = budget_spec(
        "The spec ``gym.make`` made this env from, with ``max_episode_steps`` the env's own step budget."
    )

    def _spec_budget(self, spec: gym.envs.registration.EnvSpec, frame: types.FrameType) -> int:
        """The spec's step budget: its own (a ``TimeLimit`` of its registration), else the env's, from
        ``gym.make``'s ``max_episode_steps`` if given (``frame``: the caller that sets the spec)."""
        if spec.max_episode_steps is not None:
            return spec.max_episode_steps
        given = _max_episode_steps_of_make(frame)
        if given is not None:
            self._core.set_max_steps(given)
        return self._core.max_steps

    @property
    def params(self) -> QuadParams:
        """The model's nominal parameters."""
        return self._core.params

    @property
    def episode_params(self) -> QuadParams:
        """The parameters of the current episode: the nominal ones, or those ``randomize`` drew."""
        return self._core.episode_params(0)

    @property
    def task_state(self) -> np.ndarray:
        """A copy of the task's per-vehicle state: its reference now (position first, m, N), then the episode's
        draws (the task's ``STATE`` layout; :func:`quadcopter_env.tasks.track.reference_path` reads it)."""
        return self._core.task_states[0].copy()

    @property
    def state(self) -> np.ndarray:
        """A copy of the true 13-value state ``p_N, v_N, q_NC, w_C`` (float64)."""
        return self._x[0].copy()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        draw = options is None  # else: the start state with the options applied, drawn the same way
        if not draw:
            self._x[0] = self.settings.start_state(self.np_random, options, self._core.task_states[0])
        self._bind_rng()
        obs, state, omega = _empty(self._obs_size, _F32), _empty(13), _empty(4)
        if self._reset_kernel is None:
            reset = self._core.kernels.single_reset
            self._reset_kernel = compiled_entry(reset, draw, *self._kernel_state(), obs, state, omega)
        self._reset_kernel(draw, *self._kernel_state(), obs, state, omega)
        self._was_reset = True
        info = self._reset_info.copy()  # the keys of a step's info, in order
        info["state"], info["motor_speeds_rad_s"] = state, omega  # this call's own arrays, as a step's
        if self._info_columns:
            self._add_realism_info(info)
        if self._window is not None:
            self._window.show(self._frame())
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        given, kernel = action, None
        if type(action) is np.ndarray and action.ndim == 1:
            # Compiled for the dtype (any strides; it checks the length) once the env is reset and bound.
            kernel = self._step_kernels.get(action.dtype)
        if kernel is None:
            action, kernel = self._step_kernel_for(action)
        # New arrays each step, written by the kernel: a caller may keep every observation and info.
        obs, state, omega = _empty(self._obs_size, _F32), _empty(13), _empty(4)
        # The kernel counts the episode's steps (truncated once they reach the budget). The arguments are
        # spelled out: a fifth faster to pass than *self._kernel_state().
        result = kernel(
            action, self._x, self._vehicle, self._constants, self._work, self._next_double, self._rng_states, obs,
            state, omega,
        )  # fmt: skip
        if self._term_keys is not None:
            return self._step_result(given, result, obs, state, omega)
        code, truncated, reward, alive, position, velocity, attitude, yaw, body_rate, effort, crash = result
        if code < 0:
            self._refuse(given)
        # The hover task's info: one dict display in HOVER_INFO_KEYS order (inline: a call costs as much as a
        # third of building it; a copy of a template and 11 assignments, 60% more).
        info = {
            "reward_alive": alive,
            "reward_position": position,
            "reward_velocity": velocity,
            "reward_attitude": attitude,
            "reward_yaw": yaw,
            "reward_body_rate": body_rate,
            "reward_effort": effort,
            "reward_crash": crash,
            "state": state,
            "motor_speeds_rad_s": omega,
            "termination": self._reasons[code],
        }
        if self._info_columns:
            self._add_realism_info(info)
        if self._window is not None:
            self._window.show(self._frame())
        return obs, reward, code != 0, truncated, info

    def _step_result(
        self, given: Any, result: tuple[Any, ...], obs: np.ndarray, state: np.ndarray, omega: np.ndarray
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """:meth:`step`'s result for a task other than hover, whose reward terms it names from the task."""
        code, truncated, reward = result[0], result[1], result[2]
        if code < 0:
            self._refuse(given)
        info = dict(zip(self._term_keys, result[3:], strict=True))
        info["state"], info["motor_speeds_rad_s"] = state, omega
        info["termination"] = self._reasons[code]
        if self._info_columns:
            self._add_realism_info(info)
        if self._window is not None:
            self._window.show(self._frame())
        return obs, reward, code != 0, truncated, info

    def _refuse(self, given: Any) -> None:
        check_action_shape(given, self._action_shape)  # raises if the length is wrong
        raise ValueError(f"action must be finite, got {given!r}")

    def _step_kernel_for(self, action: Any) -> tuple[np.ndarray, Any]:
        """The action as the kernel takes it (a float32 or float64 ``(ACTION_SIZE,)`` array, else a new float64 one, or
        a ``ValueError`` saying why not) and the step kernel compiled for its dtype; before the first step
        after a reset or unpickling, refuse if never reset, else bind the generator."""
        if self._next_double is None:
            if not self._was_reset:
                raise RuntimeError("call reset() before step(): the env has no state yet")
            self._bind_rng()
        action = kernel_action(action, self._action_shape)
        kernel = self._step_kernels.get(action.dtype)
        if kernel is None:
            outputs = (np.empty(self._obs_size, dtype=np.float32), np.empty(13), np.empty(4))
            kernel = self._core.step_entry(self._core.kernels.single_step, action, *self._kernel_state(), *outputs)
        return action, kernel

    def _add_realism_info(self, info: dict[str, Any]) -> None:
        """Add the keys of the realism options that report one (copies: a kept info never changes)."""
        vehicle = self._vehicle[0]
        for key, columns in self._info_columns:
            info[key] = vehicle[columns].copy()

    def _kernel_state(self) -> tuple[Any, ...]:
        """The kernels' arguments between the action and the outputs (state, rows, constants, generator)."""
        return self._x, self._vehicle, self._constants, self._work, self._next_double, self._rng_states

    def _bind_rng(self) -> None:
        """Point the kernel at the generator's C interface (the realism draws come from ``np_random``); the
        generator of the last reset stays bound (a new seed makes a new one)."""
        self._core.bind(0, self.np_random)
        self._next_double = self._core.next_double

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for name in _CORE_BOUND:  # the core's, bound again from it on unpickling
            del state[name]
        state["_reset_kernel"] = None  # machine code: resolved again when used
        state["_window"] = None  # a window is this process's: a copy opens its own
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind_core()  # the generator is bound again on the next reset or step
        if self.render_mode == "human":
            from quadcopter_env.viz.render import HumanWindow

            self._window = HumanWindow(self.settings.control_hz)

    def render(self) -> np.ndarray | None:
        """With ``render_mode="rgb_array"``: the current state drawn without a display, ``(H, W, 3)`` uint8.
        With ``"human"`` the window shows every reset and step by itself; this returns None."""
        if self.render_mode != "rgb_array":
            return None
        return self._frame()

    def _frame(self) -> np.ndarray:
        from quadcopter_env.viz.render import render_frame

        return render_frame(self._x[0], self._work[W_OMEGA : W_OMEGA + 4], self.params, self.settings.task)

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
        super().close()


#: The attributes :meth:`QuadcopterEnv._bind_core` takes from the core.
_CORE_BOUND = (
    "_x", "_vehicle", "_constants", "_rng_states", "_step_kernels", "_info_columns", "_obs_size", "_next_double",
)  # fmt: skip
# Bound once (a module attribute lookup is a quarter of np.empty's time), float32 as a dtype object (30% faster
# to allocate with than np.float32; float64, the default, fastest without one): the step allocates three arrays.
_empty, _F32 = np.empty, np.dtype(np.float32)


def observation_space(realism: RealismSettings | None = None, task: Layout | None = None) -> gym.spaces.Box:
    """The observation space of one vehicle.

    Euler angles are bounded by their branch and rotation-matrix entries by 1 (without noise, which may
    push them beyond), the position error integral by its clip bound, the action history by the action
    space; the rest is unbounded.
    """
    realism = realism or RealismSettings()
    noisy = realism.observation_noise is not None
    layout = realism.observation_layout if task is None else realism.observation_layout_with(task)
    low = observation_low(layout, noisy, realism.position_error_integral)
    return gym.spaces.Box(low, -low, dtype=np.float32)
