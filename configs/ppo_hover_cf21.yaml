# The fast cf2x recipe (configs/ppo_hover_cf2x_fast.yaml) on the Crazyflie 2.1 identified from real flights:
# model="cf21" (configs/cf21.yaml, docs/model.md 11.1.1) and randomize="cf21" (3 sigma of the identification on each
# side: k_force, k_torque, motor time constants 0.017-0.21 s up and 0.023-0.54 s down, thrust-to-weight 2.03-2.21),
# a budget of 3,145,728 env steps trained whole; nothing else changed. The cf2x recipes fly the nominal cf21 but not
# its spread (README, "The hover recipes on the identified Crazyflie 2.1").
# Measured on the shared 2-core AMD EPYC (one torch thread, each beside another training), seeds N = 0, 1, 2:
#   python -m agents.train --config configs/ppo_hover_cf21.yaml --seed N
# criterion first met after 950,272, 1,376,256, 1,966,080 env steps and 45.4, 79.3, 123.3 s of training; the whole
# budget took 171.6, 152.4, 172.6 s; its final table 98, 99, 98/100 (fresh seeds, the run's randomised env).
# Then, 100 held-out episodes each (nominal from seed 1,000,000, the robust suite's from 3,000,000):
#   python -m agents.evaluate runs/<run> --set model=cf21 -o runs/<run>/cf21.json
# nominal cf21 100, 100, 100/100 (steady error 11.8, 12.4, 12.8 mm mean)
#   python -m agents.evaluate runs/<run> --suite robust --set model=cf21 --set randomize=cf21 --set disturbance=null --set observation_noise=null -o runs/<run>/cf21.json
# randomize=cf21 alone 100, 99, 100/100 (11.0, 12.1, 12.9 mm mean, no crash)
#   python -m agents.evaluate runs/<run> --suite robust --set model=cf21 --set randomize=cf21 -o runs/<run>/cf21.json
# robust with cf21 (its spread, the l2f force, torque and noise) 96, 97, 97/100 (14.2, 13.1, 14.7 mm mean, no crash)
#   python -m agents.export runs/<run> --format c     (or --format onnx --output DIR; seed 0: 1.8e-7 from SB3's predict)
env_id: Quadcopter-v0
env:
  model: cf21                    # the Crazyflie 2.1 identified from real flights (configs/cf21.yaml)
  observation: rotation_matrix   # 18 values; no gimbal lock
  action_history: 8              # last 8 actions: the lagging motor speeds it cannot see, and its integrator
  position_error_integral: 0.5   # sum of the observed position error x dt (m s, each axis clipped to 0.5)
  randomize: cf21                # the identification's spread: k_force, k_torque, motor lag, thrust-to-weight
  disturbance: l2f               # a constant force (5 % of the weight) and torque per episode
  observation_noise: l2f
  reward_weights: {alive: 5.5, position: 5.0}
seed: 0
n_envs: 256
n_timesteps: 3145728            # the whole budget, trained whole: the criterion is first met within its first 2M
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
