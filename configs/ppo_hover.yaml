# PPO hyperparameters that teach Quadcopter-v0 to hover, in this project's format for agents.train: SB3 PPO
# arguments plus n_envs, n_timesteps, policy, policy_kwargs, normalize and the keys below (not rl-zoo3's format,
# which is keyed by env id and knows only SB3's policies: see configs/rl_zoo3/). Any value can be overridden:
#   python -m agents.train --set n_envs=256 --set policy_kwargs.log_std_init=-2.0 --set env.episode_seconds=5.0
env_id: Quadcopter-v0
env: {}                    # keywords of gym.make("Quadcopter-v0"); {} = the env's defaults, reward weights included
seed: 0
n_envs: 128                # vehicles stepped at once by the native vector env
n_timesteps: 2000000       # the budget (about 35 s here): buys precision; --stop-at-criterion ends at the first pass
policy: HoverPolicy        # SB3's MlpPolicy with its mean action starting at hover and one std for all motors
policy_kwargs:
  net_arch: {pi: [32, 32], vf: [32, 32]}
  activation_fn: tanh
  log_std_init: -1.5       # exploration std 0.22 in action units (the hover action is 1/3)
  initial_action: hover    # the action that commands the hover speed on every motor
  shared_log_std: true
normalize: {norm_obs: false, norm_reward: true}   # observations are already O(1); returns are not
n_steps: 128               # 1.28 s of flight per rollout: long enough for GAE to credit position corrections
batch_size: 4096
n_epochs: 10
learning_rate: 5.0e-3
learning_rate_schedule: quadratic   # anneal to 0 at the end of the budget, so the final policy settles
gamma: 0.99
gae_lambda: 0.98
clip_range: 0.3
ent_coef: 0.005
vf_coef: 0.5
max_grad_norm: 0.5
eval_freq: 32768           # env steps between periodic evaluations (100 episodes each) and checkpoints
eval_episodes: 100
stop_successes: 100       # --stop-at-criterion stops when all 100 hover (the criterion asks 95): a margin for fresh seeds
