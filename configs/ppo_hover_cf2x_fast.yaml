# The cf2x recipe (configs/ppo_hover_cf2x.yaml) with less compute per env step, run with --stop-at-criterion:
# 256 envs x 64 steps per rollout, 3 epochs of minibatches of 2048 (4 sample passes per env step, the recipe 11),
# an action history of 8 (observation 53 values, the recipe 85), an evaluation every 2 rollouts.
# Measured on the shared 2-core AMD EPYC (load average 2.7-3.7, one torch thread), seeds N = 0, 1, 2:
#   python -m agents.train --config configs/ppo_hover_cf2x_fast.yaml --seed N --stop-at-criterion
# criterion first met after 884,736, 753,664, 720,896 env steps and 73.5, 48.7, 59.8 s of training (median
# 59.8 s); stopped at 100/100 after 1,114,112, 1,179,648, 1,376,256 env steps and 93.0, 75.9, 100.8 s.
#   python -m agents.evaluate runs/<run> --suite all     (the stopped policies, 100 held-out episodes each)
# nominal cf2x 98, 100, 100/100 and robust 97, 100, 98/100 (steady error 11-19 mm mean), thrown 18, 27, 22/100.
env_id: Quadcopter-v0
env:
  model: cf2x
  observation: rotation_matrix   # 18 values; no gimbal lock
  action_history: 8              # last 8 actions: the lagging motor speeds it cannot see, and its integrator
  position_error_integral: 0.5   # sum of the observed position error x dt (m s, each axis clipped to 0.5)
  randomize:                     # the cf2x recipe's ranges: a new vehicle every episode
    mass: [0.027, 0.031]
    k_force: [2.6311e-8, 3.1322e-8]
    motor_tau_up_s: [0.05, 0.09]
    motor_tau_down_s: [0.07, 0.3]
    thrust_to_weight: [1.5, 2.5]
  disturbance: l2f               # a constant force (5 % of the weight) and torque per episode
  observation_noise: l2f
  reward_weights: {alive: 5.5, position: 5.0}
seed: 0
n_envs: 256
n_timesteps: 2000000
policy: HoverPolicy
policy_kwargs:
  net_arch: {pi: [64, 64], vf: [64, 64]}
  activation_fn: tanh
  log_std_init: -2.0
  shared_log_std: true
  residual_history: 8            # action = mean of the 8 past actions + the network's output
normalize: {norm_obs: false, norm_reward: true}
n_steps: 64
batch_size: 2048
n_epochs: 3
learning_rate: 3.0e-3
learning_rate_schedule: quadratic   # spans n_timesteps: a change of the budget changes the schedule
gamma: 0.99
gae_lambda: 0.98
clip_range: 0.3
ent_coef: 0.005
vf_coef: 0.5
max_grad_norm: 0.5
eval_freq: 32768                 # every 2 rollouts, so that the first pass is caught within 32,768 env steps
eval_episodes: 100
stop_successes: 100
