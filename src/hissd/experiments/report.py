"""Paper-style result tables from finished training runs (docs/design.md section 7).

A run is a directory with the trainer's ``summary.json`` (method, task set, quality, seed
and the final policy's per-task evaluation) and ``evaluations.jsonl`` (the evaluations
during training). :func:`load_runs` reads every run under a directory;
:func:`per_task_table` makes one Markdown table per (task set, quality): a row per task,
source tasks first, a column per method, ``mean +- std`` of the win rate over seeds in
percent (std with ``ddof = 0``), the best mean of each row in bold, and the source and
unseen averages (each seed's average over tasks, then mean +- std over seeds).

The *final* policy is the headline. "Best during training" (the evaluation with the
highest average score over all tasks, win rate or return on MaMuJoCo, chosen online, so
it leaks online data into offline RL) is reported beside it, labelled, for comparison
with the paper.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np

from hissd.benchmarks import benchmark_of, score_display
from hissd.data.cards import DataLevel
from hissd.envs.task_sets import TaskSet, get_task_set
from hissd.errors import HissdError
from hissd.experiments.marl_eval import to_marl_eval
from hissd.experiments.paper import paper_averages
from hissd.experiments.plots import learning_curves, task_curves
from hissd.experiments.sensitivity import sensitivity_section
from hissd.experiments.settings import Reference, setting_pairs, told_apart
from hissd.experiments.statistics import (
    hissd_over_intervals,
    improvement_intervals,
    iqm_intervals,
    score_matrices,
)
from hissd.experiments.tables import (
    BC_BEST,
    SUMMARY_TITLE,
    interval_cell,
    mean_std_cell,
    orderings,
    orderings_line,
    per_task_table,
    probability_cell,
    settings_table,
    summary_table,
)
from hissd.io import atomic_write_text, provenance, write_json
from hissd.methods import METHODS, ablation_reference, report_baseline
from hissd.runs import RunResult, group_by_method

# the paper's main-table methods, in its column order (its ablation variants are shown in
# the ablation table)
PAPER_METHODS = ("bc-best", "updet-m", "odis", "hissd", "bc", "iql", "itd3-bc")


def paper_numbers(set_name: str, quality: str) -> dict[str, tuple[float, float]]:
    """``{method: (source, unseen)}``: the paper's average score of every method it
    reports for this task set and quality (:func:`hissd.experiments.paper.paper_averages`:
    its printed averages where it prints them, else the mean of its per-task means);
    ``{}`` where the paper has no such cell."""
    try:
        source, unseen = (paper_averages(set_name, quality, split) for split in ("source",
                                                                                  "unseen"))
    except HissdError:
        return {}
    return {m: (source[m], unseen[m]) for m in source if m in unseen}


def with_bc_best(group: Sequence[RunResult], task_set: TaskSet) -> list[RunResult]:
    """``group`` and, where it holds both BC-t and BC-r, runs of BC-best as the paper
    defines it: on each task the better of the two by its mean final score over the seeds
    both have, one BC-best run per such seed holding, task by task, the chosen method's
    run's scores (final and best). Learning curves and exports leave it out (it has no
    training of its own)."""
    by_method = group_by_method(list(group))
    if not {"bc-t", "bc-r"} <= set(by_method):
        return list(group)
    runs = {m: {r.seed: r for r in by_method[m]} for m in ("bc-t", "bc-r")}
    seeds = sorted(set(runs["bc-t"]) & set(runs["bc-r"]))
    if not seeds:
        return list(group)
    chosen = {}
    for task in task_set.tasks:
        means = {m: np.mean([runs[m][s].final.get(task, np.nan) for s in seeds])
                 for m in ("bc-t", "bc-r")}  # fmt: skip
        chosen[task] = "bc-r" if means["bc-r"] > means["bc-t"] else "bc-t"
    made = []
    for seed in seeds:
        pick = {task: runs[m][seed] for task, m in chosen.items()}
        first = runs["bc-t"][seed]
        made.append(dataclasses.replace(
            first, path=f"{BC_BEST} (seed {seed}: " + ", ".join(
                f"{t} {m}" for t, m in chosen.items()) + ")",
            method=BC_BEST, final={t: r.final[t] for t, r in pick.items() if t in r.final},
            best={t: r.best[t] for t, r in pick.items() if t in r.best}, best_step=None,
            curve=(), episodes=None, settings=None,
        ))  # fmt: skip
    return [*group, *made]


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    return float(np.mean(values)), float(np.std(values))


def aggregate(
    runs: Iterable[RunResult], task_set: TaskSet, which: str = "final"
) -> dict[str, dict]:
    """``{method: {"tasks": {task: (mean, std, n)}, "source": ..., "unseen": ...}}`` of the
    score over seeds (:func:`hissd.benchmarks.score_display`: the win rate in percent, or
    the average return), for one task set and quality's runs."""
    scale, _ = score_display(task_set)
    out: dict[str, dict] = {}
    for method, method_runs in group_by_method(list(runs)).items():
        rates = [getattr(r, which) for r in method_runs]
        tasks = {}
        for task in task_set.tasks:
            values = [scale * r[task] for r in rates if task in r]
            if values:
                tasks[task] = (*_mean_std(values), len(values))
        entry = {"tasks": tasks, "seeds": sorted(r.seed for r in method_runs)}
        for split, names in (("source", task_set.source), ("unseen", task_set.unseen)):
            per_seed = [np.mean([scale * r[t] for t in names]) for r in rates
                        if all(t in r for t in names)]  # fmt: skip
            if per_seed:
                entry[split] = (*_mean_std(per_seed), len(per_seed))
        out[method] = entry
    return out


