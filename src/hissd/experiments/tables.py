"""The Markdown tables of the reports (:mod:`hissd.experiments.report`): per-task tables,
the summary table of every cell, the cells of intervals and probabilities, and the
orderings the seeds support. Pure formatting of numbers the report computed."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hissd.envs.task_sets import TaskSet, get_task_set
from hissd.methods import METHODS
from hissd.runs import method_of

BC_BEST = "bc-best"  # the paper's baseline: per task the better of BC-t and BC-r


def mean_std_cell(value: tuple[float, float, int] | None, bold: bool) -> str:
    if value is None:
        return "-"
    mean, std, n = value
    # one seed has no spread to show: "± 0.0" would read as seeds that agree
    text = f"{mean:.1f}" if n == 1 else f"{mean:.1f} ± {std:.1f}"
    return f"**{text}**" if bold else text


def data_average(scores: dict[str, float], tasks: Sequence[str]) -> float | None:
    """The training data's average score over ``tasks`` (a split), where every one of them
    has one (:func:`hissd.experiments.report.data_scores`; the unseen tasks have none)."""
    if not tasks or not all(t in scores for t in tasks):
        return None
    return float(np.mean([scores[t] for t in tasks]))


def per_task_table(aggregated: dict[str, dict], task_set: TaskSet,
                   data: dict[str, float] | None = None) -> str:
    """Markdown: a row per task (source, then unseen) and the two averages; a column per
    method; the best mean of each row in bold (every tie bold). ``data``: the score of
    each task's training episodes (:func:`hissd.experiments.report.data_scores`), a last
    column that no method's bold is measured against (a split's average where every task
    of the split has one)."""
    methods = sorted(aggregated)
    data = data or {}
    averages = {"source": data_average(data, task_set.source),
                "unseen": data_average(data, task_set.unseen)}
    header = "| task | split | " + " | ".join(methods) + (" | data |" if data else " |")
    lines = [header, "|---|---|" + "---|" * (len(methods) + bool(data))]
    rows = [(t, "source", lambda m, t=t: aggregated[m]["tasks"].get(t)) for t in task_set.source]
    rows += [(t, "unseen", lambda m, t=t: aggregated[m]["tasks"].get(t)) for t in task_set.unseen]
    rows += [(f"*{s} average*", s, lambda m, s=s: aggregated[m].get(s))
             for s in ("source", "unseen")]  # fmt: skip
    for name, split, get in rows:
        values = {m: get(m) for m in methods}
        means = [v[0] for v in values.values() if v is not None]
        best = max(means) if means else None
        cells = [mean_std_cell(values[m], values[m] is not None and np.isclose(values[m][0], best))
                 for m in methods]  # fmt: skip
        if data:
            level = (data.get(name) if not name.startswith("*") else
                     averages.get(split))  # fmt: skip
            cells.append("-" if level is None else f"{level:.1f}")
        lines.append(f"| {name} | {split} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def interval_cell(value, scale: float = 100.0) -> str:
    if value is None:
        return "-"
    point, low, high = value
    if low is None or high is None:
        return f"{scale * point:.1f} (one seed: no interval)"
    return f"{scale * point:.1f} [{scale * low:.1f}, {scale * high:.1f}]"


def probability_cell(value) -> str:
    return "-" if value is None else f"{value[0]:.2f} [{value[1]:.2f}, {value[2]:.2f}]"


# the summary table's column order (others follow, sorted): HiSSD, then the paper's
# baselines in its column order, then the MaMuJoCo methods
SUMMARY_ORDER = ("hissd", "bc-best", "bc-t", "bc-r", "odis", "updet-m", "hissd-mujoco", "bc",
                 "td3-bc", "iql", "odis-mujoco")  # fmt: skip
SUMMARY_TITLE = "## Summary: source / unseen averages of the final policies"


def summary_table(cells: dict[str, dict]) -> str:
    """Markdown: a row per (task set, quality, split) of ``cells`` (``{"SET/QUALITY":
    {"final": aggregate(...), "paper": paper_numbers(...)}}``, the report's JSON), a
    column per method with its average over the split's tasks, mean ± std over seeds and
    the seed count, then the training data's own source average where the report had the
    cards of every source task's data (``"data_scores"``; the unseen tasks have no data),
    then the paper's HiSSD and its baseline for the same cell where the paper has them
    (BC-best on the SMAC task sets, BC on MaMuJoCo). Ablation variants are left to each
    cell's ablation table."""
    def ablation(name: str) -> bool:  # a variant, also when told apart: "NAME (field=value)"
        entry = METHODS.get(method_of(name))
        return entry is not None and entry.ablation is not None

    present = {m for cell in cells.values() for m in cell["final"] if not ablation(m)}
    methods = [m for m in SUMMARY_ORDER if m in present] + sorted(present - set(SUMMARY_ORDER))
    # the paper's HiSSD and its baseline: BC-best on SMAC, BC on MaMuJoCo
    paper_columns = [m for m in ("hissd", BC_BEST, "bc")
                     if any(m in cell["paper"] for cell in cells.values())]  # fmt: skip
    data = {name: data_average(cell.get("data_scores") or {},
                               get_task_set(name.split("/")[0]).source)
            for name, cell in cells.items()}  # fmt: skip
    data_column = any(v is not None for v in data.values())
    header = ("| task set | data | tasks | " + " | ".join(methods)
              + (" | the data itself" if data_column else "")
              + "".join(f" | paper: {m}" for m in paper_columns) + " |")  # fmt: skip
    lines = [header, "|---|---|---|" + "---|" * (len(methods) + data_column + len(paper_columns))]
    for name, cell in cells.items():
        set_name, quality = name.split("/")
        for index, split in enumerate(("source", "unseen")):
            values = []
            for m in methods:
                value = cell["final"].get(m, {}).get(split)
                values.append("-" if value is None else
                              f"{mean_std_cell(tuple(value), False)} ({value[2]})")  # fmt: skip
            if data_column:
                level = data[name] if split == "source" else None
                values.append("-" if level is None else f"{level:.1f}")
            paper = [f"{cell['paper'][m][index]:.1f}" if m in cell["paper"] else "-"
                     for m in paper_columns]  # fmt: skip
            lines.append(f"| {set_name} | {quality} | {split} | " + " | ".join(values + paper)
                         + " |")  # fmt: skip
    return "\n".join(lines) + "\n"


def interval_verdict(value, above: str, below: str) -> str:
    """What the seeds support of a probability of improvement ``(point, low, high)``:
    ``above`` where its 95 % interval lies wholly above 0.5, ``below`` wholly below it,
    ``"not separated"`` where it holds 0.5, ``"fewer than 2 shared seeds"`` without one."""
    if value is None:
        return "fewer than 2 shared seeds"
    if value[1] > 0.5:
        return above
    if value[2] < 0.5:
        return below
    return "not separated"


def orderings(statistics: dict) -> dict[str, dict[str, str]]:
    """``{split: {method: verdict}}``: per split, whether the seeds order HiSSD and each
    other method (P(HiSSD > it) of :func:`statistics_table`, its 95 % interval): ``"HiSSD
    better"`` or ``"HiSSD worse"`` where the interval lies wholly above or below 0.5,
    ``"not separated"`` where it holds 0.5, ``"fewer than 2 shared seeds"`` without one."""
    out: dict[str, dict[str, str]] = {}
    for split in ("source", "unseen"):
        over = statistics.get(split, {}).get("hissd_over")
        if not over:
            continue
        out[split] = {method: interval_verdict(value, "HiSSD better", "HiSSD worse")
                      for method, value in sorted(over.items())}  # fmt: skip
    return out


def orderings_line(verdicts: dict[str, dict[str, str]]) -> str:
    """One Markdown line per split of :func:`orderings`' verdicts."""
    lines = []
    for split, by_method in verdicts.items():
        groups: dict[str, list[str]] = {}
        for method, verdict in by_method.items():
            groups.setdefault(verdict, []).append(method)
        lines.append(f"Orderings on the {split} tasks (P(HiSSD > it), 95 % interval apart "
                     "from 0.5 or not): " + "; ".join(f"{v}: {', '.join(ms)}"
                                                      for v, ms in groups.items()) + ".")
    return "\n\n".join(lines)


def settings_table(statistics: dict, against: str | None = None) -> str:
    """Markdown: a row per method run at a setting other than its defaults (the report's
    ``defaults_of``), with P(setting > defaults) per split and what the seeds support;
    with ``against`` (a reference directory's name), the method's runs there stand in for
    its defaults."""
    if against is None:
        ref, explained = "defaults", "a run at the method's defaults"
    else:
        ref, explained = "reference", f"the method's run in `{against}`"
    lines = [f"P(> {ref}): the probability that a run at the setting beats {explained} on "
             "a task, averaged over tasks (on the seeds both have; 95 % stratified-bootstrap "
             "interval).", "",
             f"| setting | {ref} | P(> {ref}) source | P(> {ref}) unseen | source | unseen |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for setting, default in sorted(statistics["defaults_of"].items()):
        values = [statistics[s].get("vs_defaults", {}).get(setting) for s in ("source", "unseen")]
        cells = [probability_cell(v) for v in values] + [
            interval_verdict(v, "the setting better", f"the {ref} better") for v in values]
        lines.append(f"| {setting} | {default} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
