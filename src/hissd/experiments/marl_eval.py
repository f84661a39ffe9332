"""Results in the layout of the field's evaluation tools (marl-eval, Gorsane et al. 2022).

``to_marl_eval(runs)`` returns::

    {environment: {task: {algorithm: {"run_<seed>": {
        "step_<i>": {"step_count": updates, "win_rate": [per episode], "return": [...]},
        ...,
        "absolute_metrics": {"win_rate": [...], "return": [...]},   # the final policy
    }}}}}

with ``environment = "smax_<task set>_<quality>"`` (a task set and data quality is one
offline benchmark), ``task`` the map, ``algorithm`` the method's registry name. Metric
lists hold one value per evaluation episode (1.0 won, 0.0 not) where the run recorded
them, else the single mean the run kept (runs trained before episodes were recorded).
MaMuJoCo task sets have no win: ``environment = "mamujoco_<task set>_<quality>"`` and
only ``"return"`` lists. marl-eval's ``data_process_pipeline`` reads this file as it is.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from hissd.benchmarks import benchmark_of
from hissd.runs import RunResult


def environment_name(task_set: str, quality: str) -> str:
    return f"{benchmark_of(task_set).name}_{task_set}_{quality}"


def to_marl_eval(runs: Sequence[RunResult]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for run in sorted(runs, key=lambda r: (r.task_set, r.quality, r.method, r.seed)):
        env = out.setdefault(environment_name(run.task_set, run.quality), {})
        benchmark = benchmark_of(run.task_set)
        episodes = run.episodes or {}
        for task in run.final:
            entry: dict[str, Any] = {}
            for index, (step, rates) in enumerate(run.curve):
                if task not in rates:
                    continue
                recorded = episodes.get(step, {}).get(task)
                entry[f"step_{index}"] = {
                    "step_count": step, **benchmark.marl_eval_metrics(recorded, rates[task])}
            final = episodes.get(run.updates, {}).get(task)
            entry["absolute_metrics"] = benchmark.marl_eval_metrics(final, run.final[task])
            env.setdefault(task, {}).setdefault(run.method, {})[f"run_{run.seed}"] = entry
    return out
