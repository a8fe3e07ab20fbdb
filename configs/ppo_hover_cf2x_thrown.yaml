# The ctbr recipe (configs/ppo_hover_cf2x_ctbr.yaml) taught to recover from a throw: three quarters of its training
# vehicles start as the thrown suite does (mixed_starts: tilt up to 90 deg, any yaw, 4 rad/s, 1 m/s), its policy
# reads the observation turned to the vehicle's own heading (policy_kwargs.heading_frame), and its position error
# integral adds the error only within 0.25 m of the target (env.position_error_integral_radius_m), so that a
# recovery does not wind it up; a budget of 7,340,032 env steps, trained whole. Its own env (evaluations, nominal
# suite) keeps the hover starts.
# Measured on the shared 2-core AMD EPYC (one torch thread; seeds 0 and 2 at once, then seed 1 beside their
# evaluations), N = 0, 1, 2:
#   python -m agents.train --config configs/ppo_hover_cf2x_thrown.yaml --seed N
# the whole budget took 81.6, 114.0, 81.6 s of training; its final table 99, 99, 99/100 (fresh seeds, the run's
# randomised env, hover starts).
#   python -m agents.evaluate runs/<run> lqr_lag --suite all     (100 held-out episodes each)
# nominal cf2x 100, 100, 100/100; robust 100, 100, 100/100; thrown 99, 98, 98/100 (lqr_lag: 100, 99, 15/100).
env_id: Quadcopter-v0
env:
  model: cf2x
  observation: rotation_matrix   # 18 values; no gimbal lock
  action_history: 8              # last 8 actions: the lagging motor commands it cannot see, and its integrator
  position_error_integral: 0.5   # sum of the observed position error x dt (m s, each axis clipped to 0.5)
  position_error_integral_radius_m: 0.25   # ... added only within 0.25 m of the target: a throw does not wind it up
  randomize:                     # the cf2x recipe's ranges: a new vehicle every episode
    mass: [0.027, 0.031]
    k_force: [2.6311e-8, 3.1322e-8]
    motor_tau_up_s: [0.05, 0.09]
    motor_tau_down_s: [0.07, 0.3]
    thrust_to_weight: [1.5, 2.5]
  disturbance: l2f               # a constant force (5 % of the weight) and torque per episode
  observation_noise: l2f
  reward_weights: {alive: 5.5, position: 5.0}
  action: ctbr                   # thrust + body rates through the firmware's rate PID (500 Hz), mixer and motor lag
seed: 0
n_envs: 256
n_timesteps: 7340032            # the whole budget (28 evaluations of 262,144 env steps)
policy: HoverPolicy
policy_kwargs:
  net_arch: {pi: [64, 64], vf: [64, 64]}
  activation_fn: tanh
  log_std_init: -2.0
  shared_log_std: true
  residual_history: 8            # action = mean of the 8 past actions + the network's output
  heading_frame: true            # reads the observation turned to its own heading: one problem at every yaw
normalize: {norm_obs: false, norm_reward: true}
n_steps: 64
batch_size: 2048
n_epochs: 3
learning_rate: 1.5e-3           # half the motor-speed recipe's
learning_rate_schedule: quadratic   # spans n_timesteps: a change of the budget changes the schedule
gamma: 0.99
gae_lambda: 0.98
clip_range: 0.2
ent_coef: 0.005
vf_coef: 0.5
max_grad_norm: 0.5
eval_freq: 262144               # every 16 rollouts: the periodic evaluation is of the hover starts only
eval_episodes: 100
stop_successes: 100
mixed_starts:                    # three quarters of the 256 training vehicles start as the thrown suite does
  share: 0.75
  env:
    max_tilt_rad: 3.141592653589793          # no tilt termination
    target_N: [0.0, 0.0, 1.5]
    start_euler_rad: [1.5707963267948966, 1.5707963267948966, 3.141592653589793]   # roll, pitch +-90 deg, any yaw
    start_velocity_m_s: 1.0
    start_body_rate_rad_s: 4.0
