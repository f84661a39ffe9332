"""Time per multi-task update and peak memory (RSS) of an offline method at a given shape.

    python benchmarks/hissd_update.py                    # reference shapes, see below
    python benchmarks/hissd_update.py --episodes 8 --preset paper microbatches=4
    python benchmarks/hissd_update.py --method bc-t --preset small --data data --episodes 8
    python benchmarks/hissd_update.py --preset small --data data/independent \
        --task-set stalker-zealot --episodes 8 microbatches=4

Reference shapes (the authors' code on this 2-core machine: 65 s and 18 GB per update at
32 episodes per task, 13.4 s and 4.2 GB at 8): paper widths, Marine-Hard source tasks,
episodes at full SMAC length T = 61, 71 and 141 for 3m, 5m_vs_6m and 9m_vs_10m. Each
task runs at its own sizes (agents, enemies, horizon), as the trainer does. Each shape
runs in a fresh process so that its peak RSS is its own; ``key=value`` arguments override
the method config (e.g. ``remat=false``). Observations are random, so every entity
is visible (the dense worst case for attention masks; the compute is the same).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

SOURCE = {"3m": 61, "5m_vs_6m": 71, "9m_vs_10m": 141}


def synthetic(spec, episodes: int, length: int, seed: int):
    import numpy as np

    from hissd.data import EpisodeData

    rng = np.random.default_rng(seed)
    n, t, k = episodes, length, spec.num_allies
    filled = np.zeros((n, t, 1), np.int64)
    filled[:, : t - 1] = 1
    avail = np.ones((n, t, k, spec.num_actions), np.int32)
    return EpisodeData(
        obs=rng.uniform(0.05, 1.0, (n, t, k, spec.obs_size)).astype(np.float32),
        state=rng.uniform(0.05, 1.0, (n, t, spec.state_size)).astype(np.float32),
        actions=rng.integers(0, spec.num_actions, (n, t, k, 1)) * filled[..., None],
        avail_actions=avail, reward=(rng.uniform(0, 0.1, (n, t, 1)) * filled).astype(np.float32),
        terminated=np.zeros((n, t, 1), np.uint8), filled=filled, won=np.zeros(n, bool),
        episode_return=(rng.uniform(0, 0.1, (n, t)) * filled[..., 0]).sum(1).astype(np.float32),
        episode_length=np.full(n, t - 1, np.int32),
    )  # fmt: skip


def synthetic_sampler(tasks, episodes: int, horizon: int):
    """A multi-task sampler over synthetic episodes of ``tasks``, all ``horizon`` long, that
    holds as many episodes per task as it draws."""
    from hissd.data.sampler import MultiTaskSampler
    from hissd.envs import get_map

    datasets = [(get_map(m), synthetic(get_map(m), episodes, horizon, i))
                for i, m in enumerate(tasks)]  # fmt: skip
    return MultiTaskSampler(datasets, episodes)


def time_updates(step, state, data, key, updates: int) -> tuple[float, float]:
    """``(seconds of the first call, which compiles; median seconds of the next updates)``
    of a jitted ``step(state, data, key, i)``."""
    import jax

    start = time.perf_counter()
    state, metrics = step(state, data, key, 0)
    jax.block_until_ready(metrics)
    compile_s = time.perf_counter() - start
    times = []
    for i in range(1, updates + 1):
        start = time.perf_counter()
        state, metrics = step(state, data, key, i)
        jax.block_until_ready(metrics)
        times.append(time.perf_counter() - start)
    return compile_s, sorted(times)[len(times) // 2]


def run_one(method_name: str, preset: str, episodes: int, updates: int, overrides: list[str],
            data_dir: str | None, quality: str, task_set: str = "marine-hard") -> dict:  # fmt: skip
    import jax

    from hissd.data.sampler import MultiTaskSampler
    from hissd.envs import get_map, get_task_set
    from hissd.io import peak_memory_gb
    from hissd.methods import build
    from hissd.training import compiled_programs

    method, _ = build(method_name, preset, overrides)
    if data_dir:  # the collected datasets of the task set's source tasks
        from hissd.data import dataset_path, read_dataset

        datasets = [(get_map(m), read_dataset(dataset_path(data_dir, m, quality), get_map(m))[0])
                    for m in get_task_set(task_set).source]  # fmt: skip
    elif task_set != "marine-hard":
        raise SystemExit(f"--task-set {task_set}: synthetic episodes are Marine-Hard's "
                         "reference shapes; give --data for another task set")
    else:
        datasets = [(get_map(m), synthetic(get_map(m), episodes, t, i))
                    for i, (m, t) in enumerate(SOURCE.items())]  # fmt: skip
    # the sampler draws with replacement from the held episodes: hold as many as drawn
    sampler = MultiTaskSampler(datasets, episodes)
    key = jax.random.PRNGKey(0)
    state = method.init(key, sampler.sample_tasks(sampler.data, key))
    compile_s, seconds_per_update = time_updates(
        compiled_programs(method, sampler)[1], state, sampler.data, key, updates
    )
    return dict(
        method=method_name, preset=preset, episodes_per_task=episodes, task_set=task_set,
        overrides=" ".join(overrides), data=f"{data_dir}/{quality}" if data_dir else "synthetic",
        horizon="/".join(map(str, sampler.horizons)),
        compile_s=compile_s, seconds_per_update=seconds_per_update,
        peak_rss_gb=peak_memory_gb(),
    )  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", default="hissd")
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--data", help="dataset directory (default: synthetic episodes)")
    parser.add_argument("--quality", default="expert")
    parser.add_argument("--task-set", default="marine-hard",
                        help="the task set whose source tasks are trained (with --data)")
    parser.add_argument("--episodes", default="32,8", help="episodes per task, comma-separated")
    parser.add_argument("--updates", type=int, default=3)
    parser.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("overrides", nargs="*", metavar="key=value")
    args = parser.parse_args()
    if args.one:
        print(json.dumps(run_one(args.method, args.preset, int(args.episodes), args.updates,
                                 args.overrides, args.data, args.quality,
                                 args.task_set)))  # fmt: skip
        return
    import jax

    print(f"machine: {platform.machine()}, {os.cpu_count()} cpus, "
          f"jax {jax.__version__} on {jax.default_backend()}")  # fmt: skip
    print("| method | preset | overrides | data | episodes / task | horizons | compile s "
          "| s / update | peak RSS GB |\n|---|---|---|---|---|---|---|---|---|")  # fmt: skip
    for episodes in args.episodes.split(","):
        out = subprocess.run(
            [sys.executable, __file__, "--one", "--method", args.method, "--preset", args.preset,
             "--episodes", episodes, "--updates", str(args.updates), "--quality", args.quality,
             "--task-set", args.task_set,
             *(["--data", args.data] if args.data else []), *args.overrides],
            capture_output=True, text=True, check=True,
        )  # fmt: skip
        r = json.loads(out.stdout.strip().splitlines()[-1])
        data = r["data"] if r["task_set"] == "marine-hard" else f"{r['task_set']}: {r['data']}"
        print(f"| {r['method']} | {r['preset']} | {r['overrides'] or '-'} | {data} "
              f"| {r['episodes_per_task']} | "
              f"{r['horizon']} | "
              f"{r['compile_s']:.0f} | {r['seconds_per_update']:.1f} | "
              f"{r['peak_rss_gb']:.1f} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
