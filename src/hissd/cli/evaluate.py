"""``hissd tasks`` and ``hissd evaluate``: the task sets, and policies played on them (a
reference policy, a trained run's checkpoint, or a SMAC run on StarCraft II)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hissd.cli.common import LazyHelp, UserError, console, names, task_sets_help


# ---------------------------------------------------------------------------------- tasks
def cmd_tasks(args: argparse.Namespace) -> None:
    from hissd.benchmarks import benchmark_of
    from hissd.envs.task_sets import TASK_SETS, get_task_set

    out = console()
    for name in [args.task_set] if args.task_set else list(TASK_SETS):
        task_set = get_task_set(name)
        out.print(benchmark_of(task_set).tasks_table(task_set))


# ------------------------------------------------------------------------------- evaluate
def results_table(title: str, results, task_set=None, score=None):
    """One row per task: the win rate only where the benchmark's episodes are won
    (``score``: its :class:`~hissd.benchmarks.Score`; default that of ``task_set``).
    ``results``: ``{task: EvalResult}``, or their ``summary()`` dicts (a run's record)."""
    from rich.table import Table

    from hissd.benchmarks import benchmark_of

    if score is None and task_set is not None:
        score = benchmark_of(task_set).score
    wins = score is None or score.has_win
    width = max(map(len, results), default=4)
    table = Table(title=title, title_justify="left")
    table.add_column("task", no_wrap=True, min_width=width)
    table.add_column("split")
    for column in (("win rate",) if wins else ()) + ("return", "length", "episodes"):
        table.add_column(column, justify="right")
    for name, r in results.items():
        r = r if isinstance(r, dict) else r.summary()
        split = "" if task_set is None else ("source" if task_set.is_source(name) else "unseen")
        won = (f"{r['win_rate']:.3f}",) if wins else ()
        table.add_row(name, split, *won, f"{r['mean_return']:.3f}", f"{r['mean_length']:.1f}",
                      str(r.get("episodes", "")))  # fmt: skip
    return table


def results_markdown(title: str, summary: dict, has_win: bool = True) -> str:
    head = f"| task |{' win rate |' if has_win else ''} return | length | episodes |"
    lines = [f"# {title}", "", head, "|" + "---|" * (head.count("|") - 1)]
    for name, r in summary["tasks"].items():
        won = f" {r['win_rate']:.3f} |" if has_win else ""
        lines.append(f"| {name} |{won} {r['mean_return']:.3f} | {r['mean_length']:.1f} | "
                     f"{r['episodes']} |")  # fmt: skip
    lines.append("")
    lines += split_averages(summary)
    return "\n".join(lines) + "\n"


def split_averages(summary: dict) -> list[str]:
    """The source and unseen averages a summary holds (win rate, or return)."""
    lines = []
    for split in ("source", "unseen"):
        for key, what, spec in (("win_rate", "win rate", ".3f"), ("return", "return", ".1f")):
            if f"{split}_{key}" in summary:
                lines.append(f"{split} average {what}: {summary[f'{split}_{key}']:{spec}}")
    return lines


def cmd_evaluate(args: argparse.Namespace) -> None:
    if args.env == "smac":
        return _evaluate_sc2(args)
    if args.checkpoint:
        return _evaluate_checkpoint(args)
    if args.sample:
        raise UserError("evaluate --sample: only a trained run's policy has a sampling "
                        "mode (give --checkpoint RUN); reference policies act as they are")
    from hissd.benchmarks import SMAX, benchmark_of, benchmark_of_task
    from hissd.envs.task_sets import get_task_set
    from hissd.evaluation import summarise

    task_set = get_task_set(args.task_set) if args.task_set else None
    if args.maps:
        tasks = names(args.maps)
    elif task_set is not None:
        tasks = list(task_set.tasks)
    else:
        raise UserError("evaluate: give --task-set NAME or --maps MAP[,MAP...]")
    benchmark = (benchmark_of(task_set) if task_set is not None
                 else benchmark_of_task(tasks[0]) or SMAX)  # fmt: skip
    results = benchmark.evaluate_reference(args.policy, tasks, args.episodes, args.seed,
                                           args.episode_limit)  # fmt: skip
    title = f"{args.policy} policy, {args.episodes} episodes per task, seed {args.seed}"
    out = console()
    out.print(results_table(title, results, task_set, benchmark.score))
    summary = summarise(task_set, results)
    for line in split_averages(summary):
        out.print(line)
    _write(args, title, {"policy": args.policy, "task_set": args.task_set,
                         "episodes": args.episodes, "seed": args.seed, **summary},
           benchmark.score.has_win)  # fmt: skip


def _write(args: argparse.Namespace, title: str, record: dict, has_win: bool) -> None:
    from hissd.io import atomic_write_text, provenance, write_json

    if not args.out:
        return
    out = Path(args.out)
    write_json(out / "evaluation.json", {**record, "provenance": provenance()})
    atomic_write_text(out / "evaluation.md", results_markdown(title, record, has_win))
    console().print(f"wrote {out / 'evaluation.json'} and {out / 'evaluation.md'}")


def _evaluate_checkpoint(args: argparse.Namespace) -> None:
    from hissd.benchmarks import benchmark_of_layout
    from hissd.envs.task_sets import get_task_set
    from hissd.evaluation import summarise
    from hissd.runs import CONFIG, read_json
    from hissd.trained import load_trained_policy
    from hissd.training import run_layout

    run = Path(args.checkpoint)
    layout = run_layout(read_json(run / CONFIG, "config of a training run"))
    benchmark = benchmark_of_layout(layout)
    # a run on SMAC data acts in StarCraft II only: read_run_config refuses it here
    method, params, record = load_trained_policy(run, benchmark.acting_layout)
    task_set = get_task_set(record["train_config"]["task_set"])
    tasks = names(args.maps) if args.maps else list(task_set.tasks)
    results = benchmark.evaluate(method.policy, params, tasks, args.episodes, args.seed,
                                 args.episode_limit, greedy=not args.sample)  # fmt: skip
    actions = "sampled" if args.sample else "greedy"
    title = (f"{record['method']} checkpoint {run}, {args.episodes} episodes per task, "
             f"{actions} actions, seed {args.seed}")  # fmt: skip
    console().print(results_table(title, results, task_set))
    _write(args, title, {"checkpoint": str(run), "greedy": not args.sample,
                         "episodes": args.episodes, "seed": args.seed,
                         **summarise(task_set, results)}, benchmark.score.has_win)  # fmt: skip


def _evaluate_sc2(args: argparse.Namespace) -> None:
    from hissd.envs.smac_maps import get_smac_map
    from hissd.envs.task_sets import get_task_set
    from hissd.evaluation import summarise
    from hissd.layouts import SMAC_LAYOUT
    from hissd.sc2 import evaluate_on_sc2
    from hissd.trained import read_run_config
    from hissd.training import TrainConfig

    if not args.checkpoint:
        raise UserError("evaluate --env smac: give --checkpoint RUN, a run trained on SMAC "
                        "data (`hissd train --data pymarl:DIR`)")  # fmt: skip
    run = Path(args.checkpoint)
    record = read_run_config(run, SMAC_LAYOUT)  # a SMAX policy cannot act in StarCraft II
    # a field a record lacks has its default (hissd.runs.config_differences)
    task_set = get_task_set(record["train_config"].get("task_set", TrainConfig.task_set))
    tasks = names(args.maps) if args.maps else list(task_set.tasks)
    for name in tasks:
        get_smac_map(name)
    results = evaluate_on_sc2(run, tasks, args.episodes, args.seed, args.workers)
    title = f"{record['method']} checkpoint {run} on StarCraft II, {args.episodes} episodes"
    console().print(results_table(title, results, task_set))
    if args.out:
        from hissd.io import provenance, write_json

        write_json(Path(args.out) / "evaluation.json",
                   {"checkpoint": str(run), "env": "smac", **summarise(task_set, results),
                    "provenance": provenance()})  # fmt: skip


def add_parsers(sub) -> None:
    p = sub.add_parser("tasks", help="list the task sets: tasks, sizes, source/unseen")
    p.add_argument("--task-set", help=LazyHelp(lambda: f"show only this one: {task_sets_help()}"))
    p.set_defaults(func=cmd_tasks)

    p = sub.add_parser("evaluate", help="evaluate a policy on a task set or on tasks by name")
    p.add_argument("--policy", choices=("heuristic", "random", "zero"), default="heuristic",
                   help="a reference policy: heuristic or random on SMAX; random or zero on "
                   "MaMuJoCo")  # fmt: skip
    p.add_argument("--checkpoint", help="a training run directory: evaluate its policy instead")
    p.add_argument("--task-set", help=LazyHelp(
        lambda: f"every source and unseen task of this set: {task_sets_help()}"))
    p.add_argument("--maps", help="comma-separated tasks (SMAX maps of any size, e.g. "
                   "20m_vs_22m)")  # fmt: skip
    p.add_argument("--episodes", type=int, default=32, help="parallel episodes per task")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sample", action="store_true",
                   help="--checkpoint: sample each action from the policy, as the behaviour "
                   "policies played their data, instead of taking the most likely one (the "
                   "paper's protocol and the trainer's evaluations are greedy; SMAX only)")
    p.add_argument("--out", help="directory for evaluation.json and evaluation.md")
    p.add_argument("--env", choices=("smax", "smac"), default="smax",
                   help="smax (default); smac: a SMAC-trained --checkpoint on StarCraft II "
                   "(needs the [smac] extra and the game; untested in CI)")  # fmt: skip
    p.add_argument("--workers", type=int, default=1,
                   help="--env smac: StarCraft II processes sharing each map's episodes")
    p.add_argument("--episode-limit", type=int,
                   help="MaMuJoCo sets: steps per episode (default the task's, 1000)")
    p.set_defaults(func=cmd_evaluate)
