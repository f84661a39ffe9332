"""Experiments over runs: sweeps (:mod:`~hissd.experiments.sweep`, its grid and lanes),
result tables and reports (:mod:`~hissd.experiments.report`), statistics, figures."""

from hissd.experiments.report import aggregate, build_report, per_task_table, write_report
from hissd.runs import load_runs

__all__ = ["aggregate", "build_report", "load_runs", "per_task_table", "write_report"]
