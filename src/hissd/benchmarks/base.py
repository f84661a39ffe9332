"""What a benchmark is to the rest of the package: the one interface behind which SMAX
(SMAC's data included, as one of its observation layouts) and MaMuJoCo differ.

The trainer, the CLI, sweeps, reports and the dataset catalogue ask a task set's
benchmark (:func:`hissd.benchmarks.benchmark_of`) for what differs — its tasks, dataset
qualities and reader, sampler, evaluator, policy templates, score — and never test which
benchmark it is. Adding one (e.g. MPE or SMACv2) is a new module implementing
:class:`Benchmark` and a line in :data:`hissd.benchmarks.BENCHMARKS`
(docs/extending.md says what else, file by file).
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import h5py
from rich.table import Table

from hissd.data.h5files import open_hdf5

if TYPE_CHECKING:
    from hissd.envs.task_sets import TaskSet
    from hissd.evaluation import EvalResult
    from hissd.methods.base import Method
    from hissd.training import Sampler, TrainConfig

# (task spec, episodes) per task: one benchmark's datasets, as its reader returns them
Datasets = Sequence[tuple[Any, Any]]


@dataclass(frozen=True)
class Score:
    """A benchmark's headline score: its name in tables and figures, the factor it is
    shown at (win rates in percent) and whether episodes are won at all."""

    name: str  # "win rate", "average return"
    scale: float = 1.0  # shown as scale * score
    unit: str = ""  # "%" where scale is 100
    has_win: bool = False  # tables show a win-rate column only where episodes are won

    @property
    def label(self) -> str:
        """The name with its unit, for axis and column titles: ``win rate (%)``."""
        return f"{self.name} ({self.unit})" if self.unit else self.name


class TaskEvaluator(Protocol):
    """``evaluate(params) -> {task: EvalResult}``: the policy with ``params`` on every task
    the run evaluates (the evaluator holds the policy, tasks, episodes and seed)."""

    def __call__(self, params: Any) -> dict[str, EvalResult]: ...


class Benchmark(ABC):
    """One benchmark: its task kind and layouts, dataset qualities and formats, reader,
    sampler, evaluator, policy templates and score."""

    name: ClassVar[str]  # the value of TaskSet.benchmark and of a method's ``benchmark``
    title: ClassVar[str]  # what the task tables call it
    layouts: ClassVar[tuple[str, ...]]  # observation layouts of its data (hissd.layouts)
    qualities: ClassVar[tuple[str, ...]]  # dataset qualities it has
    data_formats: ClassVar[tuple[str, ...]]  # hissd.data.catalog.DATA_FORMATS it reads
    score: ClassVar[Score]
    # whether `hissd data collect` may make a missing dataset during a sweep
    collects_in_sweeps: ClassVar[bool]
    # the observation layout a run's policy acts in when evaluated here (run records)
    acting_layout: ClassVar[str]

    @abstractmethod
    def task(self, name: str) -> Any:
        """The spec of one of its tasks; an unknown name is a one-line error."""

    @abstractmethod
    def is_task(self, name: str) -> bool:
        """Whether ``name`` is one of its tasks."""

    # the columns of `hissd tasks` after each task's name and split (its sizes), and those
    # of them that hold words (left-justified; numbers are right-justified)
    task_columns: ClassVar[tuple[str, ...]]
    text_columns: ClassVar[frozenset[str]] = frozenset()
    task_noun: ClassVar[str] = "task"  # what its tasks are called: SMAX's are maps

    @abstractmethod
    def task_row(self, name: str) -> Sequence[str]:
        """The :attr:`task_columns` of task ``name``, as text."""

    def tasks_table(self, task_set: TaskSet) -> Table:
        """The task set's tasks and sizes, as ``hissd tasks`` prints them."""
        table = Table(title=f"task set {task_set.name} ({self.title})", title_justify="left")
        # the names are what a user copies: never cut, whatever the terminal's width
        table.add_column(self.task_noun, no_wrap=True, min_width=len(max(task_set.tasks, key=len)))
        table.add_column("split")
        for column in self.task_columns:
            table.add_column(column, justify="left" if column in self.text_columns else "right")
        for name in task_set.tasks:
            split = "source" if task_set.is_source(name) else "unseen"
            table.add_row(name, split, *self.task_row(name))
        return table

    @abstractmethod
    def load_datasets(
        self, task_set: TaskSet, quality: str, data_dir: str | os.PathLike[str],
        data_format: str = "hissd", tasks: Sequence[str] = (),
    ) -> tuple[list[tuple[Any, Any]], dict[str, str]]:
        """``(task spec, episodes)`` of every task of ``tasks`` (default: the set's source
        tasks), each read strictly against its task, and each task's verified sha256."""

    # the arrays of one of its datasets and their shapes (the checksum covers them)
    dataset_fields: ClassVar[dict[str, tuple]]

    def read_dataset(self, path: str | os.PathLike[str], spec: Any = None,
                     verify: bool = True) -> tuple[Any, Any]:  # fmt: skip
        """``(episodes, DatasetInfo)`` of one of its dataset files, read strictly (against
        ``spec``, default the file's own task) and its checksum verified (``verify``)."""
        path = Path(path)
        with open_hdf5(path) as handle:
            return self.read_open(handle, path, spec, verify)

    @abstractmethod
    def read_open(self, handle: h5py.File, path: Path, spec: Any = None,
                  verify: bool = True) -> tuple[Any, Any]:  # fmt: skip
        """:meth:`read_dataset` of ``path``, already open as ``handle`` (one open per
        file, also for :func:`hissd.benchmarks.read_dataset`, which opens it to see its
        layout)."""

    @abstractmethod
    def make_sampler(self, datasets: Datasets, batch_per_task: int) -> Sampler:
        """The sampler the trainer draws multi-task batches with."""

    @abstractmethod
    def make_evaluator(
        self, method: Method, tasks: Sequence[str], config: TrainConfig
    ) -> TaskEvaluator:
        """The evaluator of a run's policy on ``tasks``."""

    @abstractmethod
    def collect(
        self, task_set: TaskSet, tasks: Sequence[str], quality: str, out: str, *,
        family: str, policies: str | None, episodes: int | None, seed: int,
        episode_limit: int | None = None,
    ) -> Iterator[Path]:  # fmt: skip
        """Collect the datasets of ``tasks`` at ``quality`` (``"all"``: every quality its
        behaviour policies make) into ``out``, yielding each file as it is written.
        ``policies`` (default: the committed ones; SMAX: the behaviour ``family``'s),
        ``episodes`` (default: the benchmark's), ``episode_limit`` (default: the task's)."""

    @abstractmethod
    def default_data_dir(self, family: str) -> str:
        """Where its datasets go when a command is given no directory."""

    # the policies `hissd evaluate --policy NAME` plays without a checkpoint
    reference_policies: ClassVar[tuple[str, ...]]

    @abstractmethod
    def evaluate(
        self, policy: Any, params: Any, tasks: Sequence[str], episodes: int, seed: int,
        episode_limit: int | None = None, greedy: bool = True, progress: bool = True,
    ) -> dict[str, EvalResult]:  # fmt: skip
        """Episodes of a trained ``policy`` with ``params`` on every task, with a progress
        bar unless ``progress`` is false (a caller with a bar of its own): greedy (the
        paper's protocol) where the policy has a greedy mode, or with each action sampled
        from the policy (``greedy=False``, as behaviour data are played); a benchmark whose
        policies have no sampling mode refuses that in one line."""

    @abstractmethod
    def evaluate_reference(
        self, name: str, tasks: Sequence[str], episodes: int, seed: int,
        episode_limit: int | None = None,
    ) -> dict[str, EvalResult]:  # fmt: skip
        """Episodes of the reference policy ``name`` (:attr:`reference_policies`)."""

    @abstractmethod
    def train_behavior(self, task: str, out: str | None, *, seed: int, steps: int,
                       init_from: str | None, target: float | None, overrides: Sequence[str],
                       resume: bool, learner: str = "ppo") -> str:  # fmt: skip
        """Train a behaviour policy (a data maker) on one task into ``out`` (default
        ``runs/behavior/...``), resuming it if asked; returns the one-line summary."""

    @abstractmethod
    def export_behavior(self, run: Path, out: str | None, *, family: str,
                        options: dict[str, Any]) -> str:  # fmt: skip
        """Choose a behaviour run's expert and medium and copy them into the committed
        policies (default: the benchmark's place for them, SMAX: the ``family``'s);
        ``options`` are the export's own (``hissd behavior export --help``); returns the
        one-line summary."""

    @abstractmethod
    def example_batch(self, task_names: Sequence[str], layout: str) -> Any:
        """Zero batches with the tasks' shapes, from which a method's state template is
        built (loading a checkpoint), for data in ``layout``."""

    def evaluation_refusal(self, layout: str) -> str | None:
        """Why a policy trained on data in ``layout`` cannot be evaluated here, or None."""
        return None

    def collect_hint(self, task_set: str, task: str, quality: str, family: str,
                     data_dir: str) -> str:  # fmt: skip
        """The command that makes a missing dataset."""
        return (f"`hissd data collect --task-set {task_set} --maps {task} --quality {quality} "
                f"--out {data_dir}`")  # fmt: skip

    def marl_eval_metrics(self, recorded: dict | None, score: float) -> dict[str, list[float]]:
        """One evaluation's metric lists for marl-eval: per episode where the run recorded
        them, else the run's mean."""
        if self.score.has_win:
            if recorded:
                return {"win_rate": recorded["won"], "return": recorded["return"]}
            return {"win_rate": [score]}
        return {"return": recorded["return"] if recorded else [score]}
