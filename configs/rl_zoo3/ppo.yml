# rl-zoo3 hyperparameters for Quadcopter-v0 (keyed by env id, as rl-zoo3's -conf expects):
#   python -m rl_zoo3.train --algo ppo --env Quadcopter-v0 --gym-packages quadcopter_env -conf configs/rl_zoo3/ppo.yml
# SB3's MlpPolicy; observation and reward normalisation; short rollouts of 16 envs.
Quadcopter-v0:
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  normalize: true
  n_steps: 256
  batch_size: 1024
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
