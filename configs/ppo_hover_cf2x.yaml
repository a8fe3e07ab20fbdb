# PPO for the Crazyflie 2.x (cf2x preset: X airframe, identified asymmetric motor lag), trained
# under the robust suite's perturbations (agents.evaluate --suite robust) with its own training seeds.
# Measured (agents.evaluate <run> --suite all, 100 episodes each; 6M env steps, 186-230 s of training at load 0.4-2.4):
# seeds 0, 1, 2 hover nominal cf2x 100, 99, 100/100 and robust 98, 95, 99/100 (steady error 21-26 mm mean),
# thrown 21, 9, 17/100: it passes nominal cf2x and robust. The position error integral gives it integral action on
# position (without it robust was 34-43/100: steady offsets). README "Robustness suites".
env_id: Quadcopter-v0
env:
  model: cf2x
  observation: rotation_matrix   # 18 values; no gimbal lock, so the same policy can fly the thrown suite
  action_history: 16             # last 16 actions: the lagging motor speeds it cannot see, and its integrator
  position_error_integral: 0.5   # sum of the observed position error x dt (m s, each axis clipped to 0.5)
  randomize:                     # a new vehicle every episode: the cf2x profile's ranges, with the
    mass: [0.027, 0.031]         # thrust-to-weight widened to 2.5 so that the nominal vehicle (2.25) is inside
    # (k_force: the profile's range rounded to 5 digits)
    k_force: [2.6311e-8, 3.1322e-8]
    motor_tau_up_s: [0.05, 0.09]
    motor_tau_down_s: [0.07, 0.3]
    thrust_to_weight: [1.5, 2.5]
  disturbance: l2f               # a constant force (5 % of the weight) and torque per episode
  observation_noise: l2f
  reward_weights: {alive: 5.5, position: 5.0}  # precision pays 5x; the alive bonus stays above every penalty
seed: 0
n_envs: 128
n_timesteps: 6000000
policy: HoverPolicy
policy_kwargs:
  net_arch: {pi: [64, 64], vf: [64, 64]}
  activation_fn: tanh
  log_std_init: -2.0
  shared_log_std: true
  residual_history: 16           # action = mean of the 16 past actions + the network's output: integral-like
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
eval_freq: 262144
eval_episodes: 100
stop_successes: 100
