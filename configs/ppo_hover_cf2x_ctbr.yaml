# The fast cf2x recipe (configs/ppo_hover_cf2x_fast.yaml) flying collective thrust + body rates (action="ctbr"):
# the firmware's rate PID closes the inner loop, as on a Crazyflie sent cflib setpoints (docs/export.md). Half its
# learning rate, clip range 0.2 and a budget of 1,048,576 env steps, trained whole (no --stop-at-criterion).
# Measured on the 2-core AMD EPYC (one torch thread, one training at a time), seeds N = 0, 1, 2, one after another:
#   python -m agents.train --config configs/ppo_hover_cf2x_ctbr.yaml --seed N
# criterion first met after 491,520, 589,824, 425,984 env steps and 20.9, 32.5, 16.7 s of training (median 20.9 s);
# the whole budget took 49.8, 52.0, 45.9 s; its final table 99, 98, 99/100 (fresh seeds, the run's randomised env).
#   python -m agents.evaluate runs/<s0> runs/<s1> runs/<s2> --suite all     (100 held-out episodes each)
# nominal cf2x 100, 99, 100/100 and robust 100, 97, 100/100 (steady error 14-21 mm mean), thrown 28, 26, 29/100.
env_id: Quadcopter-v0
env:
  model: cf2x
  observation: rotation_matrix   # 18 values; no gimbal lock
  action_history: 8              # last 8 actions: the lagging motor commands it cannot see, and its integrator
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
  action: ctbr                   # thrust + body rates through the firmware's rate PID (500 Hz), mixer and motor lag
seed: 0
n_envs: 256
n_timesteps: 1048576            # the whole budget: the criterion is first met at about half of it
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
