"""Greedy against sampled play of trained policies, beside their data's own score.

The paper's protocol, and every evaluation the trainer records, plays a policy greedily
(its most likely action); the behaviour policies played their datasets with sampled
actions. A report's *data* column (a dataset card's win rate) therefore compares two
ways of playing. This experiment plays the finished runs of a results directory again on
their source tasks with sampled actions, at the run's own evaluation seed and episode
count, and sets each method's greedy and sampled win rates beside the data's, so that
what the greedy protocol adds or takes away is measured rather than guessed.

    python -m hissd.experiments.sampled RUNS [RUNS ...] --out DIR [--data-cards DIR ...]

``RUNS`` hold the run directories with their checkpoints (a sweep's ``runs/...``: the
committed ``results/`` keep the records only; a run in several of them is played from
the one with its checkpoint). Each run's result is written to
``DIR/runs/METHOD/TASK_SET/QUALITY/seedN.json`` as it is measured, so an interrupted
pass goes on where it stopped; ``DIR/report.{json,md}`` and ``DIR/sampled.png`` are
written from those records at the end (``--report-only``, with no ``RUNS``: from the
committed records alone).

The report also asks whether the two ways of playing order the methods alike: per (task
set, quality), rliable's IQM of the per-run, per-task source win rates with 95 %
stratified-bootstrap intervals, and the probability that a HiSSD run beats a run of each
other method (BC-best as the paper defines it among them), both greedy and sampled, on
the same runs (:mod:`hissd.experiments.statistics`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hissd.benchmarks import benchmark_of
from hissd.compilation import use_persistent_cache
from hissd.data.cards import DataLevel, data_levels
from hissd.envs import get_task_set
from hissd.errors import HissdError
from hissd.experiments.plots import pyplot, save_figure
from hissd.experiments.report import data_scores, with_bc_best
from hissd.experiments.statistics import (
    hissd_over_intervals,
    iqm_intervals,
    score_matrices,
)
from hissd.experiments.tables import (
    data_average,
    interval_cell,
    interval_verdict,
    probability_cell,
)
from hissd.io import atomic_write_text, provenance, write_json
from hissd.progress import progress_bar
from hissd.runs import CHECKPOINT, SUMMARY, RunResult, load_runs, read_json
from hissd.trained import load_trained_policy

RECORDS = "runs"


def record_path(out: Path, run: RunResult) -> Path:
    return out / RECORDS / run.method / run.task_set / run.quality / f"seed{run.seed}.json"


def play_sampled(run: RunResult) -> dict[str, Any]:
    """The record of one run: its source tasks played with sampled actions at the run's
    evaluation seed and episode count, beside its recorded final (greedy) evaluation."""
    summary = read_json(Path(run.path) / SUMMARY, "summary of a training run")
    train = summary["train_config"]
    task_set = get_task_set(run.task_set)
    tasks = list(summary["tasks"])  # its source tasks: the data's own level is of these
    method, params, _ = load_trained_policy(run.path)
    results = benchmark_of(task_set).evaluate(
        method.policy, params, tasks, int(train["eval_episodes"]), int(train["seed"]),
        greedy=False, progress=False,
    )
    scalars = lambda r: {k: r[k] for k in ("win_rate", "mean_return", "mean_length")}
    return {
        "run": run.path, "method": run.method, "task_set": run.task_set,
        "quality": run.quality, "seed": run.seed, "updates": run.updates,
        "episodes": int(train["eval_episodes"]), "eval_seed": int(train["seed"]),
        "datasets": {task: (run.datasets or {}).get(task) for task in tasks},
        "greedy": {task: scalars(summary["final"][task]) for task in tasks},
        "sampled": {task: scalars(results[task].summary()) for task in tasks},
    }  # fmt: skip


def playable_runs(runs_dirs: Sequence[Path], methods: Sequence[str] | None = None
                  ) -> tuple[list[RunResult], list[RunResult]]:  # fmt: skip
    """``(runs to play, runs without a checkpoint)`` among the finished runs under
    ``runs_dirs`` (of ``methods``, default all). A run found in several directories (a
    grid's copy of another sweep's records) is played from the one that keeps its
    checkpoint."""
    found: dict[tuple, list[RunResult]] = {}
    for directory in runs_dirs:
        for r in load_runs(directory):
            if methods is None or r.method in methods:
                found.setdefault((r.method, r.task_set, r.quality, r.seed), []).append(r)
    if not found:
        raise HissdError(f"{', '.join(map(str, runs_dirs))}: no finished training run to "
                         "play" + (f" of {', '.join(methods)}" if methods else ""))  # fmt: skip
    playable, missing = [], []
    for _, copies in sorted(found.items()):
        kept = [r for r in copies if (Path(r.path) / CHECKPOINT).exists()]
        (playable if kept else missing).append(kept[0] if kept else copies[0])
    return playable, missing


def measure(runs_dirs: Sequence[Path], out: Path, methods: Sequence[str] | None = None,
            progress: bool = True) -> list[Path]:  # fmt: skip
    """Play every finished run under ``runs_dirs`` (:func:`playable_runs`) that has no
    record in ``out`` yet; returns the records written. Runs without a checkpoint and
    without a record are named in one line and left out (their seeds are missing from the
    report's rows): a run must be played where and while its checkpoint is kept."""
    runs, missing = playable_runs(runs_dirs, methods)
    missing = [r for r in missing if not record_path(out, r).exists()]  # (played before)
    if missing:
        print(f"{len(missing)} runs have no checkpoint to play, left out: "
              + ", ".join(r.path for r in missing), file=sys.stderr)  # fmt: skip
    todo = [r for r in runs if not record_path(out, r).exists()]
    written = []
    with progress_bar(enabled=progress, unit="runs") as bar:
        job = bar.add_task("sampled play", total=len(todo))
        for run in todo:
            bar.update(job, description=f"sampled play: {run.method}/{run.task_set}/"
                       f"{run.quality}/seed{run.seed}")  # fmt: skip
            record = {**play_sampled(run), "provenance": provenance()}
            written.append(write_json(record_path(out, run), record))
            bar.advance(job)
    return written


def read_records(out: Path) -> list[dict]:
    paths = sorted((out / RECORDS).rglob("seed*.json"))
    if not paths:
        raise HissdError(f"{out / RECORDS}: no record of sampled play (run without "
                         "--report-only first)")  # fmt: skip
    return [read_json(p, "record of sampled play") for p in paths]


def _average(per_task: dict[str, dict]) -> float:
    """The source average win rate in percent."""
    return 100.0 * float(np.mean([r["win_rate"] for r in per_task.values()]))


def summarise(records: Sequence[dict], levels: dict | None) -> list[dict]:
    """One row per (task set, quality, method): greedy and sampled source averages (mean
    and std over seeds, %), the per-run difference sampled - greedy (mean, min, max), how
    many runs the sampled play won more, and the data's own source average where every
    run of the row trained on data whose card is in ``levels``."""
    rows: dict[tuple[str, str, str], list[dict]] = {}
    for r in records:
        rows.setdefault((r["task_set"], r["quality"], r["method"]), []).append(r)
    out = []
    for (task_set, quality, method), group in sorted(rows.items()):
        greedy = np.array([_average(r["greedy"]) for r in group])
        sampled = np.array([_average(r["sampled"]) for r in group])
        diff = sampled - greedy
        out.append({
            "task_set": task_set, "quality": quality, "method": method,
            "seeds": sorted(r["seed"] for r in group),
            "greedy": [float(greedy.mean()), float(greedy.std())],
            "sampled": [float(sampled.mean()), float(sampled.std())],
            "difference": [float(diff.mean()), float(diff.min()), float(diff.max())],
            "sampled_higher": int((diff > 0).sum()),
            "data": source_data_average(group, levels),
        })  # fmt: skip
    return out


def source_data_average(group: Sequence[dict], levels: dict[str, DataLevel] | None
                        ) -> float | None:  # fmt: skip
    """The data's own source average (%) of a row's runs, as the reports compute it
    (:func:`hissd.experiments.report.data_scores`): None where the runs trained on more
    than one version of a task's data or a task's card is not among ``levels``."""
    versions: dict[str, dict[str, list[str]]] = {}
    for r in group:
        for task, checksum in r["datasets"].items():
            if checksum is not None:
                versions.setdefault(task, {}).setdefault(checksum, []).append(r["run"])
    scores = data_scores(versions, levels, get_task_set(group[0]["task_set"]))
    return data_average(scores, list(group[0]["datasets"]))


PLAYS = ("greedy", "sampled")


def as_runs(records: Sequence[dict], play: str) -> list[RunResult]:
    """The records of one (task set, quality) as runs whose final scores are the source
    tasks' win rates under ``play`` (``"greedy"``: the run's own final evaluation), so
    that the reports' statistics and BC-best apply to them unchanged."""
    return [RunResult(path=r["run"], method=r["method"], task_set=r["task_set"],
                      quality=r["quality"], seed=int(r["seed"]),
                      final={t: float(v["win_rate"]) for t, v in r[play].items()},
                      best={}, best_step=None, updates=int(r.get("updates", 0)))
            for r in records]  # fmt: skip


def statistics(records: Sequence[dict], reps: int = 2_000) -> list[dict]:
    """Per (task set, quality): each method's IQM of the per-run, per-task source win rates
    (95 % stratified-bootstrap CI) and P(HiSSD > it) (95 % CI, on the seeds both have),
    greedy and sampled, with BC-best (:func:`with_bc_best`, chosen per task under each
    play) where BC-t and BC-r both ran. ``verdict``: what the seeds support of HiSSD's
    place beside the method under each play (:func:`interval_verdict`)."""
    cells: dict[tuple[str, str], list[dict]] = {}
    for r in records:
        cells.setdefault((r["task_set"], r["quality"]), []).append(r)
    out = []
    for (set_name, quality), group in sorted(cells.items()):
        task_set = get_task_set(set_name)
        tasks = [t for t in task_set.source if all(t in r["sampled"] for r in group)]
        per_play = {}
        for play in PLAYS:
            runs = with_bc_best(as_runs(group, play), task_set)
            matrices = score_matrices(runs, tasks)
            # the grid report's function: the greedy column is the report's number
            over = hissd_over_intervals(matrices, reps)
            per_play[play] = (iqm_intervals(matrices, reps), over,
                              {m: len(x.seeds) for m, x in matrices.items()})  # fmt: skip
        for method in sorted(per_play["sampled"][0]):
            row = {"task_set": set_name, "quality": quality, "method": method,
                   "seeds": per_play["sampled"][2][method]}  # fmt: skip
            for play in PLAYS:
                iqm, over, _ = per_play[play]
                row[f"{play}_iqm"] = iqm.get(method)
                if method != "hissd" and "hissd" in iqm:
                    row[f"{play}_hissd_over"] = over.get(method)
                    row[f"{play}_verdict"] = interval_verdict(
                        over.get(method), "HiSSD better", "HiSSD worse")
            out.append(row)
    return out


def statistics_table(rows: Sequence[dict]) -> str:
    """The Markdown table of :func:`statistics`' rows (the pages quote it as it is)."""
    lines = ["| task set | data | method | seeds | greedy IQM [95% CI] | sampled IQM [95% CI] "
             "| P(hissd > it) greedy | P(hissd > it) sampled |", "|---" * 8 + "|"]  # fmt: skip
    for r in rows:
        odds = ["-" if f"{p}_hissd_over" not in r else probability_cell(r[f"{p}_hissd_over"])
                for p in PLAYS]  # fmt: skip
        lines.append(f"| {r['task_set']} | {r['quality']} | {r['method']} | {r['seeds']} | "
                     f"{interval_cell(r['greedy_iqm'])} | {interval_cell(r['sampled_iqm'])} | "
                     f"{odds[0]} | {odds[1]} |")  # fmt: skip
    return "\n".join(lines) + "\n"


EXPLAINED_STATISTICS = (
    "Source tasks, final policies, the same runs played both ways (rliable): the "
    "interquartile mean of the per-run, per-task win rates in % with 95 % stratified-"
    "bootstrap intervals (2000 replications), and the probability that a HiSSD run beats "
    "a run of the method on a task, averaged over the source tasks, on the seeds both have "
    "(its interval apart from 0.5 or not: what the seeds support). *bc-best*: per task the "
    "better of BC-t and BC-r by its mean over the seeds, chosen under each way of playing."
)

EXPLAINED = (
    "Source tasks, final policies, win rate in %: each run's recorded (greedy) final "
    "evaluation and the same policy played again with each action sampled from it, at the "
    "run's evaluation seed and episode count; mean ± std over the seeds (a row of one "
    "seed: its value). *sampled - greedy*: the per-run difference, mean [min, max]; *runs "
    "higher*: the runs whose sampled play won more; *the data itself*: the training "
    "episodes' own source average (played by the behaviour policies with sampled actions), "
    "from the dataset cards."
)


def markdown(rows: Sequence[dict], title: str, stats: Sequence[dict] = ()) -> str:
    text = f"# {title}\n\n{EXPLAINED}\n\n{table(rows)}"
    if stats:
        text += (f"\n## Do both ways of playing order the methods alike?\n\n"
                 f"{EXPLAINED_STATISTICS}\n\n{statistics_table(stats)}")  # fmt: skip
    return text


def table(rows: Sequence[dict]) -> str:
    """The Markdown table of :func:`summarise`'s rows (the pages quote it as it is)."""
    lines = ["| task set | data | method | seeds | greedy | sampled | sampled - greedy | "
             "runs higher | the data itself |", "|---" * 9 + "|"]  # fmt: skip
    def spread(mean: float, std: float, one: bool) -> str:
        return f"{mean:.1f}" if one else f"{mean:.1f} ± {std:.1f}"

    for r in rows:
        d, one = r["difference"], len(r["seeds"]) == 1  # one seed: no spread to show
        data = "-" if r["data"] is None else f"{r['data']:.1f}"
        lines.append(
            f"| {r['task_set']} | {r['quality']} | {r['method']} | {len(r['seeds'])} | "
            f"{spread(*r['greedy'], one)} | {spread(*r['sampled'], one)} | "
            + (f"{d[0]:+.1f} | " if one else f"{d[0]:+.1f} [{d[1]:+.1f}, {d[2]:+.1f}] | ")
            + f"{r['sampled_higher']} of {len(r['seeds'])} | {data} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def plot(rows: Sequence[dict], path: Path) -> Path:
    """One panel per (task set, quality): greedy and sampled source averages per method
    (mean ± std over seeds), the data's own as a dotted line."""
    plt = pyplot()
    cells = sorted({(r["task_set"], r["quality"]) for r in rows})
    fig, axes = plt.subplots(1, len(cells), figsize=(3.2 * len(cells), 3.2), squeeze=False,
                             sharey=True)  # fmt: skip
    for ax, cell in zip(axes[0], cells, strict=True):
        here = [r for r in rows if (r["task_set"], r["quality"]) == cell]
        x = np.arange(len(here))
        for offset, key, marker in ((-0.12, "greedy", "o"), (0.12, "sampled", "s")):
            ax.errorbar(x + offset, [r[key][0] for r in here], [r[key][1] for r in here],
                        fmt=marker, capsize=3, label=key)  # fmt: skip
        levels = {r["data"] for r in here}  # one line only where every method saw it
        if len(levels) == 1 and None not in levels:
            ax.axhline(levels.pop(), linestyle=":", color="black", label="the data itself")
        ax.set_xticks(x, [r["method"] for r in here], rotation=45, ha="right")
        ax.set_title(f"{cell[0]}, {cell[1]}", fontsize="medium")
        ax.set_ylim(0, 100)
    axes[0][0].set_ylabel("source win rate (%)")
    axes[0][-1].legend(loc="best", fontsize="small")
    fig.tight_layout()
    return save_figure(fig, path)


def write_report(out: Path, data_cards: Sequence[str] = (), reps: int = 2_000) -> list[Path]:
    """``report.json``, ``report.md`` and ``sampled.png`` in ``out`` from its records."""
    records = read_records(out)
    rows = summarise(records, data_levels(data_cards) if data_cards else None)
    stats = statistics(records, reps)
    title = "Greedy against sampled play, beside the data"
    record = {"rows": rows, "table": table(rows), "statistics": stats,
              "statistics_table": statistics_table(stats), "reps": reps,
              "data_cards": list(data_cards), "provenance": provenance()}  # fmt: skip
    return [write_json(out / "report.json", record),
            atomic_write_text(out / "report.md", markdown(rows, title, stats)),
            plot(rows, out / "sampled.png")]  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hissd.experiments.sampled",
                                     description=__doc__.split("\n\n")[0])  # fmt: skip
    parser.add_argument("runs", nargs="*",
                        help="directories of finished runs with their checkpoints")  # fmt: skip
    parser.add_argument("--out", required=True, help="where the records and report go")
    parser.add_argument("--methods", help="comma-separated methods (default: every one)")
    parser.add_argument("--data-cards", action="append", default=[],
                        help="a directory of dataset cards (repeatable)")  # fmt: skip
    parser.add_argument("--report-only", action="store_true",
                        help="write the report from the records without playing")  # fmt: skip
    args = parser.parse_args(argv)
    if not args.runs and not args.report_only:
        parser.error("give the directories of runs to play (or --report-only)")
    use_persistent_cache()  # as the hissd command: a method's evaluators compile once
    out = Path(args.out)
    try:
        if not args.report_only:
            methods = args.methods.split(",") if args.methods else None
            played = measure([Path(r) for r in args.runs], out, methods)
            if not played and (out / "report.json").exists():
                print(f"{out}: no run left to play; its report stands")
                return 0
        for path in write_report(out, args.data_cards):
            print(f"wrote {path}")
    except HissdError as why:
        print(f"hissd: error: {why}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
