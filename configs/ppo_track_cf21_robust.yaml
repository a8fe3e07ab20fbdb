# configs/ppo_track_cf2x_robust.yaml on the identified Crazyflie 2.1 (model: cf21) and its spread (randomize:
# cf21), on the default figure eight (1 m, 10 s period, 1.40 m/s peak) instead of the fast one: the
# cf2x-trained policies leave the flight volume or tilt out in about half the episodes of the cf21 spread.
# Measured on the shared 2-core AMD EPYC, one torch thread, seeds N = 0, 1, 2 (seeds 1 and 2 beside other
# trainings and tests, hence their clocks):
#   python -m agents.train --config configs/ppo_track_cf21_robust.yaml --seed N
# 7,864,320 env steps in 137.5, 202.6, 271.8 s of training.
#   python -m agents.evaluate runs/<s0> runs/<s1> runs/<s2> geometric lqr_lag --suite track_robust --set model=cf21 --set randomize=cf21
# (100 held-out episodes of the track_robust suite with the cf21 and its spread; RMS over the last 5 s):
#   PPO 96, 96, 98/100 (4, 3, 0 % crash), RMS 65.6, 62.4, 65.9 mm
#   geometric 89/100 (7 % crash), RMS 26.9 mm; lqr_lag 0/100, RMS 582 mm
# The learned policy survives the cf21 spread where the geometric baseline tips over in 7 of 100, but the
# baseline tracks closer in the episodes it survives.
env_id: Quadcopter-v0
env:
  model: cf21
  observation: rotation_matrix
  action_history: 8
  position_error_integral: 0.5
  task: track
  reference: figure8
  period_s: 10.0                  # the track_robust suite's figure eight
  reference_lookahead: 10         # 10 reference positions ahead, relative to the vehicle (frame N)
  reference_lookahead_spacing_s: 0.05
  randomize: cf21
  disturbance: l2f
  observation_noise: l2f
  max_tilt_rad: 0.9                # training only: the suites terminate at 1.0 rad
  reward_weights: {alive: 5.5, position_error: 5.0}
  action: ctbr
mixed_starts:                      # half the 256 vehicles fly random waypoint loops
  share: 0.5
  env: {reference: waypoints, speed_m_s: 1.5}
seed: 0
n_envs: 256
n_timesteps: 7864320
policy: HoverPolicy
policy_kwargs:
  net_arch: {pi: [64, 64], vf: [64, 64]}
  activation_fn: tanh
  log_std_init: -2.0
  shared_log_std: true
  residual_history: 8
normalize: {norm_obs: false, norm_reward: true}
n_steps: 64
batch_size: 2048
n_epochs: 3
learning_rate: 1.5e-3
learning_rate_schedule: quadratic
gamma: 0.99
gae_lambda: 0.98
clip_range: 0.2
ent_coef: 0.005
vf_coef: 0.5
max_grad_norm: 0.5
eval_freq: 262144
eval_episodes: 100
stop_successes: 100
