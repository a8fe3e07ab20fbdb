# A Ray Tune sweep over the PPO hover recipe (python -m agents.sweep --config configs/sweep_ppo_hover.yaml).
# Every trial is one agents.train run of `config` with `set` and its sampled values; it ends when a periodic
# evaluation first meets the hover criterion (the objective: its training clock then), when the scheduler
# stops it, or at its budget. The keys are documented in agents/sweep/cli.py.
config: ppo_hover.yaml         # the training config every trial starts from (relative to this file)
set: []                        # KEY=VALUE overrides for every trial, as agents.train --set
search:                        # dotted config keys and their distributions
  learning_rate: {loguniform: [2.0e-3, 2.0e-2]}
  n_timesteps: {choice: [500000, 1000000, 2000000]}   # the budget sets how fast the learning rate anneals
  n_envs: {choice: [64, 128, 256]}
  n_steps: {choice: [64, 128, 256]}
  batch_size: {choice: [2048, 4096, 8192, 16384]}
  n_epochs: {int: [2, 10]}
  gae_lambda: {uniform: [0.9, 0.99]}
  clip_range: {uniform: [0.1, 0.4]}
  ent_coef: {loguniform: [1.0e-4, 1.0e-2]}
  policy_kwargs.log_std_init: {uniform: [-2.5, -1.0]}
search_algorithm: optuna       # Optuna's TPE through Tune; or random
num_samples: 80
max_concurrent_trials: 1       # trials at once (each takes one CPU); omit for one per CPU of the cluster
# Per seed: the recipe first meets the criterion after ~6 s of training here; a seed still short of it at 20 s is
# far from twice as fast. Rungs at 3, 6 and 12 s (the better half goes on), judged on the first seed.
scheduler: {type: asha, time_attr: train_seconds, max_t: 20, grace_period: 3, reduction_factor: 2}
seed: 0                        # the search algorithm's seed
seeds_per_trial: 3             # each trial trains seeds 0, 1, 2 and scores their median: no lucky seed wins
evaluate_base_first: true      # the first trial is the training config itself: the baseline to beat
