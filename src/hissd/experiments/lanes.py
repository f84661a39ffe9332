"""A sweep's lanes: the workers that execute its runs, each run's command in its own process.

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

Each lane appends a run's output to its ``train.log`` and reports when the run starts,
while it runs and when it ends; :mod:`hissd.experiments.sweep` records what they report.
"""

from __future__ import annotations

import contextlib
import os
import platform
import queue
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from hissd.allocator import run_environment
from hissd.cores import available_cores
from hissd.errors import HissdError
from hissd.experiments.grid import RunSpec, SweepError
from hissd.locks import PARENT_ENV

Outcome = tuple[int, float]  # (exit status, wall seconds)


def _run_command(
    argv: list[str], log: Path, cores: set[int] | None, poll: Callable[[], None] | None = None,
    on_spawn: Callable[[int], None] | None = None,
) -> Outcome:  # fmt: skip
    """Run ``argv`` with stdout and stderr appended to ``log``, pinned to ``cores``; call
    ``on_spawn`` with its pid, and ``poll`` about once a second while it runs."""
    log.parent.mkdir(parents=True, exist_ok=True)
    # the run dies with this process (hissd.locks.die_with_parent): a sweep killed and
    # started again finds none of its runs still training
    env = run_environment({**os.environ, "PYTHONUNBUFFERED": "1", PARENT_ENV: str(os.getpid())})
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


def failure(code: int, log: Path) -> dict[str, str]:
    """``{"error": line}`` of a run that failed: the last ``hissd: error:`` line of its
    log (the trainer's one-line reason), else its exit status; ``{}`` for a run that
    finished."""
    if code == 0:
        return {}
    try:
        lines = Path(log).read_text(errors="replace").splitlines()
    except OSError:
        lines = []
    errors = [line.removeprefix(ERROR_PREFIX) for line in lines if line.startswith(ERROR_PREFIX)]
    killed = f"killed by signal {-code}" if code < 0 else f"exit status {code}"
    return {"error": errors[-1] if errors else f"{killed}, see {log}"}


ERROR_PREFIX = "hissd: error: "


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
                   {"returncode": code, "wall_s": wall, **failure(code, log)})  # fmt: skip

    errors: list[HissdError] = []

    def guarded(index: int) -> None:
        # a lane that cannot record (a full disk under the manifest) stops the sweep with
        # its one line, in the main thread, once the runs under way have ended: no new
        # run starts
        try:
            lane(index)
        except HissdError as error:
            errors.append(error)
            with contextlib.suppress(queue.Empty):
                while True:
                    todo.get_nowait()

    threads = [threading.Thread(target=guarded, args=(i,), daemon=True) for i in range(lanes)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    if errors:
        raise errors[0]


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
               {"returncode": code, "wall_s": wall, "worker": f"ray node {node}",
                **failure(code, log)})  # fmt: skip
