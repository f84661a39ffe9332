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

from hissd.envs.task_sets import get_task_set
from hissd.runs import RunResult


def _is_mamujoco(task_set: str) -> bool:
    return get_task_set(task_set).kind == "mamujoco"


def environment_name(task_set: str, quality: str) -> str:
    return f"{'mamujoco' if _is_mamujoco(task_set) else 'smax'}_{task_set}_{quality}"


def _metrics(recorded: dict | None, score: float, mamujoco: bool) -> dict[str, list[float]]:
    """One evaluation's metric lists: per episode where recorded, else the run's mean."""
    if mamujoco:
        return {"return": recorded["return"] if recorded else [score]}
    if recorded:
        return {"win_rate": recorded["won"], "return": recorded["return"]}
    return {"win_rate": [score]}


def to_marl_eval(runs: Sequence[RunResult]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for run in sorted(runs, key=lambda r: (r.task_set, r.quality, r.method, r.seed)):
        env = out.setdefault(environment_name(run.task_set, run.quality), {})
        mamujoco = _is_mamujoco(run.task_set)
        episodes = run.episodes or {}
        for task in run.final:
            entry: dict[str, Any] = {}
            for index, (step, rates) in enumerate(run.curve):
                if task not in rates:
                    continue
                recorded = episodes.get(step, {}).get(task)
                entry[f"step_{index}"] = {
                    "step_count": step, **_metrics(recorded, rates[task], mamujoco)}
            final = episodes.get(run.updates, {}).get(task)
            entry["absolute_metrics"] = _metrics(final, run.final[task], mamujoco)
            env.setdefault(task, {}).setdefault(run.method, {})[f"run_{run.seed}"] = entry
    return out
