"""Experiments over runs: sweeps, result tables, statistics, figures and reports.

The names below are imported lazily, so that ``hissd.experiments.sweep`` (what a Ray
worker imports to launch a run) does not pull in JAX and SMAX.
"""

import importlib

_EXPORTS = {
    "aggregate": "hissd.experiments.report",
    "build_report": "hissd.experiments.report",
    "load_runs": "hissd.runs",
    "per_task_table": "hissd.experiments.report",
    "write_report": "hissd.experiments.report",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
