# The landing task (task: land, quadcopter_env/tasks/land.py) on the nominal cf2x, with the fast hover recipe's
# PPO (configs/ppo_hover_cf2x_fast.yaml) and the task's own reward weights (its landing bonus), run with
# --stop-at-criterion. Measured on the shared 2-core AMD EPYC (one torch thread), seeds N = 0, 1, 2:
#   python -m agents.train --config configs/ppo_land_cf2x.yaml --seed N --stop-at-criterion
# landing criterion first met after 983,040, 622,592, 1,146,880 env steps and 14.0, 9.3, 15.2 s of training;
# stopped at 100/100 after 983,040, 720,896, 1,179,648 env steps; its final table 100, 100, 99/100 (lqr_lag 100).
#   python -m agents.evaluate runs/<run> lqr_lag     (the land suite, 100 held-out episodes from seed 7,000,000)
# 100, 100, 100/100 landed (mean landing time 4.13, 4.74, 4.14 s); lqr_lag 100/100 (4.18 s).
#   python -m agents.export runs/<run> --format c    (matches SB3's predict to 1.2e-7, 8.9e-8, 1.2e-7)
# The task's weights matter (seed 0, same command): --set 'env.reward_weights={crash: 10}' (hover's crash) and
# --set 'env.reward_weights={position: 1.0}' (hover's position) never meet the criterion in 2,015,232 env steps
# (best periodic evaluation 71/100 and 85/100 landed; their final tables 31/100 and 0/100).
env_id: Quadcopter-v0
env:
  model: cf2x
  task: land
  observation: rotation_matrix   # 18 values; no gimbal lock
  action_history: 8              # last 8 actions: the lagging motor speeds it cannot see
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
eval_freq: 32768                 # every 2 rollouts
eval_episodes: 100
stop_successes: 100
