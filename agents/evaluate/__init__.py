"""``python -m agents.evaluate``: evaluate trained runs and baselines on the tasks' suites and criteria.

=============  ======================================================================================
module         what it holds
=============  ======================================================================================
``cli``        the command (its docstring says what it does: suites, criteria, where results go)
``suites``     the suites as the command flies them: their env keywords per controller, their names
``rollouts``   fly a controller through a suite's episodes and judge them
``report``     the tables, the ``metrics.json`` sections and the plot
=============  ======================================================================================

The names of ``agents.evaluate`` before it was a package are found here on first use.
"""

from agents._moved import lazy_names

#: Each public name -> the module it lives in.
_HOMES = {
    "CONTROLLER_KEYWORDS": "agents.evaluate.suites",
    "controller_keywords": "agents.evaluate.suites",
    "Criterion": "quadcopter_env.tasks.criteria",
    "EVAL_SEED": "quadcopter_env.tasks.criteria",
    "Evaluation": "quadcopter_env.tasks.criteria",
    "HoverCriterion": "agents.evaluate.suites",
    "MAX_SUITE_EPISODES": "quadcopter_env.tasks.criteria",
    "PERTURBATION_KEYWORDS": "agents.evaluate.suites",
    "REFERENCE_NAMES": "agents.evaluate.suites",
    "ROBUST_SEED": "agents.evaluate.suites",
    "Rollout": "quadcopter_env.tasks.criteria",
    "SUITES": "agents.evaluate.suites",
    "SUITE_NAMES": "agents.evaluate.suites",
    "Suite": "quadcopter_env.tasks.criteria",
    "SuiteMismatchError": "agents.evaluate.suites",
    "THROWN_SEED": "agents.evaluate.suites",
    "TRACK_ROBUST_SEED": "agents.evaluate.suites",
    "TRACK_SEED": "agents.evaluate.suites",
    "TRUST_NOTICE": "agents.policies",
    "TrackingCriterion": "agents.evaluate.suites",
    "TrackingEvaluation": "agents.evaluate.suites",
    "VALIDATION_SEED": "quadcopter_env.tasks.criteria",
    "all_suites": "agents.evaluate.suites",
    "check_episodes": "agents.evaluate.cli",
    "criteria": "agents.evaluate.suites",
    "criterion_for": "agents.evaluate.suites",
    "default_suites": "agents.evaluate.suites",
    "describe_suite": "agents.evaluate.suites",
    "evaluate_controller": "agents.evaluate.rollouts",
    "format_columns": "quadcopter_env.tasks.criteria",
    "format_suite_summary": "agents.evaluate.report",
    "format_table": "agents.evaluate.report",
    "judge": "agents.evaluate.rollouts",
    "main": "agents.evaluate.cli",
    "metrics_document": "agents.evaluate.report",
    "parse_suites": "agents.evaluate.cli",
    "plot_rollouts": "agents.evaluate.report",
    "rollout": "agents.evaluate.rollouts",
    "suite_env_kwargs": "agents.evaluate.suites",
    "suite_label": "agents.evaluate.suites",
    "suite_overrides": "agents.evaluate.suites",
    "task_default_suites": "agents.evaluate.suites",
    "task_training_hint": "agents.evaluate.suites",
    "write_metrics": "agents.evaluate.report",
    "write_suite_metrics": "agents.evaluate.report",
}
__all__ = [
    "CONTROLLER_KEYWORDS",
    "EVAL_SEED",
    "MAX_SUITE_EPISODES",
    "PERTURBATION_KEYWORDS",
    "SUITES",
    "SUITE_NAMES",
    "TRUST_NOTICE",
    "VALIDATION_SEED",
    "Criterion",
    "Evaluation",
    "Rollout",
    "Suite",
    "SuiteMismatchError",
    "all_suites",
    "check_episodes",
    "controller_keywords",
    "criteria",
    "criterion_for",
    "default_suites",
    "describe_suite",
    "evaluate_controller",
    "format_columns",
    "format_suite_summary",
    "format_table",
    "judge",
    "main",
    "metrics_document",
    "parse_suites",
    "plot_rollouts",
    "rollout",
    "suite_env_kwargs",
    "suite_label",
    "suite_overrides",
    "task_default_suites",
    "task_training_hint",
    "write_metrics",
    "write_suite_metrics",
]
__getattr__ = lazy_names(__name__, _HOMES)
