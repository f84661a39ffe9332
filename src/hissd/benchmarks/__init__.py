"""The benchmarks and the questions everything else asks them (:class:`Benchmark`).

``benchmark_of(task_set)`` (or of a dataset's layout, :func:`benchmark_of_layout`) is the
one place a caller learns which benchmark it deals with; the trainer, the CLI, sweeps,
reports and the catalogue then call the benchmark and never test its name.

This package is the one place that knows every benchmark: ``src/hissd/benchmarks/`` is
the environments' side (SMAX, MaMuJoCo); the repository's ``benchmarks/`` folder holds
the speed measurements.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hissd.benchmarks.base import Benchmark, Datasets, Score, TaskEvaluator
from hissd.benchmarks.mamujoco import MAMUJOCO
from hissd.benchmarks.smax import SMAX
from hissd.config import ConfigError
from hissd.data.catalog import DATA_FORMATS
from hissd.data.errors import LayoutMismatchError
from hissd.data.h5files import ReadingErrors, open_hdf5
from hissd.data.info import DatasetInfo, attr_text
from hissd.envs.task_sets import TaskSet, get_task_set
from hissd.errors import HissdError
from hissd.layouts import PYMARL_LAYOUT

if TYPE_CHECKING:
    pass

BENCHMARKS: dict[str, Benchmark] = {b.name: b for b in (SMAX, MAMUJOCO)}


def get_benchmark(name: str) -> Benchmark:
    """The benchmark registered as ``name``; an unknown name is a one-line error."""
    if name not in BENCHMARKS:
        raise HissdError(f"unknown benchmark {name!r}: expected one of {', '.join(BENCHMARKS)}")
    return BENCHMARKS[name]


def benchmark_of(task_set: TaskSet | str) -> Benchmark:
    """The benchmark of a task set (or of a task set's name)."""
    if isinstance(task_set, str):
        task_set = get_task_set(task_set)
    return get_benchmark(task_set.benchmark)


def benchmark_of_layout(layout: str) -> Benchmark:
    """The benchmark whose data come in observation ``layout`` (:mod:`hissd.layouts`)."""
    for benchmark in BENCHMARKS.values():
        if layout in benchmark.layouts:
            return benchmark
    raise HissdError(f"unknown observation layout {layout!r}: expected one of "
                     f"{', '.join(x for b in BENCHMARKS.values() for x in b.layouts)}")  # fmt: skip


def benchmark_of_datasets(datasets: Datasets) -> Benchmark:
    """The benchmark of a run's ``(task spec, episodes)`` pairs (by the first's layout; the
    samplers refuse mixed layouts)."""
    return benchmark_of_layout(datasets[0][0].data_layout)


def benchmark_of_task(name: str) -> Benchmark | None:
    """The benchmark one of whose tasks is ``name``, or None."""
    return next((b for b in BENCHMARKS.values() if b.is_task(name)), None)


def read_dataset(
    path: str | os.PathLike[str], spec: Any = None, verify: bool = True
) -> tuple[Any, DatasetInfo]:
    """Any of our dataset files (or an authors' part file), read by the benchmark its
    layout belongs to (:meth:`Benchmark.read_dataset`): the one reader for a file of
    unknown kind, e.g. ``hissd data card PATH``.

    Raises:
        DatasetError: a missing, unreadable or corrupt file, or one of an unknown layout.
    """
    path = Path(path)
    with open_hdf5(path) as handle:
        with ReadingErrors(path):
            layout = attr_text(handle.attrs.get("layout", "")) or PYMARL_LAYOUT  # authors'
        try:
            benchmark = benchmark_of_layout(layout)
        except HissdError as error:
            raise LayoutMismatchError(path, "layout", str(error)) from None
        return benchmark.read_open(handle, path, spec, verify)


def score_display(task_set: TaskSet | str) -> tuple[float, str]:
    """``(scale, label)`` of a task set's scores in tables and figures, its benchmark's
    :class:`Score`: SMAX win rates in percent, MaMuJoCo average returns as they are."""
    score = benchmark_of(task_set).score
    return score.scale, score.label


def load_training_datasets_and_checksums(
    task_set: TaskSet | str,
    quality: str,
    data_dir: str | os.PathLike[str],
    data_format: str = "hissd",
    tasks: Sequence[str] = (),
) -> tuple[list[tuple[Any, Any]], dict[str, str]]:
    """``(task spec, episodes)`` of every task of ``tasks`` (default: the task set's source
    tasks) in ``data_format`` (:data:`~hissd.data.catalog.DATA_FORMATS`), each read
    strictly against its task by the task set's benchmark, and each task's sha256 over its
    decoded arrays (the checksum reading the file verified the arrays against), so that a
    caller recording which data it used need not hash them again.

    Raises:
        ConfigError: an unknown data format, or one the benchmark has no data in.
        DatasetError: naming the first missing or mismatched file (its subclasses).
    """
    if isinstance(task_set, str):
        task_set = get_task_set(task_set)
    benchmark = benchmark_of(task_set)
    if data_format not in DATA_FORMATS:
        raise ConfigError(f"field 'data_format' is {data_format!r}, expected one of "
                          f"{', '.join(DATA_FORMATS)}")  # fmt: skip
    if data_format not in benchmark.data_formats:
        raise ConfigError(f"field 'data_format' is {data_format!r}: {benchmark.title} data "
                          f"({task_set.name}) exist only in "
                          f"{', '.join(map(repr, benchmark.data_formats))}")  # fmt: skip
    return benchmark.load_datasets(task_set, quality, data_dir, data_format, tasks)


def load_training_datasets(
    task_set: TaskSet | str,
    quality: str,
    data_dir: str | os.PathLike[str],
    data_format: str = "hissd",
    tasks: Sequence[str] = (),
) -> list[tuple[Any, Any]]:
    """:func:`load_training_datasets_and_checksums` without the checksums."""
    return load_training_datasets_and_checksums(task_set, quality, data_dir, data_format,
                                                tasks)[0]  # fmt: skip


__all__ = [
    "BENCHMARKS", "Benchmark", "Score", "TaskEvaluator", "benchmark_of",
    "benchmark_of_datasets", "benchmark_of_layout", "benchmark_of_task", "get_benchmark",
    "load_training_datasets", "load_training_datasets_and_checksums", "read_dataset",
    "score_display",
]  # fmt: skip
