# Tracking under the robust perturbations (draft; its header is written from the measured runs).
env_id: Quadcopter-v0
env:
  model: cf2x
  observation: rotation_matrix
  action_history: 8
  position_error_integral: 0.5
  task: track
  reference: figure8
  period_s: 4.683209
  reference_lookahead: 10
  reference_lookahead_spacing_s: 0.05
  randomize: cf2x
  disturbance: l2f
  observation_noise: l2f
  reward_weights: {alive: 5.5, position_error: 5.0}
  action: ctbr
mixed_starts:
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
