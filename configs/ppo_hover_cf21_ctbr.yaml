# The ctbr recipe (configs/ppo_hover_cf2x_ctbr.yaml) on the Crazyflie 2.1 identified from real flights: model="cf21"
# and randomize="cf21" (as configs/ppo_hover_cf21.yaml), the thrown recipe's position error integral radius (0.25 m)
# and a budget of 2,097,152 env steps trained whole. It flies thrust and body rates through the firmware's rate PID,
# the command a Crazyflie takes from cflib (docs/export.md). Without the radius, seed 0 flew 78, 75, 68/100 in the
# three suites below (README). It flies nominal cf21 and its spread; it misses robust with cf21 (force, torque, noise).
# Measured on the shared 2-core AMD EPYC (one torch thread, one training at a time), seeds N = 0, 1, 2:
#   python -m agents.train --config configs/ppo_hover_cf21_ctbr.yaml --seed N
# criterion first met after 1,245,184, not, 1,638,400 env steps (17.0, -, 28.5 s of training); the whole budget took
# 28.8, 40.6, 38.9 s; its final table 96, 87, 96/100 (fresh seeds, the run's randomised env).
# Then, 100 held-out episodes each (nominal from seed 1,000,000, the robust suite's from 3,000,000):
#   python -m agents.evaluate runs/<run> --set model=cf21 -o runs/<run>/cf21.json
# nominal cf21 100, 100, 100/100 (steady error 13.3, 16.6, 12.7 mm mean)
#   python -m agents.evaluate runs/<run> --suite robust --set model=cf21 --set randomize=cf21 --set disturbance=null --set observation_noise=null -o runs/<run>/cf21.json
# randomize=cf21 alone 100, 100, 100/100 (13.4, 16.5, 13.9 mm mean, no crash)
#   python -m agents.evaluate runs/<run> --suite robust --set model=cf21 --set randomize=cf21 -o runs/<run>/cf21.json
# robust with cf21 (its spread, the l2f force, torque and noise) 94, 77, 94/100 (21.5, 37.6, 24.2 mm mean; 1, 0, 1 % crash)
#   python -m agents.export runs/<run> --format c     (or --format onnx --output DIR; seed 0: 1.5e-7 from SB3's predict)
env_id: Quadcopter-v0
env:
  model: cf21                    # the Crazyflie 2.1 identified from real flights (configs/cf21.yaml)
  observation: rotation_matrix   # 18 values; no gimbal lock
  action_history: 8              # last 8 actions: the lagging motor commands it cannot see, and its integrator
  position_error_integral: 0.5   # sum of the observed position error x dt (m s, each axis clipped to 0.5)
  position_error_integral_radius_m: 0.25   # ... added only within 0.25 m of the target, as the thrown recipe
  randomize: cf21                # the identification's spread: k_force, k_torque, motor lag, thrust-to-weight
  disturbance: l2f               # a constant force (5 % of the weight) and torque per episode
  observation_noise: l2f
  reward_weights: {alive: 5.5, position: 5.0}
  action: ctbr                   # thrust + body rates through the firmware's rate PID (500 Hz), mixer and motor lag
seed: 0
n_envs: 256
n_timesteps: 2097152            # the whole budget, trained whole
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
learning_rate: 1.5e-3           # half the motor-speed recipe's
learning_rate_schedule: quadratic   # spans n_timesteps: a change of the budget changes the schedule
gamma: 0.99
gae_lambda: 0.98
clip_range: 0.2
ent_coef: 0.005
vf_coef: 0.5
max_grad_norm: 0.5
eval_freq: 32768                 # every 2 rollouts, so that the first pass is caught within 32,768 env steps
eval_episodes: 100
stop_successes: 100
