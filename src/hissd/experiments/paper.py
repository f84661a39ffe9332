"""The HiSSD paper's own numbers (ICLR 2025), so that a report can print them beside ours.

Every numeric table of the paper is in ``paper_tables.json`` beside this module (written by
``scripts/paper_tables.py`` from a transcription of the paper's LaTeX tables, values as
printed), each under its LaTeX label with its title, source lines and cells:

- per task, mean ± std over seeds: ``tab:mainresults`` (Marine-Hard), ``tab:mainresults2``
  (Marine-Easy), ``tab:mainresults3`` (Stalker-Zealot), ``tab:mamujoco_results``
  (HalfCheetah returns), ``app:compare_hygen`` (HyGen on Marine-Hard), and the sensitivity
  tables ``tab:epsilon_sensitity``, ``tab:alpha_sensitity``, ``tab:model_sensitity``;
- the paper's averages over a split's tasks: ``tab:model-ablation1`` and
  ``app:addition_ablation`` (Marine-Hard, with the ablations), ``app:stalker_mean``;
- descriptive tables: task lists, dataset statistics, hyper-parameters.

Names are the project's: task sets ``marine-easy``, ``marine-hard``, ``stalker-zealot``,
``halfcheetah``; qualities ``expert``, ``medium``, ``medium-expert``, ``medium-replay``
(the paper names none for HalfCheetah: filed under ``expert``); methods ``hissd``,
``bc-best``, ``updet-m``, ``odis``, ``hygen``, the ablations ``hissd-no-planning`` etc., and
on MaMuJoCo ``bc``, ``iql``, ``itd3-bc``, ``odis``, ``hissd``. The file's ``notes`` list the
inconsistencies of the paper's tables (its ablation table's HiSSD averages are not the
averages of its main table, for one); its ``computed`` averages are not the paper's.
"""

from __future__ import annotations

import copy
import functools
import json
from collections.abc import Iterable
from importlib import resources
from statistics import fmean
from typing import Any

from hissd.errors import HissdError

FILE = "paper_tables.json"
SPLITS = ("source", "unseen")
QUALITIES = ("expert", "medium", "medium-expert", "medium-replay")
# Where a task set's per-task numbers are, the first table holding a method winning: the
# main table, then the HyGen comparison (whose BC-best and HiSSD columns repeat
# tab:mainresults; only its HyGen column is new).
PER_TASK_TABLES = {
    "marine-hard": ("tab:mainresults", "app:compare_hygen"),
    "marine-easy": ("tab:mainresults2",),
    "stalker-zealot": ("tab:mainresults3",),
    "halfcheetah": ("tab:mamujoco_results",),
}
# The paper's own averages over a split's tasks, per quality (none for Marine-Easy or
# HalfCheetah). app:addition_ablation adds w/o Specific; its other columns repeat
# tab:model-ablation1.
AVERAGE_TABLES = {
    "marine-hard": ("tab:model-ablation1", "app:addition_ablation"),
    "stalker-zealot": ("app:stalker_mean",),
}
# The project's registry names (hissd.methods.METHODS) of the paper's MaMuJoCo methods.
ALIASES = {"td3-bc": "itd3-bc", "odis-mujoco": "odis", "hissd-mujoco": "hissd"}


@functools.cache
def _document() -> dict[str, Any]:
    """The parsed ``paper_tables.json`` (read once)."""
    text = resources.files("hissd.experiments").joinpath(FILE).read_text(encoding="utf-8")
    return json.loads(text)


def _known(field: str, value: Any, allowed: Iterable[str]) -> None:
    allowed = list(allowed)
    if value not in allowed:
        raise HissdError(f"unknown {field} {value!r} in the paper's tables: expected one of "
                         f"{', '.join(allowed)}")  # fmt: skip


def paper_labels() -> tuple[str, ...]:
    """The LaTeX labels of the paper's tables, in the paper's order."""
    return tuple(_document()["tables"])


def paper_notes() -> list[str]:
    """The notes on the paper's tables: their inconsistencies, and how names and values were
    carried over."""
    return list(_document()["notes"])


def paper_table(label: str) -> dict[str, Any]:
    """One table of the paper by its LaTeX label (e.g. ``"tab:mainresults"``): ``title``,
    ``label``, ``source_lines`` (first and last line in the paper's LaTeX), ``kind``
    (``per-task``, ``average``, ``sensitivity``, ``task-list``, ``dataset``,
    ``hyper-parameters``), ``task_set``, ``cells`` (one record per printed cell) and, for
    measured values, ``decimals`` (as printed). A copy: changing it changes nothing here.

    Raises:
        HissdError: for an unknown label, naming the known ones.
    """
    _known("table label", label, paper_labels())
    return copy.deepcopy(_document()["tables"][label])


@functools.cache
def _methods() -> tuple[str, ...]:
    """Every method the result tables name, then the registry aliases."""
    names = {c["method"]: None for t in _document()["tables"].values() for c in t["cells"]
             if "method" in c}  # fmt: skip
    return (*names, *ALIASES)


def _checked(task_set: str, quality: str, method: str, split: str | None) -> str:
    """The paper's name of ``method`` once every name is known."""
    _known("task set", task_set, PER_TASK_TABLES)
    _known("quality", quality, QUALITIES)
    _known("method", method, _methods())
    if split is not None:
        _known("split", split, SPLITS)
    return ALIASES.get(method, method)


