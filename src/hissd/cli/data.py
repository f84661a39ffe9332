"""``hissd data ...``: offline datasets (collect, card, list)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hissd.cli.common import (
    LazyHelp,
    UserError,
    console,
    data_dir,
    family_argument,
    names,
    task_sets_help,
)

QUALITY_CHOICES = ("expert", "medium", "medium-expert", "medium-replay", "all", "random")


def cmd_data_collect(args: argparse.Namespace) -> None:
    from hissd.benchmarks import benchmark_of
    from hissd.envs.task_sets import get_task_set

    if args.task_set:
        task_set = get_task_set(args.task_set)
        benchmark = benchmark_of(task_set)
    elif args.maps:
        task_set, benchmark = _task_set_of(names(args.maps))
    else:
        raise UserError("data collect: give --task-set NAME or --maps MAP[,MAP...]")
    tasks = names(args.maps) if args.maps else list(task_set.source)
    out = data_dir(args.out, args.family, [benchmark])
    screen = console()
    for path in benchmark.collect(task_set, tasks, args.quality, out, family=args.family,
                                  policies=args.policies, episodes=args.episodes,
                                  seed=args.seed, episode_limit=args.episode_limit):
        screen.print(f"wrote {path}")


def _task_set_of(tasks):
    """``(task set or None, benchmark)`` of ``--maps`` given without ``--task-set``: the
    benchmark all of them belong to (a mix is refused) and a task set of it holding all of
    them (None if there is none: SMAX collects maps of any size)."""
    from hissd.benchmarks import SMAX, benchmark_of_task
    from hissd.envs.task_sets import TASK_SETS

    found = {name: benchmark_of_task(name) or SMAX for name in tasks}
    benchmarks = {b.name: b for b in found.values()}
    if len(benchmarks) > 1:
        described = " and ".join(
            f"{', '.join(t for t, x in found.items() if x.name == b)} ({benchmarks[b].title})"
            for b in sorted(benchmarks, key=lambda b: list(found.values()).index(benchmarks[b])))
        raise UserError(f"data collect --maps: {described} are tasks of different benchmarks; "
                        "collect them in separate calls")  # fmt: skip
    (benchmark,) = benchmarks.values()
    task_set = next((t for t in TASK_SETS.values()
                     if t.benchmark == benchmark.name and set(tasks) <= set(t.tasks)), None)
    return task_set, benchmark


def cmd_data_card(args: argparse.Namespace) -> None:
    from hissd.benchmarks import read_dataset
    from hissd.data.cards import dataset_card, write_card

    data, info = read_dataset(args.path)
    print(dataset_card(data, info, args.path))
    if not args.no_write:
        write_card(data, info, args.path)


def cmd_data_list(args: argparse.Namespace) -> None:
    import json

    import h5py
    from rich.table import Table

    def number(value, spec):
        return "n/a" if value is None else format(value, spec)

    root = Path(args.dir)
    table = Table(title=f"datasets under {root}", title_justify="left")
    for column in ("file", "task", "quality", "episodes", "return", "win rate", "length"):
        left = column in ("file", "task", "quality")
        table.add_column(column, justify="left" if left else "right")
    for path in sorted(root.rglob("*.h5")):
        if "replay" in path.parts:
            continue
        name = str(path.relative_to(root))
        try:
            with h5py.File(path, "r") as f:
                attrs = {k: v.decode() if isinstance(v, bytes) else v for k, v in f.attrs.items()}
            summary = json.loads(attrs.get("summary", "null")) or {}
        except (OSError, ValueError):
            table.add_row(name, "unreadable", "", "", "", "", "")
            continue
        table.add_row(
            name, str(attrs.get("task", "?")), str(attrs.get("quality", "?")),
            number(summary.get("num_episodes"), "d"), number(summary.get("return_mean"), ".3f"),
            number(summary.get("win_rate"), ".3f"), number(summary.get("length_mean"), ".1f"),
        )  # fmt: skip
    console().print(table)


def add_parsers(sub) -> None:
    data = sub.add_parser("data", help="offline datasets: collect, card, list")
    dsub = data.add_subparsers(dest="data_command", required=True, metavar="COMMAND")
    p = dsub.add_parser("collect", help="collect datasets of the source tasks of a task set")
    p.add_argument("--task-set", help=LazyHelp(lambda: f"its source tasks: {task_sets_help()}"))
    p.add_argument("--maps", help="comma-separated maps (or MaMuJoCo tasks, whose task set is "
                   "then found) instead of a task set's sources")  # fmt: skip
    p.add_argument("--quality", choices=QUALITY_CHOICES, default="expert")
    p.add_argument("--episodes", type=int, help="episodes per dataset (default: 2000 on "
                   "SMAX, 100 of 1000 steps on MaMuJoCo, as in the paper)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0)
    family_argument(p)
    p.add_argument("--out", help="dataset directory (default data/FAMILY for SMAX, data for "
                   "MaMuJoCo)")  # fmt: skip
    p.add_argument("--policies", help="behaviour policy directory holding MAP/expert.msgpack "
                   "(default: the family's, installed with hissd)")  # fmt: skip
    p.add_argument("--episode-limit", type=int,
                   help="MaMuJoCo sets: steps per episode (default the task's, 1000)")
    p.set_defaults(func=cmd_data_collect)
    p = dsub.add_parser("card", help="print and write the Markdown card of a dataset")
    p.add_argument("path")
    p.add_argument("--no-write", action="store_true", help="print only")
    p.set_defaults(func=cmd_data_card)
    p = dsub.add_parser("list", help="list the datasets on disk")
    p.add_argument("dir", nargs="?", default="data")
    p.set_defaults(func=cmd_data_list)
