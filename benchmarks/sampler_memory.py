"""Resident memory of a training run's data: the host episodes, the sampler's device copy,
and what is left once the trainer drops the host copy (``hissd train`` loads the data
itself, so nothing else holds it).

    python benchmarks/sampler_memory.py [--task-set marine-hard] [--quality expert]

Linux only (reads /proc/self/statm). Results: benchmarks/results/sampler_memory.md.
"""

from __future__ import annotations

import argparse
import gc
import time


def rss_gb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task-set", default="marine-hard")
    parser.add_argument("--quality", default="expert")
    parser.add_argument("--data", default="data")
    parser.add_argument("--batch-per-task", type=int, default=8)
    args = parser.parse_args()

    import jax

    from hissd.benchmarks import load_training_datasets
    from hissd.training import make_sampler

    start = rss_gb()
    t = time.perf_counter()
    datasets = load_training_datasets(args.task_set, args.quality, args.data, "hissd", [])
    loaded = rss_gb()
    host = sum(a.nbytes for _, d in datasets for a in (d.obs, d.state, d.actions,
               d.avail_actions, d.reward, d.terminated, d.filled)) / 1e9  # fmt: skip
    sampler = make_sampler(datasets, args.batch_per_task)
    jax.block_until_ready(sampler.data)
    with_sampler = rss_gb()
    device = sum(x.nbytes for x in jax.tree.leaves(sampler.data)) / 1e9
    del datasets
    gc.collect()
    dropped = rss_gb()
    print(f"| {args.task_set} {args.quality} | {host:.2f} | {device:.2f} | {loaded - start:.2f} "
          f"| {with_sampler - start:.2f} | {dropped - start:.2f} | "
          f"{time.perf_counter() - t:.0f} s |")


if __name__ == "__main__":
    main()
