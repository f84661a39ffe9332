"""Experiments over runs: sweeps, result tables, statistics, figures and reports."""

from hissd.experiments.report import (
    aggregate,
    build_report,
    load_runs,
    per_task_table,
    write_report,
)

__all__ = ["aggregate", "build_report", "load_runs", "per_task_table", "write_report"]
