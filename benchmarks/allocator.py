"""The same training run under each C allocator, side by side: speed, kernel time, page faults.

    taskset -c 0 python benchmarks/allocator.py                # HiSSD, Marine-Hard expert
    taskset -c 0 python benchmarks/allocator.py --updates 60 --rounds 2
    taskset -c 0 python benchmarks/allocator.py --method bc-t --task-set stalker-zealot

Each setting runs ``hissd train`` (the ``small`` preset, the collected data, one final
evaluation of one episode per source task) in a fresh process, one after another and in
turn (``--rounds``), so that each meets the same machine:

- ``system``: the C library's allocator (glibc on Linux);
- ``jemalloc, purging``: jemalloc with its default settings, which return freed pages to
  the kernel after 10 s;
- ``jemalloc, keeping pages``: what a sweep's runs use where jemalloc is installed
  (:mod:`hissd.allocator`).

Per run: the median and mean seconds per ``log_every`` updates from the run's own
``metrics.jsonl`` (the first interval, which compiles, left out), and over the whole
process (compilation and the evaluation included) user and kernel CPU seconds, minor page
faults and peak RSS; and whether its final checkpoint is byte for byte the first
setting's (an allocator must change no number). Needs jemalloc's shared library
(``apt install libjemalloc2``).
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hissd.allocator import KEEP_PAGES, find_jemalloc

SETTINGS = ("system", "jemalloc, purging", "jemalloc, keeping pages")


def environment(setting: str, library: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "MALLOC_CONF")}
    env["HISSD_ALLOCATOR"] = "system"  # the child starts no runs of its own
    if setting != "system":
        env["LD_PRELOAD"] = library
        env["MALLOC_CONF"] = KEEP_PAGES if setting.endswith("keeping pages") else ""
    return env


def interval_seconds(metrics: Path) -> list[float]:
    """Seconds between successive log lines of a run, the first (compiling) one left out."""
    walls = [json.loads(line)["wall_s"] for line in metrics.read_text().splitlines()]
    return [b - a for a, b in itertools.pairwise(walls[1:])]


def run_one(setting: str, library: str, args: argparse.Namespace, out: Path) -> dict:
    command = [sys.executable, "-m", "hissd", "train", "--method", args.method,
               "--task-set", args.task_set, "--quality", args.quality, "--config", "small",
               "--out", str(out), f"updates={args.updates}", f"checkpoint_every={args.updates}",
               "eval_episodes=1", "eval_tasks=source", "log_every=10"]  # fmt: skip
    if args.data:
        command.append(f"data_dir={args.data}")
    log = out.with_suffix(".log")  # a file, not a pipe: the progress bar never blocks
    started = time.perf_counter()
    with open(log, "wb") as output:
        process = subprocess.Popen(command, env=environment(setting, library),
                                   stdout=output, stderr=subprocess.STDOUT)  # fmt: skip
        _, status, usage = os.wait4(process.pid, 0)
    wall = time.perf_counter() - started
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{setting}: hissd train failed: {log.read_text()[-2000:]}")
    intervals = interval_seconds(out / "metrics.jsonl")
    checkpoint = hashlib.sha256((out / "checkpoint.msgpack").read_bytes()).hexdigest()
    return dict(
        setting=setting, wall_s=wall, user_s=usage.ru_utime, sys_s=usage.ru_stime,
        minor_faults=usage.ru_minflt, peak_rss_gb=usage.ru_maxrss / 2**20,
        median_s_per_10=statistics.median(intervals), mean_s_per_10=statistics.fmean(intervals),
        checkpoint_sha256=checkpoint,
    )  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", default="hissd")
    parser.add_argument("--task-set", default="marine-hard")
    parser.add_argument("--quality", default="expert")
    parser.add_argument("--data", help="dataset directory (default: the trainer's)")
    parser.add_argument("--updates", type=int, default=60)
    parser.add_argument("--rounds", type=int, default=1, help="times each setting runs")
    args = parser.parse_args()
    library = find_jemalloc()
    if library is None:
        raise SystemExit("no jemalloc shared library found (apt install libjemalloc2)")
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    print(f"machine: {platform.machine()}, {os.cpu_count()} cpus, cores {cores}; "
          f"{args.method} on {args.task_set} {args.quality}, small preset, {args.updates} "
          f"updates; jemalloc {library}", flush=True)  # fmt: skip
    print("| setting | round | s / 10 updates, median | mean | process wall s | user s "
          "| kernel s | minor faults | peak RSS GB | checkpoint as the first |\n"
          "|---|---|---|---|---|---|---|---|---|---|", flush=True)  # fmt: skip
    first = None
    with tempfile.TemporaryDirectory() as tmp:
        for round_ in range(args.rounds):
            for index, setting in enumerate(SETTINGS):
                r = run_one(setting, library, args, Path(tmp) / f"{round_}-{index}")
                first = first or r["checkpoint_sha256"]
                same = "yes" if r["checkpoint_sha256"] == first else "**no**"
                print(f"| {setting} | {round_} | {r['median_s_per_10']:.1f} "
                      f"| {r['mean_s_per_10']:.1f} | {r['wall_s']:.0f} | {r['user_s']:.0f} "
                      f"| {r['sys_s']:.0f} | {r['minor_faults']:,} | {r['peak_rss_gb']:.1f} "
                      f"| {same} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
