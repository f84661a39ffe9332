"""A sweep's grid: the runs it is made of (:class:`RunSpec`, one ``hissd train`` each) and
:func:`make_grid`, the cross product methods x task sets x qualities x seeds at one
preset, checked before anything runs; and :class:`SweepError`, what a sweep raises.

:mod:`hissd.experiments.sweep` runs a grid and records it; :mod:`hissd.experiments.lanes`
executes its runs.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from hissd.benchmarks import benchmark_of
from hissd.errors import HissdError
from hissd.methods import METHODS, build, check_benchmark


class SweepError(HissdError):
    """A sweep that cannot start, or runs that failed."""


@dataclass(frozen=True)
class RunSpec:
    """One training run of a sweep."""

    method: str
    task_set: str
    quality: str
    seed: int
    preset: str = "small"
    overrides: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        """The run's directory relative to the results directory."""
        return f"{self.method}/{self.task_set}/{self.quality}/seed{self.seed}"

    @property
    def cost(self) -> float:
        """The method's relative update cost (the registry's), to start the costliest first."""
        entry = METHODS.get(self.method)
        return entry.relative_cost if entry is not None else 1.0

    def train_argv(self, run_dir: Path, data_dir: str) -> list[str]:
        """The ``hissd train`` command of this run (the interpreter running the sweep)."""
        return [
            sys.executable, "-m", "hissd", "train", "--method", self.method,
            "--task-set", self.task_set, "--quality", self.quality, "--seed", str(self.seed),
            "--config", self.preset, "--out", str(run_dir), "--resume",
            f"data_dir={data_dir}", *self.overrides,
        ]  # fmt: skip


def make_grid(
    methods: Sequence[str],
    task_sets: Sequence[str],
    qualities: Sequence[str],
    seeds: Sequence[int],
    preset: str = "small",
    overrides: Sequence[str] = (),
) -> list[RunSpec]:
    """Every combination, checked: unknown methods, task sets, qualities and presets (and
    overrides that fit no config field), and a method on a task set of another benchmark
    (:func:`hissd.methods.check_benchmark`), raise before anything runs.

    Seed-major within each (task set, quality): every method's first seed, then every
    method's second, ... The lanes keep this order, the costliest run of a seed first
    (:func:`start_order`), so a sweep of HiSSD and its ablations stopped part-way leaves
    the same seeds of every variant: a table it can report."""
    for name in task_sets:
        known = benchmark_of(name).qualities
        for quality in qualities:
            if quality not in known:
                raise SweepError(f"unknown quality {quality!r} for {name}: expected one of "
                                 f"{', '.join(known)}")  # fmt: skip
    for method in methods:
        build(method, preset, overrides)
        for name in task_sets:
            check_benchmark(method, name)
    return [
        RunSpec(m, t, q, int(s), preset, tuple(overrides))
        for t in task_sets for q in qualities for s in seeds for m in methods
    ]  # fmt: skip
