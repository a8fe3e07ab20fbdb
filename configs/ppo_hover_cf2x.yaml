# PPO that hovers the Crazyflie 2.x (cf2x preset: X airframe, identified asymmetric motor lag) robustly: trained
# under the robust suite's perturbations (agents.evaluate --suite robust) with its own training seeds.
# Status: seed 0 at the full budget hovers 37/100 on the robust suite and 0/100 on nominal cf2x (a steady
# offset of about 6 cm; the criterion asks a mean under 5 cm): it does not pass yet. README "Robustness suites".
env_id: Quadcopter-v0
env:
  model: cf2x
  observation: rotation_matrix   # 18 values; no gimbal lock, so the same policy can fly the thrown suite
  action_history: 16             # last 16 actions: the policy infers the lagging motor speeds it cannot see
  randomize: cf2x                # a new vehicle every episode: mass, k_force, motor taus, thrust-to-weight
  disturbance: l2f               # a constant force (5 % of the weight) and torque per episode
  observation_noise: l2f
seed: 0
n_envs: 128
n_timesteps: 4000000
policy: HoverPolicy
policy_kwargs:
  net_arch: {pi: [64, 64], vf: [64, 64]}
  activation_fn: tanh
  log_std_init: -1.5
  initial_action: hover
  shared_log_std: true
normalize: {norm_obs: false, norm_reward: true}
n_steps: 128
batch_size: 4096
n_epochs: 10
learning_rate: 3.0e-3
learning_rate_schedule: quadratic
gamma: 0.99
gae_lambda: 0.98
clip_range: 0.3
ent_coef: 0.005
vf_coef: 0.5
max_grad_norm: 0.5
eval_freq: 65536
eval_episodes: 100
stop_successes: 100
