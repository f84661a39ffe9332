"""Grids of training runs: one results directory, a manifest, skip finished, resume the rest.

A sweep is the cross product methods x task sets x qualities x seeds at one preset. Each
run is ``hissd train`` in its own process, writing ``RESULTS/METHOD/SET/QUALITY/seedN``
(with ``train.log`` beside its records), always with ``--resume``: a run with a
``summary.json`` is skipped, a run with only a checkpoint continues from it, the others
start. ``RESULTS/manifest.json`` records the grid, every run's status, command, log,
wall time and exit status, and is rewritten (atomically) whenever a run starts or ends,
so a killed sweep can be read and restarted.

Where the runs execute, on local lanes or a Ray cluster, is :mod:`hissd.experiments.lanes`;
the grid itself (:func:`~hissd.experiments.grid.make_grid`) is :mod:`hissd.experiments.grid`.

Nothing here trains anything itself; it only decides what to run and records what ran.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import threading
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hissd.behavior.collect import collect_quality
from hissd.behavior.families import DEFAULT_FAMILY, require_family_policies
from hissd.benchmarks import benchmark_of
from hissd.cores import available_cores
from hissd.data.catalog import dataset_path
from hissd.data.hdf5 import read_info
from hissd.envs import get_task_set
from hissd.errors import HissdError
from hissd.experiments.grid import RunSpec, SweepError
from hissd.experiments.lanes import Job, _run_local, _run_ray
from hissd.io import provenance, write_json
from hissd.locks import one_writer
from hissd.methods import build
from hissd.progress import progress_bar
from hissd.runs import (
    STOPPED,
    SUMMARY,
    checkpoint_record_path,
    config_differences,
    jsonable_config,
    last_step,
    read_checkpoint_record,
    read_json,
    resume_step,
    run_status,
)
from hissd.training import config_defaults

MANIFEST = "manifest.json"
TRAIN_LOG = "train.log"


def _check_finished_config(
    spec: RunSpec, run_dir: Path, method, train_config, data_dir: str | None = None
) -> None:
    """A finished run is reused only if it was trained with this spec's config (``method``
    and ``train_config`` are what the spec builds) and, where it recorded its data's
    sha256 (runs since the field), on the episodes that our files in ``data_dir`` hold
    now (their stored checksums: nothing is decoded)."""
    path = run_dir / SUMMARY
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise SweepError(f"{path}: unreadable run summary ({e})") from None
    want = {"method_config": jsonable_config(method.config),
            "train_config": jsonable_config(train_config)}  # fmt: skip
    defaults = config_defaults(method)
    for key, expected in want.items():
        # data_dir says where the data was read, not how the run was trained
        fields = config_differences(summary.get(key, {}), expected, defaults[key], ("data_dir",))
        if fields:
            raise SweepError(
                f"{path}: field {key!r} differs from this sweep's config ({', '.join(fields)}); "
                "use another results directory"
            )
    _check_recorded_data(path, summary, spec, train_config, data_dir, "the run trained",
                         "use another results directory, or remove the run to retrain it")


def _check_checkpoint_data(spec: RunSpec, run_dir: Path, train_config, data_dir: str) -> None:
    """An unfinished run resumes only on the episodes its checkpoint trained on (the
    trainer refuses the others): said before the sweep starts anything, not in the run's
    log after the other runs."""
    try:
        record = read_checkpoint_record(run_dir)
    except HissdError:
        return  # an unreadable checkpoint is the trainer's to report, with its own error
    _check_recorded_data(checkpoint_record_path(run_dir), record, spec, train_config, data_dir,
                         "its checkpoint trained", "remove the run to retrain it on these files")


def _set_aside(run_dir: Path, why: SweepError) -> str:
    """Move an unfinished run that cannot be finished on these files to
    ``<run_dir>.other-data[.N]`` (kept, never deleted) so that it starts over; returns
    its new status, ``pending``."""
    aside, n = run_dir.with_name(run_dir.name + ".other-data"), 1
    while aside.exists():
        aside, n = run_dir.with_name(f"{run_dir.name}.other-data.{n}"), n + 1
    run_dir.rename(aside)
    print(f"{why}: moved to {aside}; the run starts over", file=sys.stderr)
    return "pending"


def _check_recorded_data(path: Path, record: dict, spec: RunSpec, train_config,
                         data_dir: str | None, who: str, remedy: str) -> None:  # fmt: skip
    """Refuse ``record`` (a summary or checkpoint record at ``path``) when the sha256 it
    records of a task differs from the checksum its file in the data directory stores."""
    if any(o.startswith("data_dir=") for o in spec.overrides):  # the run's own, not the sweep's
        data_dir = train_config.data_dir
    if data_dir is None or train_config.data_format != "hissd":
        return
    changed = _changed_datasets(record.get("datasets") or {}, data_dir, spec.quality)
    if changed:
        raise SweepError(
            f"{path}: field 'datasets' differs from the files in {data_dir} (the sha256 of "
            f"{', '.join(changed)}: {who} on other episodes than they hold now); {remedy}"
        )


def _changed_datasets(recorded: dict[str, str], data_dir: str, quality: str) -> list[str]:
    """The tasks whose file in ``data_dir`` stores another checksum than ``recorded``
    (a task whose file is missing is not compared: the sweep collects it first)."""
    changed = []
    for task, checksum in sorted(recorded.items()):
        path = dataset_path(data_dir, task, quality)
        if path.exists() and read_info(path).checksum != checksum:
            changed.append(task)
    return changed


class RunsFailedError(SweepError):
    """Runs of a sweep failed (each had its turn; the others finished or are resumable):
    the reasons are in the manifest."""


@dataclass
class RunRecord:
    """What the manifest says about one run."""

    name: str
    method: str
    task_set: str
    quality: str
    seed: int
    status: str  # pending | partial | running | finished | failed
    log: str
    command: list[str] = dataclasses.field(default_factory=list)
    started: float | None = None
    wall_s: float | None = None
    returncode: int | None = None
    worker: str | None = None
    error: str | None = None  # a failed run's one-line reason


class Manifest:
    """``RESULTS/manifest.json``, rewritten atomically after every change (thread-safe)."""

    def __init__(self, results: Path, sweep: dict[str, Any], records: dict[str, RunRecord]):
        self.path = results / MANIFEST
        self.sweep = sweep
        self.records = records
        self._lock = threading.Lock()

    def update(self, name: str, **fields: Any) -> None:
        with self._lock:
            record = self.records[name]
            for key, value in fields.items():
                setattr(record, key, value)
            self.write()

    def write(self) -> None:
        counts: dict[str, int] = {}
        for record in self.records.values():
            counts[record.status] = counts.get(record.status, 0) + 1
        write_json(self.path, {
            "sweep": self.sweep,
            "counts": counts,
            "runs": [dataclasses.asdict(r) for r in self.records.values()],
            "provenance": provenance(),
        })  # fmt: skip


def read_manifest(results: str | Path) -> dict[str, Any]:
    path = Path(results) / MANIFEST
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise SweepError(f"{path}: cannot read the sweep manifest ({e})") from None


# ---------------------------------------------------------------------------------- sweep
def ensure_datasets(specs: Iterable[RunSpec], data_dir: str, policy_dir: str | Path | None = None,
                    episodes: int = 2000, collect: bool = True, console=None,
                    compile_mode: str = "optimized",
                    family: str = DEFAULT_FAMILY) -> None:  # fmt: skip
    """Collect the source datasets the runs need and that are not on disk yet (or fail with
    the command that would make them, when ``collect`` is False), from ``policy_dir``
    (default: the behaviour ``family``'s policies). A SMAX dataset on disk made by another
    family's policies is refused. Datasets of a benchmark that does not collect in sweeps
    (MaMuJoCo: its collector has its own sizes) are never collected here: a missing one
    fails."""
    needed = sorted({(task, spec.quality, spec.task_set) for spec in specs
                     for task in get_task_set(spec.task_set).source})  # fmt: skip
    for task, quality, set_name in needed:
        path = dataset_path(data_dir, task, quality)
        benchmark = benchmark_of(set_name)
        if path.exists():
            # files of policies in no family (MaMuJoCo's) record none
            made_by = read_info(path).behaviour_family if policy_dir is None else ""
            if made_by and made_by != family:
                raise SweepError(f"{path}: field 'behaviour_family' is {made_by!r}, expected "
                                 f"{family!r}; use --data with another directory or "
                                 f"--family {made_by}")  # fmt: skip
            continue
        if not (collect and benchmark.collects_in_sweeps):
            hint = benchmark.collect_hint(set_name, task, quality, family, data_dir)
            raise SweepError(f"{path}: missing; collect it with {hint}")
        policies = policy_dir or require_family_policies(family, [task])
        path = collect_quality(task, quality, data_dir, policies, episodes, 0,
                               compile_mode=compile_mode)  # fmt: skip
        if console is not None:
            console.print(f"collected {path}")


@one_writer("sweep", "results")
def run_sweep(
    specs: Sequence[RunSpec],
    results: str | Path,
    data_dir: str = "data",
    lanes: int | None = None,
    ray_address: str | None = None,
    progress: bool = True,
    sweep_info: dict[str, Any] | None = None,
    allow_other_data: bool = False,
) -> dict[str, Any]:
    """Run every spec that has not finished; return the manifest.

    ``allow_other_data`` keeps finished runs that trained on another version of a dataset
    than the files in ``data_dir`` (same task and quality, other episodes: collected on
    another machine, whose CPU rounds differently, or recollected); the manifest says it
    was allowed and the report which run trained on which episodes. Without it such a run
    is refused. An unfinished run whose checkpoint trained on other data cannot be finished
    on these files: it is refused before any run starts, or with ``allow_other_data`` moved
    aside (``<run>.other-data``) and started over.

    Raises:
        SweepError: a finished run trained with another config (or, unless
            ``allow_other_data``, on other data), a checkpoint on other data, or runs that
            failed (after every other run has had its turn).
    """
    results = Path(results)
    results.mkdir(parents=True, exist_ok=True)
    data_dir = str(Path(data_dir).resolve())
    lanes = lanes or len(available_cores())
    records: dict[str, RunRecord] = {}
    jobs: list[Job] = []
    updates: dict[str, int] = {}
    for spec in specs:
        run_dir = results / spec.name
        method, train_config = build(
            spec.method, spec.preset, spec.overrides,
            task_set=spec.task_set, quality=spec.quality, seed=spec.seed,
        )  # fmt: skip
        updates[spec.name] = train_config.updates
        status = run_status(run_dir)
        error = None
        if status == "stopped":  # at a non-finite value: it would stop there again
            status = "failed"
            error = read_json(run_dir / STOPPED, "record of a stopped run").get("message")
        if status == "finished":
            _check_finished_config(spec, run_dir, method, train_config,
                                   None if allow_other_data else data_dir)  # fmt: skip
        elif status == "partial":
            try:
                _check_checkpoint_data(spec, run_dir, train_config, data_dir)
            except SweepError as refused:
                if not allow_other_data:
                    raise
                status = _set_aside(run_dir, refused)
        argv = spec.train_argv(run_dir.resolve(), data_dir)
        log = run_dir / TRAIN_LOG
        records[spec.name] = RunRecord(spec.name, spec.method, spec.task_set, spec.quality,
                                       spec.seed, status, str(log.relative_to(results)),
                                       argv, error=error)  # fmt: skip
        if status not in ("finished", "failed"):
            jobs.append((spec, argv, log.resolve()))
    executor = f"ray {ray_address}" if ray_address else f"local, {lanes} lane(s), one core each"
    info = {**(sweep_info or {}), "executor": executor, "data_dir": data_dir}
    if allow_other_data:
        info["allow_other_data"] = True
    manifest = Manifest(results, info, records)
    manifest.write()

    with progress_bar(enabled=progress, unit="runs") as bar:
        job_id = bar.add_task(f"sweep {results}", total=len(specs),
                              completed=len(specs) - len(jobs))  # fmt: skip
        lock = threading.Lock()
        run_bars: dict[str, Any] = {}

        def report(spec: RunSpec, status: str, fields: dict[str, Any]) -> None:
            with lock:
                if status == "progress":
                    if spec.name in run_bars:
                        step = last_step(results / spec.name)
                        total = updates[spec.name]
                        label = "evaluating" if step >= total else "training"
                        bar.update(run_bars[spec.name], completed=step,
                                   description=f"  {spec.name} ({label})")  # fmt: skip
                    return
                manifest.update(spec.name, status=status, **fields)
                if status == "running" and spec.name not in run_bars:
                    run_bars[spec.name] = bar.add_task(
                        f"  {spec.name}", total=updates[spec.name],
                        # where it resumes: logs past its checkpoint are about to be cut
                        completed=resume_step(results / spec.name), unit="updates",
                    )  # fmt: skip
                if status in ("finished", "failed"):
                    if spec.name in run_bars:
                        bar.remove_task(run_bars.pop(spec.name))
                    bar.advance(job_id)
                    wall = fields.get("wall_s")
                    took = f" in {wall / 60:.1f} min" if wall else ""
                    bar.console.print(f"{status} {spec.name}{took}")

        if jobs:
            if ray_address:
                _run_ray(jobs, ray_address, report, Path.cwd())
            else:
                _run_local(jobs, lanes, report)
    failed = [r for r in records.values() if r.status == "failed"]
    if failed:
        first = failed[0].error or f"see {results / failed[0].log}"
        raise RunsFailedError(f"{len(failed)} of {len(specs)} runs failed (their reasons are in "
                         f"{results / MANIFEST}); {failed[0].name}: {first}")  # fmt: skip
    return read_manifest(results)
