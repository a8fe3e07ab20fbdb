"""``python -m agents.sweep``: hyperparameter sweeps and multi-seed studies of ``agents.train`` on Ray Tune.

==========  =========================================================================================
module      what it holds
==========  =========================================================================================
``cli``     the command
``plan``    the plan of a sweep or study (``plan.json``), checked before Ray starts
``trial``   one trial: its runs and the objective they are scored by
``tune``    the search space, algorithm, scheduler and trainable on Ray Tune
``tables``  the tables of a sweep's trials and a study's seeds
==========  =========================================================================================

The names of ``agents.sweep`` before it was a package are found here on first use.
"""

from agents._moved import lazy_names

#: Each public name -> the module it lives in.
_HOMES = {
    "DEFAULT_SWEEP": "agents.sweep.plan",
    "LOCAL_OBJECT_STORE_BYTES": "agents.sweep.tune",
    "Plan": "agents.sweep.plan",
    "SweepConfigError": "agents.sweep.plan",
    "UNMET_S": "agents.sweep.trial",
    "distribution": "agents.sweep.tables",
    "failure_penalty": "agents.sweep.trial",
    "main": "agents.sweep.cli",
    "median_objective": "agents.sweep.trial",
    "objective": "agents.sweep.trial",
    "objective_note": "agents.sweep.trial",
    "parse_seeds": "agents.sweep.plan",
    "plan_study": "agents.sweep.plan",
    "plan_sweep": "agents.sweep.plan",
    "report_study": "agents.sweep.tables",
    "report_sweep": "agents.sweep.tables",
    "require_ray": "agents.sweep.tune",
    "run_tune": "agents.sweep.tune",
    "start_ray": "agents.sweep.tune",
}
__all__ = sorted(_HOMES)
__getattr__ = lazy_names(__name__, _HOMES)