def statistics_table(group: Sequence[RunResult], task_set: TaskSet, reps: int) -> tuple[str, dict]:
    """Markdown and JSON of the rliable aggregates of one (task set, quality) group: IQM
    with 95 % CIs, the probability of improvement over behaviour cloning, where HiSSD
    and its ablations are in the group, each ablation's over HiSSD (``vs_hissd``), and
    where a method ran at several settings, each setting's over the method's defaults
    (``vs_defaults``, :func:`setting_pairs`)."""
    methods = sorted({r.method for r in group})
    # the paper's baseline where both behaviour clonings ran (with_bc_best), else BC-t or BC-r
    baseline = BC_BEST if BC_BEST in methods else report_baseline(methods)
    # ablations are compared with their full method itself, run by run (the ablation table)
    full = ablation_reference(methods)
    variants = [m for m in methods if m in METHODS and METHODS[m].ablation_of == full]
    compared = [full, *variants] if full and variants else []
    settings = setting_pairs(group)
    scale, _ = score_display(task_set)
    data: dict[str, dict] = {}
    for split, tasks in (("source", task_set.source), ("unseen", task_set.unseen)):
        matrices = score_matrices(group, tasks)
        data[split] = {
            "iqm": iqm_intervals(matrices, reps),
            "improvement": improvement_intervals(matrices, baseline, reps) if baseline else {},
        }
        if "hissd" in matrices and len(matrices) > 1:
            data[split]["hissd_over"] = hissd_over_intervals(matrices, reps)
        for default, others in settings.items():
            pairs = {m: matrices[m] for m in (default, *others) if m in matrices}
            data[split].setdefault("vs_defaults", {}).update(
                improvement_intervals(pairs, default, reps))
        if compared:
            pairs = {m: matrices[m] for m in compared if m in matrices}
            # (the key keeps its name in report.json: HiSSD's is the only full method with
            # registered ablations)
            data[split]["vs_hissd"] = improvement_intervals(pairs, full, reps)
    vs = f"P(> {baseline})" if baseline else "P(> BC)"
    over = "hissd_over" in data["unseen"]
    lines = [f"| method | source IQM [95% CI] | unseen IQM [95% CI] | {vs} source | {vs} unseen |"
             + (" P(hissd > it) unseen |" if over else ""),
             "|---|---|---|---|---|" + ("---|" if over else "")]  # fmt: skip
    for m in methods:
        cells = [interval_cell(data[s]["iqm"].get(m), scale) for s in ("source", "unseen")]
        for split in ("source", "unseen"):
            poi = data[split]["improvement"].get(m)
            cells.append("(baseline)" if m == baseline else probability_cell(poi))
        if over:
            cells.append("-" if m == "hissd" else
                         probability_cell(data["unseen"]["hissd_over"].get(m)))
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    defaults_of = {other: default for default, others in settings.items() for other in others}
    return "\n".join(lines) + "\n", {**data, "baseline": baseline, "reps": reps,
                                     "defaults_of": defaults_of}  # fmt: skip


