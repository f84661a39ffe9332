"""``hissd demo``: the main job on a built-in default, with no other input.

It collects Marine-Hard expert data from the committed behaviour policies, trains HiSSD
and BC-t on it (one seed each, side by side, one core each), evaluates both final
policies on all 12 tasks (3 source, 9 unseen), prints the comparison and writes the full
report (tables, rliable aggregates, learning curves, marl-eval JSON). Everything goes
through the same sweep, trainer, evaluator and report as a real experiment; only the
sizes are smaller (the ``demo`` preset: 300 updates; ``--tiny``: 16 episodes per task
and the ``tiny`` preset for 10 updates, for the test suite). A killed demo started again resumes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console

from hissd.behavior.families import DEFAULT_FAMILY
from hissd.data.cards import data_levels_or_none
from hissd.envs.task_sets import get_task_set
from hissd.experiments.grid import make_grid
from hissd.experiments.report import (
    aggregate,
    data_scores,
    data_versions,
    per_task_table,
    write_report,
)
from hissd.experiments.sweep import ensure_datasets, run_sweep
from hissd.runs import load_runs


@dataclass(frozen=True)
class DemoSettings:
    methods: tuple[str, ...] = ("hissd", "bc-t")
    task_set: str = "marine-hard"
    quality: str = "expert"
    seed: int = 0
    preset: str = "demo"
    episodes: int = 1000  # per source task; the demo preset draws 8 x 300 of them
    overrides: tuple[str, ...] = ()
    reps: int = 2_000  # bootstrap replications of the report's intervals
    compile: str = "optimized"  # how collection compiles (training: the preset's)


DEMO = DemoSettings()
TINY = DemoSettings(preset="tiny", episodes=16, overrides=("updates=10", "eval_episodes=4"),
                    reps=200, compile="fast")


def run_demo(out: str | Path, tiny: bool = False, console=None,
             family: str = DEFAULT_FAMILY) -> dict[str, Path]:  # fmt: skip
    """Run the demo into ``out`` (data, runs, report) on the data of the behaviour
    ``family``'s policies; return the report's paths."""
    settings = TINY if tiny else DEMO
    console = console or Console(stderr=True)
    out = Path(out)
    data_dir, results = out / "data", out / "runs"
    task_set = get_task_set(settings.task_set)
    specs = make_grid(settings.methods, [settings.task_set], [settings.quality],
                      [settings.seed], settings.preset, settings.overrides)  # fmt: skip
    console.print(f"[bold]hissd demo[/bold]{' --tiny' if tiny else ''}: "
                  f"{', '.join(settings.methods)} on {settings.task_set} {settings.quality} data "
                  f"({settings.episodes} episodes per source task), preset "
                  f"{settings.preset!r}, seed {settings.seed}; output in {out}")  # fmt: skip
    started = time.perf_counter()
    elapsed = lambda: f"[{time.perf_counter() - started:.0f} s]"
    console.print(f"1/3 collecting the source datasets from behavior_policies/{family}/ "
                  f"{elapsed()}")  # fmt: skip
    ensure_datasets(specs, str(data_dir), episodes=settings.episodes, console=console,
                    compile_mode=settings.compile, family=family)  # fmt: skip
    console.print(f"2/3 training and evaluating on every source and unseen task {elapsed()}")
    run_sweep(specs, results, str(data_dir),
              sweep_info={"demo": "tiny" if tiny else "demo", "family": family})
    console.print(f"3/3 writing the report {elapsed()}")
    runs = [r for r in load_runs(results) if r.method in settings.methods]
    # the collected data's cards: the report sets each source task beside its data
    levels = data_levels_or_none([data_dir], console.print)
    paths = write_report(runs, out, reps=settings.reps, levels=levels)
    scores = data_scores(data_versions(runs), levels, task_set)
    table = per_task_table(aggregate(runs, task_set, "final"), task_set, scores)
    print(f"\nFinal greedy win rate (%), {settings.task_set} {settings.quality}, "
          f"seed {settings.seed}, {len(task_set.tasks)} tasks:\n\n{table}")  # fmt: skip
    console.print(f"report: {paths['markdown']} (with curves and marl_eval.json beside it) "
                  f"{elapsed()}")
    return paths
