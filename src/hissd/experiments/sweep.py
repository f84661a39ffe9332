"""Grids of training runs: one results directory, a manifest, skip finished, resume the rest.

A sweep is the cross product methods x task sets x qualities x seeds at one preset. Each
run is ``hissd train`` in its own process, writing ``RESULTS/METHOD/SET/QUALITY/seedN``
(with ``train.log`` beside its records), always with ``--resume``: a run with a
``summary.json`` is skipped, a run with only a checkpoint continues from it, the others
start. ``RESULTS/manifest.json`` records the grid, every run's status, command, log,
wall time and exit status, and is rewritten (atomically) whenever a run starts or ends,
so a killed sweep can be read and restarted.

Where the runs execute:

- locally (default): one *lane* per CPU core, each lane a worker that takes the next run
  (seed by seed, the costliest of a seed first: :func:`start_order`) and pins its
  process to one core. Measured on 2 cores
  (``benchmarks/results/sweep_parallelism.md``): two pinned processes give more runs per
  hour than one process using both cores or two unpinned processes;
- on a Ray cluster (``ray_address``, the optional ``ray`` extra): each run is a Ray task
  that runs the same command on a worker. The results and data directories must be on a
  filesystem every worker sees (e.g. NFS); the manifest is written by the submitting
  process only. Ray runs its workers at niceness 15 unless the cluster was started with
  ``RAY_worker_niceness=0``; on machines shared with other work, start it so.

Nothing here trains anything itself; it only decides what to run and records what ran.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import platform
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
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
from hissd.io import provenance, write_json
from hissd.methods import METHODS, build, check_benchmark
from hissd.progress import progress_bar
from hissd.runs import (
    SUMMARY,
    checkpoint_record_path,
    config_differences,
    jsonable_config,
    last_step,
    read_checkpoint_record,
    run_status,
)
from hissd.training import config_defaults

MANIFEST = "manifest.json"
TRAIN_LOG = "train.log"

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


# ------------------------------------------------------------------------------ executors
Outcome = tuple[int, float]  # (exit status, wall seconds)


def _run_command(
    argv: list[str], log: Path, cores: set[int] | None, poll: Callable[[], None] | None = None,
    on_spawn: Callable[[int], None] | None = None,
) -> Outcome:  # fmt: skip
    """Run ``argv`` with stdout and stderr appended to ``log``, pinned to ``cores``; call
    ``on_spawn`` with its pid, and ``poll`` about once a second while it runs."""
    log.parent.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    started = time.perf_counter()
    with open(log, "ab") as out:
        out.write(f"$ {' '.join(argv)}\n".encode())
        out.flush()
        process = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, env=env)
        if cores is not None and hasattr(os, "sched_setaffinity"):
            # before the child's interpreter has started JAX's threads, which inherit it
            # (a preexec_fn would fork a multithreaded parent)
            os.sched_setaffinity(process.pid, cores)
        if on_spawn is not None:
            on_spawn(process.pid)
        try:
            while process.poll() is None:
                time.sleep(1.0)
                if poll is not None:
                    poll()
        finally:
            if process.poll() is None:  # the sweep itself is being stopped
                process.kill()
                process.wait()
    return process.returncode, time.perf_counter() - started


def _set_process_affinity(pid: int, cores: set[int]) -> None:
    """Pin every thread of a running process (``sched_setaffinity`` of a pid sets only its
    main thread's; threads started later inherit the thread that starts them)."""
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:  # finished meanwhile, or no /proc
        tids = [str(pid)]
    for tid in tids:
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            os.sched_setaffinity(int(tid), cores)


class _CoreLending:
    """Lend the cores of lanes that ran out of work to the runs still going. Their
    compilations use them (the trainer compiles its evaluators in one thread per core it
    may use); XLA's compute thread pool keeps the size it started with."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._running: dict[int, set[int]] = {}
        self._idle: set[int] = set()

    def started(self, pid: int, cores: set[int]) -> None:
        with self._lock:
            self._running[pid] = cores

    def finished(self, pid: int) -> None:
        with self._lock:
            self._running.pop(pid, None)

    def lend(self, cores: set[int]) -> None:
        with self._lock:
            self._idle |= cores
            for pid, own in self._running.items():
                _set_process_affinity(pid, own | self._idle)


Job = tuple[RunSpec, list[str], Path]
Report = Callable[[RunSpec, str, dict[str, Any]], None]


def start_order(jobs: Sequence[Job]) -> list[Job]:
    """The order runs start in: seed by seed (each task set, quality and seed in the
    grid's order), the costliest first within a seed. A sweep stopped part-way then leaves
    whole seeds, every method at the same seeds, rather than the costliest method at every
    seed and the cheapest at none; and each seed's last runs are its cheapest, so a lane
    going on to the next seed waits for little."""
    blocks: dict[tuple[str, str, int], int] = {}
    for spec, _, _ in jobs:
        blocks.setdefault((spec.task_set, spec.quality, spec.seed), len(blocks))
    return sorted(jobs, key=lambda j: (blocks[(j[0].task_set, j[0].quality, j[0].seed)],
                                       -j[0].cost))  # fmt: skip


def _run_local(jobs: list[Job], lanes: int, report: Report) -> None:
    """Lanes take jobs in :func:`start_order`; lane i is pinned to core i (when there are at
    least as many cores as lanes), and lends it to the runs still going once no job is
    left for it."""
    todo: queue.Queue[Job] = queue.Queue()
    for job in start_order(jobs):
        todo.put(job)
    cores = available_cores()
    pinned = len(cores) >= lanes > 1
    lending = _CoreLending()

    def lane(index: int) -> None:
        core = {cores[index]} if pinned else None
        while True:
            try:
                spec, argv, log = todo.get_nowait()
            except queue.Empty:
                if core is not None:
                    lending.lend(core)
                return
            worker = f"local core {cores[index]}" if pinned else "local"
            report(spec, "running", {"started": time.time(), "worker": worker})
            pids: list[int] = []

            def spawned(pid: int, core=core, pids=pids) -> None:
                pids.append(pid)
                if core is not None:
                    lending.started(pid, core)

            code, wall = _run_command(argv, log, core,
                                      lambda spec=spec: report(spec, "progress", {}),
                                      spawned)  # fmt: skip
            for pid in pids:
                lending.finished(pid)
            report(spec, "finished" if code == 0 else "failed",
                   {"returncode": code, "wall_s": wall})  # fmt: skip

    threads = [threading.Thread(target=lane, args=(i,), daemon=True) for i in range(lanes)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()


def _run_ray(jobs: list[Job], address: str, report: Report, cwd: Path) -> None:
    """Each job is a Ray task (one CPU) running the same command on some worker."""
    try:
        import ray
    except ImportError:
        raise SweepError("--ray needs the optional extra: pip install -e \".[ray]\"") from None
    if not ray.is_initialized():
        ray.init(address=address, log_to_driver=False)

    @ray.remote(num_cpus=1)
    def run_on_worker(argv: list[str], log: str) -> tuple[int, float, str]:
        os.chdir(cwd)
        code, wall = _run_command(argv, Path(log), None)
        return code, wall, platform.node()

    pending = {}
    for spec, argv, log in start_order(jobs):
        pending[run_on_worker.remote(argv, str(log))] = spec
        report(spec, "running", {"started": time.time(), "worker": f"ray {address}"})
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
        for spec in pending.values():
            report(spec, "progress", {})
        if not done:
            continue
        spec = pending.pop(done[0])
        try:
            code, wall, node = ray.get(done[0])
        except ray.exceptions.RayError as e:
            report(spec, "failed", {"returncode": -1, "worker": f"ray: {e}"})
            continue
        report(spec, "finished" if code == 0 else "failed",
               {"returncode": code, "wall_s": wall, "worker": f"ray node {node}"})  # fmt: skip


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
                                       argv)  # fmt: skip
        if status != "finished":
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
                        completed=last_step(results / spec.name), unit="updates",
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
        logs = ", ".join(str(results / r.log) for r in failed)
        raise SweepError(f"{len(failed)} of {len(specs)} runs failed; see {logs}")
    return read_manifest(results)