def _cells(labels: Iterable[str], **fields: Any) -> list[dict[str, Any]]:
    """The cells of the tables ``labels`` whose fields have the given values."""
    tables = _document()["tables"]
    return [cell for label in labels for cell in tables[label]["cells"]
            if all(cell.get(k) == v for k, v in fields.items())]  # fmt: skip


def paper_score(
    task_set: str, quality: str, method: str, task: str | None = None, split: str | None = None
) -> tuple[float, float] | None:
    """The paper's ``(mean, std)`` of ``method`` on ``task_set`` with ``quality`` data: the
    test win rate in percent (SMAC) or the average return (HalfCheetah).

    With ``task``: that task's cell of the main table (``tab:mainresults``,
    ``tab:mainresults2``, ``tab:mainresults3``, ``tab:mamujoco_results``; HyGen from
    ``app:compare_hygen``), std over seeds; ``split``, if given as well, must be the task's.
    With ``split`` and no ``task``: the paper's own average over the split's tasks, where it
    prints one (Marine-Hard: ``tab:model-ablation1``, w/o Specific from
    ``app:addition_ablation``; Stalker-Zealot: ``app:stalker_mean``). None where the paper
    has no such number (e.g. a method it did not run there, any average of Marine-Easy).
    The MaMuJoCo registry names ``td3-bc``, ``odis-mujoco``, ``hissd-mujoco`` are taken
    for the paper's ``itd3-bc``, ``odis``, ``hissd``.

    Raises:
        HissdError: for an unknown task set, quality, method or split, or neither a task
            nor a split.
    """
    name = _checked(task_set, quality, method, split)
    if task is None:
        if split is None:
            raise HissdError("paper_score: give a task, a split, or both")
        found = _cells(AVERAGE_TABLES.get(task_set, ()), task_set=task_set, quality=quality,
                       method=name, split=split)  # fmt: skip
    else:
        where = {"split": split} if split is not None else {}
        found = _cells(PER_TASK_TABLES[task_set], task_set=task_set, quality=quality,
                       method=name, task=task, **where)  # fmt: skip
    return (found[0]["mean"], found[0]["std"]) if found else None


def paper_averages(task_set: str, quality: str, split: str) -> dict[str, float]:
    """``{method: average}`` over ``split``'s tasks of ``task_set`` with ``quality`` data,
    for every method the paper reports there, under the paper's method names.

    Where the paper prints an average (Marine-Hard: ``tab:model-ablation1`` and
    ``app:addition_ablation``, i.e. BC-best, HiSSD and the ablations; Stalker-Zealot:
    ``app:stalker_mean``, every method), it is that printed number, e.g. Marine-Hard expert
    unseen: HiSSD 61.2, BC-best 46.8. Every other method's average (Marine-Hard's UPDeT-m,
    ODIS and HyGen; all of Marine-Easy and HalfCheetah) is computed here: the plain,
    unrounded mean of the per-task means of the main table (:func:`paper_score`'s tables),
    which the paper does not print. :func:`paper_score` with a split and no task tells the
    two apart (None for a computed one). Empty where the paper has no cell (HalfCheetah
    medium).

    Raises:
        HissdError: for an unknown task set, quality or split.
    """
    _checked(task_set, quality, "hissd", split)
    out: dict[str, float] = {}
    for cell in _cells(AVERAGE_TABLES.get(task_set, ()), task_set=task_set, quality=quality,
                       split=split):
        out.setdefault(cell["method"], cell["mean"])  # tab:model-ablation1 first
    for label in PER_TASK_TABLES[task_set]:
        means: dict[str, list[float]] = {}
        for cell in _cells((label,), task_set=task_set, quality=quality, split=split):
            means.setdefault(cell["method"], []).append(cell["mean"])
        for name, values in means.items():
            out.setdefault(name, fmean(values))
    return out


# The appendix's sensitivity tables (HiSSD, Marine-Hard expert), by the paper's name of the
# parameter each varies.
SENSITIVITY_TABLES = {
    "epsilon": "tab:epsilon_sensitity",
    "alpha": "tab:alpha_sensitity",
    "beta": "tab:model_sensitity",
}


def paper_sensitivity(parameter: str) -> dict[float, dict[str, Any]]:
    """``{value: {"source": average, "unseen": average, "default": bool}}``: HiSSD's
    averages over each split's tasks at every value of ``parameter`` (``epsilon``,
    ``alpha`` or ``beta``) in the paper's sensitivity table of it, on Marine-Hard expert
    data. The paper prints no averages there: each is the plain, unrounded mean of the
    table's per-task means (e.g. epsilon 0.1: source 90.47, unseen 59.41).

    Raises:
        HissdError: for an unknown parameter.
    """
    _known("sensitivity parameter", parameter, SENSITIVITY_TABLES)
    means: dict[float, dict[str, list[float]]] = {}
    defaults: dict[float, bool] = {}
    for cell in _document()["tables"][SENSITIVITY_TABLES[parameter]]["cells"]:
        value = float(cell["value"])
        means.setdefault(value, {}).setdefault(cell["split"], []).append(cell["mean"])
        defaults[value] = bool(cell["default"])
    return {value: {**{split: fmean(v) for split, v in splits.items()},
                    "default": defaults[value]}
            for value, splits in sorted(means.items())}  # fmt: skip
