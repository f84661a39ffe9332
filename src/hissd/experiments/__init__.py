"""Experiments over finished runs: result tables and reports."""

from hissd.experiments.report import aggregate, build_report, load_runs, per_task_table

__all__ = ["aggregate", "build_report", "load_runs", "per_task_table"]
