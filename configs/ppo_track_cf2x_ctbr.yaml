# Tracking the default figure eight (configs/ppo_track_cf2x.yaml) with collective thrust + body rates
# (action="ctbr"), run with --stop-at-criterion: the firmware's rate PID closes the inner loop, as on a Crazyflie
# sent cflib setpoints (docs/export.md). The motor-speed tracking recipe with half its learning rate and clip
# range 0.2, as the ctbr hover recipe.
# Measured on the shared 2-core AMD EPYC (load average 3, one torch thread), seeds N = 0, 1, 2:
#   python -m agents.train --config configs/ppo_track_cf2x_ctbr.yaml --seed N --stop-at-criterion
# tracking criterion first met, with 100/100, and stopped after 1,769,472, 1,572,864, 851,968 env steps and 168.4,
# 153.7, 80.1 s of training.
#   python -m agents.evaluate runs/<s0> runs/<s1> runs/<s2> --suite track track_robust     (100 held-out episodes)
# track 100, 100, 100/100 (RMS 55-77 mm mean, 69-96 mm max); track_robust 14, 17, 13/100 (no crash): it trains on
# the nominal vehicle only.
env_id: Quadcopter-v0
env:
  model: cf2x
  observation: rotation_matrix   # 18 values; no gimbal lock
  action_history: 8              # last 8 actions: the lagging motor commands it cannot see, and its integrator
  position_error_integral: 0.5   # sum of the observed position error x dt (m s, each axis clipped to 0.5)
  task: track                    # the default figure eight: 1 m, 10 s period, peak 1.40 m/s
  reference: figure8
  reward_weights: {alive: 5.5, position_error: 5.0}
  action: ctbr                   # thrust + body rates through the firmware's rate PID (500 Hz), mixer and motor lag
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
learning_rate: 1.5e-3           # half the motor-speed recipe's, as configs/ppo_hover_cf2x_ctbr.yaml
learning_rate_schedule: quadratic   # spans n_timesteps: a change of the budget changes the schedule
gamma: 0.99
gae_lambda: 0.98
clip_range: 0.2
ent_coef: 0.005
vf_coef: 0.5
max_grad_norm: 0.5
eval_freq: 65536                 # every 4 rollouts (a tracking evaluation flies 100 episodes of 10 s)
eval_episodes: 100
stop_successes: 100
