# Tracking under the robust perturbations at up to 3 m/s, with a look-ahead: collective thrust + body rates
# (action="ctbr", the firmware's rate PID as the inner loop, as configs/ppo_track_cf2x_ctbr.yaml) on the
# randomised cf2x with the constant and gust force and torque and the observation noise of the robust suite.
# Half the vehicles fly the figure eight at 3.0 m/s peak (period 4.68 s), half random waypoint loops at
# 1.5 m/s (mixed_starts); the observation adds 10 reference positions 0.05 s apart (reference_lookahead, 0.5 s
# ahead), without which the policy does not fly the slower references (see the README). Training terminates
# at 0.9 rad of tilt (the suites at 1.0), which keeps the fast figure eight's tilts clear of the suites' bound.
# ctbr because the firmware's rate loop holds body rates through the inertia's spread, and it is what cflib sends.
# Its own env (periodic evaluations, the final table) is the training's: the fast figure eight at 0.9 rad.
# Measured on the shared 2-core AMD EPYC (one training at a time, one torch thread), seeds N = 0, 1, 2:
#   python -m agents.train --config configs/ppo_track_cf2x_robust.yaml --seed N
# 7,864,320 env steps in 139.1, 117.8, 130.1 s of training (metrics.json: training.train_seconds).
#   python -m agents.evaluate runs/<s0> runs/<s1> runs/<s2> geometric lqr_lag --suite track track_robust track_fast track_waypoints
# (100 held-out episodes each; RMS over the last 5 s, mean over the episodes):
#   track            100, 100, 100/100, RMS 23.0, 21.4, 28.5 mm   geometric 100/100, 9.9 mm   lqr_lag 0/100
#   track_robust     100, 100, 100/100, RMS 28.7, 28.2, 34.3 mm   geometric 100/100, 39.1 mm  lqr_lag 0/100
#   track_fast        98, 100,  98/100, RMS 48.5, 41.9, 57.8 mm   geometric 0/100 (all leave the flight volume)
#   track_waypoints  100,  99,  99/100, RMS 66.2, 62.3, 58.1 mm   geometric 0/100, 411 mm     lqr_lag 0/100
env_id: Quadcopter-v0
env:
  model: cf2x
  observation: rotation_matrix
  action_history: 8
  position_error_integral: 0.5
  task: track
  reference: figure8
  period_s: 4.683209             # 2 pi sqrt(5) / 3: the track_fast suite's 3.0 m/s peak
  reference_lookahead: 10         # 10 reference positions ahead, relative to the vehicle (frame N)
  reference_lookahead_spacing_s: 0.05
  randomize: cf2x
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
