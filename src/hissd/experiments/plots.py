"""PNG figures of the reports: learning curves (win rate or return against updates), of the
source and unseen averages and of every task.

Figures are drawn with matplotlib's non-interactive Agg backend and written through
:func:`hissd.io.atomic_write_bytes`, like every other result file.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import EngFormatter

from hissd.benchmarks import score_display
from hissd.envs.task_sets import TaskSet
from hissd.experiments.tables import data_average
from hissd.io import atomic_write_bytes
from hissd.runs import RunResult, group_by_method, method_of


def pyplot():
    """matplotlib's pyplot on the Agg backend (no display needed)."""
    matplotlib.use("Agg")
    return plt


def save_figure(fig, path: str | Path, dpi: int = 120) -> Path:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")
    pyplot().close(fig)
    return atomic_write_bytes(path, buffer.getvalue())


# a method's settings told apart by the report ("bc (updates=200000)") share its colour
# and differ in dash, so a comparison of settings reads method by method
DASHES = ("-", "--", ":", "-.")


def line_styles(labels: Sequence[str]) -> dict[str, tuple[str, str]]:
    """``{label: (colour, linestyle)}`` for the report's method labels: one colour per
    method (the label before any `` (setting)``), one dash per setting of it, in order."""
    methods: dict[str, list[str]] = {}
    for label in labels:
        methods.setdefault(method_of(label), []).append(label)
    return {label: (f"C{i % 10}", DASHES[j % len(DASHES)])
            for i, group in enumerate(methods.values()) for j, label in enumerate(group)}


# the training data's own score: a thin dotted grey line under the methods' curves
DATA_STYLE = dict(color="0.35", linestyle=":", linewidth=1.2, zorder=1)


def draw_data_level(ax, level: float | None, label: str | None = "data") -> None:
    """The score of the episodes the runs trained on (``None``: nothing drawn): a
    policy above it passed its data."""
    if level is not None:
        ax.axhline(level, label=label, **DATA_STYLE)


def compact_updates(ax) -> None:
    """Update counts as 50k, 200k, 1M on the x axis: full numbers collide at 4 panels."""
    ax.xaxis.set_major_formatter(EngFormatter(sep=""))


def curve_points(
    runs: Sequence[RunResult], tasks: Sequence[str], scale: float = 100.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(steps, mean, std)`` over seeds of the average score over ``tasks`` times
    ``scale`` (100: win rates in percent), at the evaluation steps every run has."""
    per_run = []
    for run in runs:
        complete = [(step, rates) for step, rates in run.curve if all(t in rates for t in tasks)]
        per_run.append({step: scale * np.mean([rates[t] for t in tasks])
                        for step, rates in complete})  # fmt: skip
    steps = sorted(set.intersection(*(set(p) for p in per_run))) if per_run else []
    values = np.array([[p[s] for s in steps] for p in per_run]).reshape(len(per_run), len(steps))
    return np.array(steps), values.mean(0), values.std(0)


def learning_curves(
    runs: Sequence[RunResult], task_set: TaskSet, path: str | Path, title: str,
    data: dict[str, float] | None = None,
) -> Path:  # fmt: skip
    """Source and unseen average score (win rate in percent, or average return on
    MaMuJoCo) against updates, mean over seeds with a +-1 std band, one line per method.
    ``data``: each task's training data's score; its source average is drawn where every
    source task has one."""
    data = data or {}
    scale, name = score_display(task_set)
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    by_method = sorted(group_by_method(runs).items())
    styles = line_styles([m for m, _ in by_method])
    for ax, (split, tasks) in zip(axes, (("source", task_set.source), ("unseen", task_set.unseen)),
                                  strict=True):  # fmt: skip
        for method, method_runs in by_method:
            steps, mean, std = curve_points(method_runs, tasks, scale)
            if len(steps) == 0:
                continue
            seeds = f"{len(method_runs)} seed{'s' if len(method_runs) > 1 else ''}"
            colour, dash = styles[method]
            ax.plot(steps, mean, marker="o", color=colour, linestyle=dash,
                    label=f"{method} ({seeds})")  # fmt: skip
            ax.fill_between(steps, mean - std, mean + std, alpha=0.2, color=colour)
        draw_data_level(ax, data_average(data, tasks), "data (its average)")
        ax.set_title(f"{split} tasks ({len(tasks)})")
        ax.set_xlabel("updates")
        compact_updates(ax)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"average {name}" if scale == 100.0 else name)
    if scale == 100.0:
        axes[0].set_ylim(-2, 102)
    # one legend of both panels' lines: the data's line is on the source panel only
    named = dict(zip(*reversed(axes[0].get_legend_handles_labels()), strict=True))
    named.update(zip(*reversed(axes[1].get_legend_handles_labels()), strict=True))
    axes[1].legend(list(named.values()), list(named), loc="best", fontsize="small")
    fig.suptitle(title)
    return save_figure(fig, path)


def task_curves(
    runs: Sequence[RunResult], task_set: TaskSet, path: str | Path, title: str,
    data: dict[str, float] | None = None,
) -> Path:  # fmt: skip
    """One panel per task (source tasks first, each titled with its split): the task's
    score against updates, mean over seeds with a +-1 std band, one line per method in
    the same style in every panel (:func:`line_styles`); ``data``: the score of each
    task's training data, a dotted line in its panel."""
    data = data or {}
    scale, name = score_display(task_set)
    plt = pyplot()
    tasks = [(t, "source") for t in task_set.source] + [(t, "unseen") for t in task_set.unseen]
    columns = min(4, len(tasks))
    rows = -(-len(tasks) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3.2 * columns, 2.6 * rows), sharex=True,
                             squeeze=False)  # fmt: skip
    by_method = sorted(group_by_method(runs).items())
    styles = line_styles([m for m, _ in by_method])
    for ax, (task, split) in zip(axes.flat, tasks, strict=False):
        for method, method_runs in by_method:
            steps, mean, std = curve_points(method_runs, [task], scale)
            if len(steps) == 0:
                continue
            colour, dash = styles[method]
            ax.plot(steps, mean, marker=".", color=colour, linestyle=dash, label=method)
            ax.fill_between(steps, mean - std, mean + std, alpha=0.2, color=colour)
        draw_data_level(ax, data.get(task))
        ax.set_title(f"{task} ({split})", fontsize="small")
        compact_updates(ax)
        ax.grid(alpha=0.3)
        if scale == 100.0:
            ax.set_ylim(-2, 102)
    for ax in list(axes.flat)[len(tasks):]:
        ax.axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("updates")
    for ax in axes[:, 0]:
        ax.set_ylabel(f"{name}" if scale != 100.0 else f"{name} (%)")
    # the first panel is a source task's: it holds every method's line, and the data's
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(6, max(1, len(labels))),
               fontsize="small", bbox_to_anchor=(0.5, -0.02))  # fmt: skip
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return save_figure(fig, path)
