"""``hissd train``, ``hissd sweep``, ``hissd report`` and ``hissd demo``: offline training
runs, grids of them, their reports, and the main job on its built-in default."""

from __future__ import annotations

import argparse
from pathlib import Path

from hissd.cli.common import (
    LazyHelp,
    UserError,
    console,
    data_dir,
    family_argument,
    methods_help,
    names,
    presets_help,
    seeds,
    task_sets_help,
)


def cmd_train(args: argparse.Namespace) -> None:
    from hissd.benchmarks import benchmark_of
    from hissd.data.catalog import parse_data_option
    from hissd.envs.task_sets import get_task_set
    from hissd.methods import build
    from hissd.training import train

    task_set = get_task_set(args.task_set)
    data_format, directory = parse_data_option(data_dir(args.data, args.family,
                                                        [benchmark_of(task_set)]))  # fmt: skip
    method, config = build(
        args.method, args.config, args.overrides,
        task_set=args.task_set, quality=args.quality, seed=args.seed, data_dir=directory,
        data_format=data_format, source_maps=tuple(names(args.maps or "")),
    )  # fmt: skip
    where = args.task_set + ("-smac" if data_format == "pymarl" else "")
    out = Path(args.out or f"runs/{args.method}/{where}/{args.quality}/seed{args.seed}")
    summary = train(method, config, out, resume=args.resume)
    _results_from_summary(summary, task_set)
    if "evaluation" in summary:
        console().print(f"evaluation {summary['evaluation']}")
    console().print(f"wrote {out}")


def _results_from_summary(summary: dict, task_set) -> None:
    """The final policy's evaluation, one row per task (a win rate only where the task
    set's benchmark has wins)."""
    from hissd.cli.evaluate import results_table

    if summary["final"]:
        console().print(results_table(f"{summary['method']} on {task_set.name}, final policy",
                                      summary["final"], task_set))  # fmt: skip


def cmd_report(args: argparse.Namespace) -> None:
    from hissd.data.cards import data_levels
    from hissd.experiments import load_runs, write_report
    from hissd.experiments.report import Reference
    from hissd.runs import stopped_runs

    def finished(results: str) -> list:
        runs = load_runs(results)
        if not runs:
            raise UserError(f"{results}: no finished runs (no summary.json) under it")
        return runs

    runs = finished(args.results)
    against = Reference(args.against, tuple(finished(args.against))) if args.against else None
    levels = data_levels(args.data_cards) if args.data_cards else None
    paths = write_report(runs, args.out or args.results, reps=args.reps,
                         stopped=stopped_runs(args.results), against=against,
                         levels=levels)  # fmt: skip
    print(paths["markdown"].read_text())
    print(f"wrote {', '.join(str(p) for p in paths.values())} ({len(runs)} runs)")


def cmd_sweep(args: argparse.Namespace) -> None:
    from hissd.benchmarks import benchmark_of
    from hissd.data import QUALITIES
    from hissd.data.cards import data_levels_or_none
    from hissd.experiments import load_runs, write_report
    from hissd.experiments.grid import make_grid
    from hissd.experiments.sweep import RunsFailedError, ensure_datasets, run_sweep
    from hissd.runs import stopped_runs

    qualities = list(QUALITIES) if args.qualities == "all" else names(args.qualities)
    chosen_seeds = seeds(args.seeds)
    specs = make_grid(names(args.methods), names(args.task_sets), qualities, chosen_seeds,
                      args.config, args.overrides)  # fmt: skip
    screen = console()
    directory = data_dir(args.data, args.family,
                         [benchmark_of(name) for name in names(args.task_sets)])
    ensure_datasets(specs, directory, episodes=args.episodes, collect=not args.no_collect,
                    console=screen, family=args.family)  # fmt: skip
    results = Path(args.results)
    screen.print(f"sweep: {len(specs)} runs into {results}")
    sweep_info = {"methods": names(args.methods), "task_sets": names(args.task_sets),
                  "qualities": qualities, "seeds": chosen_seeds, "config": args.config,
                  "overrides": list(args.overrides), "family": args.family,
                  "data": directory}  # fmt: skip
    failure = None
    try:
        run_sweep(specs, results, directory, lanes=args.lanes, ray_address=args.ray,
                  sweep_info=sweep_info, allow_other_data=args.allow_other_data)  # fmt: skip
    except RunsFailedError as error:  # the report still shows the others, and lists these
        failure = error
    runs = load_runs(results)
    if not args.no_report and runs:
        # the cards beside the data set each source task beside its data's own score
        levels = data_levels_or_none([directory], screen.print)
        paths = write_report(runs, results, stopped=stopped_runs(results), levels=levels)
        screen.print(f"report: {paths['markdown']}")
    if failure is not None:
        raise failure


def cmd_demo(args: argparse.Namespace) -> None:
    from hissd.experiments.demo import run_demo

    run_demo(args.out or ("runs/demo-tiny" if args.tiny else "runs/demo"), tiny=args.tiny,
             family=args.family)


