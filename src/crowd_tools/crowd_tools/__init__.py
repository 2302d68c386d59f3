"""The tooling above the graph: it starts runs, evaluates their bags, runs the paper's experiments,
and makes the model's training set and calibration.

The modules are imported one by one (`from crowd_tools import calibrate`); importing the package
loads none of them.
"""

__all__ = [
    "calibrate", "dataset", "errors", "evaluate", "experiment_plan", "experiment_report", "experiment_runs",
    "experiment_tables", "experiments", "main_job", "metrics", "orchestrate", "orchestrate_config",
    "orchestrate_processes", "plots", "provenance", "run_data", "run_record", "run_summary", "sweep"
]
