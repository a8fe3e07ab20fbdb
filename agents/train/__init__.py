"""``python -m agents.train``: train a PPO policy for ``Quadcopter-v0`` with Stable-Baselines3, then evaluate it.

=================  ==================================================================================
module             what it holds
=================  ==================================================================================
``run``            the command and :func:`train` (a run from a config, to its final evaluation)
``setup``          what PPO trains on and with: seeds, the VecEnv, the model, the live controller
``callbacks``      periodic evaluation, checkpoints and the clock; the progress bar
``run_folder``     the run folder: its summary, files and checks
``mixed_starts``   training vehicles from two start distributions
``reuse``          one training for every reader of the same run (a notebook and a test)
=================  ==================================================================================

The names of ``agents.train`` before it was a package are found here on first use (loading no library before).
"""

from agents._moved import lazy_names

#: Each public name -> the module it lives in.
_HOMES = {
    "BASELINES": "agents.train.run",
    "DEFAULT_EVAL_FREQ": "agents.train.callbacks",
    "EvaluationCallback": "agents.train.callbacks",
    "PPO_KEYS": "agents.train.setup",
    "RolloutProgressBar": "agents.train.callbacks",
    "RunFolder": "agents.train.run_folder",
    "SignalGuard": "agents.train.run",
    "TrainingMonitor": "agents.train.callbacks",
    "TrainingSummary": "agents.train.run_folder",
    "build_model": "agents.train.setup",
    "build_parser": "agents.train.run",
    "check_config": "agents.train.setup",
    "check_options": "agents.train.run",
    "check_resume": "agents.train.run_folder",
    "check_run_files": "agents.train.run_folder",
    "check_seed": "agents.train.setup",
    "final_baselines": "agents.train.run",
    "final_evaluation": "agents.train.run",
    "learning_rate_schedule": "agents.train.setup",
    "live_controller": "agents.train.setup",
    "main": "agents.train.run",
    "train_once": "agents.train.reuse",
    "training_inputs_digest": "agents.train.reuse",
    "make_training_env": "agents.train.setup",
    "plan_run_dir": "agents.train.run_folder",
    "print_schedule_change": "agents.train.run",
    "steps_to_train": "agents.train.run",
    "stop_successes": "agents.train.setup",
    "train": "agents.train.run",
    "training_line": "agents.train.run",
    "with_imports": "agents.train.run",
}
__all__ = sorted(_HOMES)
__getattr__ = lazy_names(__name__, _HOMES)
