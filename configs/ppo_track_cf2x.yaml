# Tracking the default figure eight (task="track", reference="figure8": 1 m, 10 s period, peak 1.40 m/s) on the
# nominal cf2x with motor speeds, run with --stop-at-criterion: the fast hover recipe's PPO (256 envs x 64 steps,
# 3 epochs of minibatches of 2048, an action history of 8 and a residual on its mean), its reward weights on the
# tracking terms, and an evaluation on the tracking criterion every 4 rollouts. The observation's task block
# carries the velocity error and the reference's acceleration, the feed-forward the policy learns to use.
# Measured on the shared 2-core AMD EPYC (load average 3-4, one torch thread), seeds N = 0, 1, 2:
#   python -m agents.train --config configs/ppo_track_cf2x.yaml --seed N --stop-at-criterion
# tracking criterion first met after 917,504, 917,504, 1,310,720 env steps and 116.2, 90.2, 127.2 s of training;
# stopped at 100/100 after 917,504, 1,245,184, 1,310,720 env steps and 116.2, 120.3, 127.2 s.
#   python -m agents.evaluate runs/<run> --suite track track_robust     (100 held-out episodes each)
# track 100, 100, 99/100 (RMS 64-76 mm mean, 96-107 mm max); track_robust 1, 0, 0/100: it trains on the nominal
# vehicle only.
env_id: Quadcopter-v0
env:
  model: cf2x
  observation: rotation_matrix   # 18 values; no gimbal lock
  action_history: 8              # last 8 actions: the lagging motor speeds it cannot see, and its integrator
  position_error_integral: 0.5   # sum of the observed position error x dt (m s, each axis clipped to 0.5)
  task: track                    # the default figure eight: 1 m, 10 s period, peak 1.40 m/s
  reference: figure8
  reward_weights: {alive: 5.5, position_error: 5.0}
seed: 0
n_envs: 256
n_timesteps: 4000000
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
eval_freq: 65536                 # every 4 rollouts (a tracking evaluation flies 100 episodes of 10 s)
eval_episodes: 100
stop_successes: 100