def add_parsers(sub) -> None:
    p = sub.add_parser("train", help="train an offline method on a task set's source data")
    p.add_argument("--method", default="hissd", help=LazyHelp(
        lambda: f"the method (default hissd), by the benchmark it trains on: {methods_help()}"))
    p.add_argument("--task-set", default="marine-hard", help=LazyHelp(
        lambda: f"default marine-hard; one of {task_sets_help()}"))
    p.add_argument("--quality", default="expert",
                   choices=("expert", "medium", "medium-expert", "medium-replay", "random"),
                   help="random: MaMuJoCo sets only")  # fmt: skip
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--config", default="small", help=LazyHelp(
        lambda: f"preset (default small), by benchmark: {presets_help()}"))
    family_argument(p, "whose data (default directory data/FAMILY)")
    p.add_argument("--data", metavar="[pymarl:]DIR",
                   help="DIR/MAP/QUALITY.h5, our files (default data/FAMILY for SMAX task "
                   "sets, data for MaMuJoCo); pymarl:DIR, the "
                   "authors' ODIS tree DIR/MAP/QUALITY/part_*.h5 of SMAC observations (the "
                   "run then skips SMAX evaluation: `hissd evaluate --env smac`)")  # fmt: skip
    p.add_argument("--maps", help="comma-separated maps to train on instead of the task "
                   "set's source tasks")  # fmt: skip
    p.add_argument("--out", help="run directory (default runs/METHOD/SET/QUALITY/seedN)")
    p.add_argument("--resume", action="store_true", help="continue from the run's checkpoint")
    p.add_argument("overrides", nargs="*", metavar="key=value",
                   help="trainer or method config overrides, e.g. updates=500 dim=32")  # fmt: skip
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("report", help="paper-style tables (mean ± std over seeds) of finished runs")
    p.add_argument("results", help="directory holding run directories (with summary.json)")
    p.add_argument("--out", help="where the report files go (default: RESULTS)")
    p.add_argument("--against", metavar="DIR",
                   help="another results directory: each method's runs here are compared "
                   "with its runs there (e.g. a longer budget with the small preset's)")
    p.add_argument("--data-cards", metavar="DIR", action="append", default=[],
                   help="a directory of dataset cards (repeatable): the training data's own "
                   "score per task, matched by the runs' recorded sha256, becomes a column "
                   "of the tables and a line in the curves")
    p.add_argument("--reps", type=int, default=2_000,
                   help="bootstrap replications of the confidence intervals")  # fmt: skip
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("demo", help="the main job on the built-in default: data, HiSSD vs "
                       "BC-t on Marine-Hard, report (about half an hour on 2 cores)")  # fmt: skip
    p.add_argument("--tiny", action="store_true", help="tiny data and updates (about 2 minutes)")
    family_argument(p, "whose policies make the demo's data")
    p.add_argument("--out", help="output directory (default runs/demo or runs/demo-tiny)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("sweep", help="train a grid of methods x task sets x qualities x seeds")
    p.add_argument("--methods", default="hissd,bc-t,odis", help=LazyHelp(
        lambda: f"comma-separated methods (default hissd,bc-t,odis): {methods_help()}"))
    p.add_argument("--task-sets", default="marine-hard", help=LazyHelp(
        lambda: f"comma-separated task sets (default marine-hard): {task_sets_help()}"))
    p.add_argument("--qualities", default="expert", help="comma-separated, or all")
    p.add_argument("--seeds", default="3", help="a count (5: seeds 0-4) or a list (0,3,7)")
    p.add_argument("--config", default="small", help=LazyHelp(
        lambda: f"preset (default small), by benchmark: {presets_help()}"))
    p.add_argument("--results", default="runs/sweep", help="results directory (one per sweep)")
    family_argument(p, "whose data the runs train on; missing data is collected from its "
                     "policies")
    p.add_argument("--data", help="dataset directory (default data/FAMILY for SMAX task sets, "
                   "data for MaMuJoCo); missing data is collected")  # fmt: skip
    p.add_argument("--episodes", type=int, default=2000, help="episodes per collected dataset")
    p.add_argument("--no-collect", action="store_true", help="fail instead of collecting data")
    p.add_argument("--lanes", type=int, help="parallel local runs (default: one per CPU core)")
    p.add_argument("--ray", metavar="ADDRESS", help="submit the runs to this Ray cluster")
    p.add_argument("--no-report", action="store_true", help="do not write the report at the end")
    p.add_argument("--allow-other-data", action="store_true",
                   help="keep finished runs trained on another version of a dataset (the "
                   "same task's episodes collected elsewhere); the report says which run "
                   "trained on which")  # fmt: skip
    p.add_argument("overrides", nargs="*", metavar="key=value", help="overrides for every run")
    p.set_defaults(func=cmd_sweep)