def ablation_table(
    final: dict[str, dict], statistics: dict, set_name: str, quality: str
) -> tuple[str, dict] | None:
    """Markdown and JSON of HiSSD beside its ablations in one (task set, quality) group,
    or ``None`` when the group lacks HiSSD or every ablation: each row's seeds, the
    source and unseen averages (mean ± std over seeds), the unseen IQM with its 95 %
    interval, whether that interval lies apart from HiSSD's (an ordering the seeds
    support) or overlaps it, the probability that a run of the variant beats a HiSSD run
    on an unseen task (rliable's, on the seeds both have, with its 95 % interval: wholly
    below 0.5, HiSSD is the better on these seeds run by run, a finer test than two IQM
    intervals), and the paper's number where it has one (:func:`paper_numbers`;
    Marine-Hard only: its "w/o specific" column repeats "w/o prediction" number for
    number, most likely a copy error, shown, not a target)."""
    reference = ablation_reference(final)
    variants = [m for m in METHODS if m in final and METHODS[m].ablation_of == reference]
    scale, _ = score_display(get_task_set(set_name))
    if reference is None or not variants:
        return None
    paper = {m: unseen for m, (_, unseen) in paper_numbers(set_name, quality).items()}
    iqm = statistics["unseen"]["iqm"]
    vs_hissd = statistics["unseen"].get("vs_hissd", {})
    full = iqm.get(reference)
    title = METHODS[reference].title or reference
    lines = [f"| variant | removes | seeds | source | unseen | unseen IQM [95% CI] | vs {title} "
             f"(unseen IQM) | P(> {title}) unseen | paper unseen |",
             "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    data = {}
    for m in [reference, *variants]:
        entry = METHODS[m]
        interval = iqm.get(m)
        if m == reference or interval is None or full is None:
            order = "-"
        elif None in (*interval[1:], *full[1:]):
            order = "one seed: not compared"
        elif interval[2] < full[1]:
            order = "below, intervals apart"
        elif interval[1] > full[2]:
            order = "above, intervals apart"
        else:
            order = "intervals overlap"
        name = title if m == reference else f"{entry.ablation} (`{m}`)"
        improvement = vs_hissd.get(m)
        if m == reference:
            improvement_cell = "-"
        elif improvement is None:
            improvement_cell = "fewer than 2 shared seeds"
        else:
            improvement_cell = probability_cell(improvement)
        cells = [name, entry.removes or "-", ", ".join(map(str, final[m]["seeds"])),
                 mean_std_cell(final[m].get("source"), False),
                 mean_std_cell(final[m].get("unseen"), False), interval_cell(interval, scale),
                 order, improvement_cell, f"{paper[m]:.1f}" if m in paper else "-"]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
        data[m] = dict(seeds=final[m]["seeds"], source=final[m].get("source"),
                       unseen=final[m].get("unseen"), unseen_iqm=interval, vs_hissd=order,
                       improvement_over_hissd=improvement, paper_unseen=paper.get(m))
    return "\n".join(lines) + "\n", data


def group_runs(runs: Sequence[RunResult]) -> dict[tuple[str, str], list[RunResult]]:
    """Runs by (task set, quality), sorted."""
    groups: dict[tuple[str, str], list[RunResult]] = {}
    for run in runs:
        groups.setdefault((run.task_set, run.quality), []).append(run)
    return dict(sorted(groups.items()))


def data_versions(group: Sequence[RunResult]) -> dict[str, dict[str, list[str]]]:
    """``{task: {sha256: [run paths]}}`` over the runs that record their training data
    (:attr:`~hissd.runs.RunResult.datasets`): one sha256 per task when every run trained
    on the same episodes."""
    versions: dict[str, dict[str, list[str]]] = {}
    for run in group:
        for task, checksum in (run.datasets or {}).items():
            versions.setdefault(task, {}).setdefault(checksum, []).append(run.path)
    return versions


def data_line(group: Sequence[RunResult], versions: dict[str, dict[str, list[str]]]) -> str:
    """One line saying whether the runs of a table trained on the same data: a comparison
    of runs on different episodes of the same name is not a comparison of methods."""
    unrecorded = sum(1 for run in group if not run.datasets)
    before = (f" ({unrecorded} of {len(group)} runs predate the record)" if unrecorded
              else "")  # fmt: skip
    if not versions:
        return "data: not recorded (runs written before runs named their data's sha256)"
    mixed = {task: sums for task, sums in versions.items() if len(sums) > 1}
    if not mixed:
        sums = ", ".join(f"{task} {next(iter(s))[:12]}" for task, s in sorted(versions.items()))
        return (f"data: every run that records it trained on the same episodes{before} "
                f"(sha256 {sums})")  # fmt: skip
    detail = "; ".join(f"{task}: " + ", ".join(f"{checksum[:12]} ({len(paths)} run"
                                               f"{'s' if len(paths) > 1 else ''})"
                                               for checksum, paths in sums.items())
                       for task, sums in sorted(mixed.items()))  # fmt: skip
    return (f"**data differ between these runs**{before}: {detail}. The table mixes datasets "
            "of the same name; report.json lists which run trained on which")


DataLevels = dict[str, DataLevel]  # sha256: the card of the dataset (hissd.data.cards)


def data_scores(versions: dict[str, dict[str, list[str]]], levels: DataLevels | None,
                task_set: TaskSet) -> dict[str, float]:  # fmt: skip
    """``{task: score of its training episodes}`` in the table's units (win rate in
    percent where episodes are won, else the average return), from the cards in
    ``levels`` whose sha256 is the data the runs recorded (:func:`data_versions`). A
    task whose runs trained on more than one version of its data, or whose card is not
    among ``levels``, has none: a level is only drawn for the episodes every run saw."""
    if not levels:
        return {}
    score = benchmark_of(task_set).score
    scores = {}
    for task, sums in versions.items():
        level = levels.get(next(iter(sums))) if len(sums) == 1 else None
        if level is None:
            continue
        if level.task != task:
            raise HissdError(f"the dataset card of sha256 {level.sha256[:12]} is {level.task}'s, "
                             f"the runs trained on it as {task}'s")  # fmt: skip
        value = level.win_rate if score.has_win else level.mean_return
        if value is not None:  # the card's digits, without the scaling's float noise
            scores[task] = round(score.scale * value, 6)
    return scores


def data_scores_line(scores: dict[str, float], task_set: TaskSet) -> str:
    """What the table's *data* column is, and where it is missing."""
    missing = [t for t in task_set.source if t not in scores]
    gap = (f"; none for {', '.join(missing)} (no card among those given, or the runs trained "
           "on more than one version of the data)" if missing else "")  # fmt: skip
    return ("data: the training episodes' own score per source task, from their dataset "
            f"cards (matched by sha256){gap}; a policy above it passed its data")


def cost_line(group: Sequence[RunResult]) -> str:
    """What a table's runs cost: core-hours per method (each run on one core) and in all,
    from the runs' recorded training time (BC-best has none of its own)."""
    hours: dict[str, list[float]] = {}
    for run in group:
        if run.method != BC_BEST and run.wall_s is not None:
            hours.setdefault(run.method, []).append(run.wall_s / 3600)
    if not hours:
        return "cost: not recorded"
    parts = [f"{m} {sum(h):.2f} ({len(h)} run{'s' if len(h) > 1 else ''})"
             for m, h in sorted(hours.items())]  # fmt: skip
    total = sum(sum(h) for h in hours.values())
    return f"cost (core-hours, one core per run): {', '.join(parts)}; {total:.2f} in all"


Figures = dict[tuple[str, str], list[tuple[str, str]]]  # (set, quality): [(caption, png)]


def build_report(
    runs: Sequence[RunResult], reps: int = 2_000, figures: Figures | None = None,
    against: Reference | None = None, levels: DataLevels | None = None,
) -> tuple[str, dict]:  # fmt: skip
    """Markdown and JSON of every (task set, quality) group of ``runs``.

    Args:
        reps: bootstrap replications of the rliable intervals.
        figures: ``{(task set, quality): [(caption, png file name), ...]}``, the figures
            of learning curves to link, in order.
        against: runs to compare each method's runs with (:class:`Reference`), in place
            of the method's defaults; its runs become rows of the tables too.
        levels: dataset cards by sha256 (:func:`hissd.data.cards.data_levels`): each
            source task's training data's own score becomes a column of the tables.
    """
    return _report(told_apart(runs, against), reps, figures, against, levels)


def _report(
    runs: Sequence[RunResult], reps: int, figures: Figures | None,
    against: Reference | None = None, levels: DataLevels | None = None,
) -> tuple[str, dict]:  # fmt: skip
    """:func:`build_report` of runs whose settings are told apart already (the
    reference's among them)."""
    parts = ["# Results", "",
             "Win rate in percent (SMAX task sets) or average return (MaMuJoCo), mean ± std "
             "over seeds (ddof = 0; a method with one seed: its value alone), 32 greedy "
             "episodes per task; bold: the best mean of the "
             "row. *Final* policies are the headline; "
             "*best during training* picks, per run, the evaluation with the highest average "
             "score over all tasks (win rate, or return on MaMuJoCo; chosen online, shown "
             "only for comparison with the paper).", ""]  # fmt: skip
    intro = len(parts)  # the summary table goes here, once every cell is known
    data: dict[str, dict] = {}
    for (set_name, quality), group in group_runs(runs).items():
        task_set = get_task_set(set_name)
        group = with_bc_best(group, task_set)
        final = aggregate(group, task_set, "final")
        best = aggregate(group, task_set, "best")
        seeds = {m: v["seeds"] for m, v in final.items()}
        stats_md, stats = statistics_table(group, task_set, reps)
        versions = data_versions(group)
        scores = data_scores(versions, levels, task_set)
        parts += [f"## {set_name}, {quality}: final policy", "",
                  f"score: {score_display(task_set)[1]}", "", data_line(group, versions), "",
                  cost_line(group), "",
                  "seeds: " + ", ".join(f"{m} {s}" for m, s in sorted(seeds.items())), "",
                  *([data_scores_line(scores, task_set), ""] if levels else []),
                  per_task_table(final, task_set, scores),
                  f"Aggregates of the final policies over runs x tasks (rliable): interquartile "
                  f"mean with 95 % stratified-bootstrap intervals ({reps} replications), and the "
                  "probability that a run of the method beats a run of the baseline on a task, "
                  "averaged over tasks (on the seeds both have).", "",
                  stats_md]  # fmt: skip
        stats["orderings"] = orderings(stats)
        if stats["orderings"]:
            parts += [orderings_line(stats["orderings"]), ""]
        settings = (settings_table(stats, against.name if against else None)
                    if stats["defaults_of"] else None)  # fmt: skip
        if settings:
            reference = f"its runs in {against.name}" if against else "each method's defaults"
            parts += [f"### {set_name}, {quality}: settings against {reference} "
                      "(final policies)", "", settings]  # fmt: skip
        ablations = ablation_table(final, stats, set_name, quality)
        if ablations:
            parts += [f"### {set_name}, {quality}: HiSSD's ablations (final policies)", "",
                      "An ordering holds on these seeds where the two IQM intervals lie apart; "
                      "where they overlap, the seeds do not separate the two. P(> HiSSD): the "
                      "probability that a run of the variant beats a HiSSD run on an unseen "
                      "task, averaged over tasks (seeds both have; 95 % interval): wholly "
                      "below 0.5, HiSSD is the better run by run.", "",
                      ablations[0]]  # fmt: skip
        sensitivity, sensitivity_data = sensitivity_section(group, final, stats, set_name, quality)
        parts += sensitivity
        for caption, png in (figures or {}).get((set_name, quality), []):
            parts += [f"![{caption}]({png})", ""]
        parts += [f"## {set_name}, {quality}: best during training (labelled, online choice)",
                  "", per_task_table(best, task_set, scores)]  # fmt: skip
        paper = {m: v for m, v in paper_numbers(set_name, quality).items()
                 if m in PAPER_METHODS}  # fmt: skip
        if paper:
            score = benchmark_of(task_set).score.label  # "win rate", "average return"
            score = score if score.startswith("average") else f"average {score}"
            parts += [f"Paper (its tables, `hissd.experiments.paper`), {score}: "
                      + "; ".join(f"{m} source {s:.1f}, unseen {u:.1f}"
                                  for m, (s, u) in paper.items()), ""]  # fmt: skip
        data[f"{set_name}/{quality}"] = dict(final=final, best=best, statistics=stats,
                                             paper=paper, datasets=versions, data_scores=scores,
                                             ablations=ablations[1] if ablations else None,
                                             sensitivity=sensitivity_data,
                                             settings=settings)  # fmt: skip
    data["runs"] = [{k: v for k, v in asdict(r).items() if k not in ("episodes", "settings")}
                    for r in runs]  # fmt: skip
    if against is not None:
        data["against"] = against.name
        parts[intro:intro] = [f"Every method's runs here are compared with its runs in "
                              f"`{against.name}` (rows of the tables too; regenerate with "
                              f"`hissd report RESULTS --against {against.name}`).", ""]
        intro += 2
    cells = {k: v for k, v in data.items() if k not in ("runs", "against")}
    if cells:
        summary = summary_table(cells)
        data["summary"] = summary
        itself = (" *The data itself*: the source average of the training episodes' own "
                  "score, from their dataset cards." if levels else "")  # fmt: skip
        parts[intro:intro] = [SUMMARY_TITLE, "", "Mean ± std over seeds (the seed count in "
                              "brackets); every cell's per-task table, seeds, data and cost "
                              f"are in its section below.{itself}", "", summary]  # fmt: skip
    return "\n".join(parts), data


def stopped_section(stopped: Sequence[dict]) -> str:
    """The report's list of runs that did not finish (a NaN or an infinity stopped them):
    none of their numbers is in the tables above."""
    lines = [f"\n## Runs that stopped before the end ({len(stopped)}, not in the tables)\n",
             "| run | method | update | not finite | last finite checkpoint |",
             "|---|---|---|---|---|"]  # fmt: skip
    for r in stopped:
        kept = r.get("checkpoint")
        lines.append(f"| {r['path']} | {r.get('method', '?')} | {r.get('update', '?')} "
                     f"| {r.get('term', '?')} | {'none' if kept is None else kept} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def write_report(runs: Sequence[RunResult], out: str | Path, reps: int = 2_000,
                 stopped: Sequence[dict] = (), against: Reference | None = None,
                 levels: DataLevels | None = None) -> dict[str, Path]:  # fmt: skip
    """Write ``report.md``, ``report.json``, ``marl_eval.json`` and two learning-curve PNGs per
    (task set, quality) into ``out`` (the split averages, and every task); return the
    paths by kind. ``stopped``: the records of runs that stopped at a non-finite value
    (:func:`hissd.runs.stopped_runs`), listed under the tables, never averaged.
    ``against``: runs each method's are compared with (:class:`Reference`); ``levels``:
    dataset cards by sha256, whose scores the tables and curves set beside the methods'."""
    runs = told_apart(runs, against)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figures: Figures = {}
    paths = {}
    for (set_name, quality), group in group_runs(runs).items():
        name = f"curves_{set_name}_{quality}.png"
        task_set = get_task_set(set_name)
        score_name = benchmark_of(task_set).score.name
        title = f"{set_name}, {quality} data: greedy {score_name} during training"
        scores = data_scores(data_versions(group), levels, task_set)
        learning_curves(group, task_set, out / name, title, scores)
        per_task = f"curves_tasks_{set_name}_{quality}.png"
        task_curves(group, task_set, out / per_task, f"{set_name}, {quality} data: greedy "
                    f"{score_name} of every task during training", scores)  # fmt: skip
        figures[(set_name, quality)] = [("learning curves", name),
                                        ("learning curves of every task", per_task)]
        paths[f"curves {set_name}/{quality}"] = out / name
        paths[f"task curves {set_name}/{quality}"] = out / per_task
    markdown, data = _report(runs, reps, figures, against, levels)  # told apart above, once
    if stopped:
        markdown += stopped_section(stopped)
        data = {**data, "stopped": list(stopped)}
    paths["markdown"] = atomic_write_text(out / "report.md", markdown)
    paths["json"] = write_json(out / "report.json", {**data, "provenance": provenance()})
    paths["marl-eval"] = write_json(out / "marl_eval.json", to_marl_eval(runs))
    return paths
