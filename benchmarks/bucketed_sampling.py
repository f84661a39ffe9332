"""Update time with the full horizon vs length buckets (``MultiTaskSampler.apply``).

    python benchmarks/bucketed_sampling.py                      # bc-t and hissd, small
    python benchmarks/bucketed_sampling.py --methods hissd --long 0.02 --updates 20

Data: synthetic medium-replay-like Marine-Hard source tasks (3m, 5m_vs_6m, 9m_vs_10m),
``--episodes`` per task, lengths uniform in 15..40 except a ``--long`` fraction that runs
into the 100-step limit, so each task's full horizon is 101. "full" runs every update at
those horizons (``buckets=1``, the trainer's step today); "bucketed" at the smallest of
the sampler's buckets holding the drawn batch. Both draw the same episodes (keys
``fold_in(key, i)`` as in training); seconds per update are the mean over ``--updates``
updates after the first (which compiles), so they include the mix of buckets drawn.
Each method and sampler runs in a fresh process.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

TASKS = ("3m", "5m_vs_6m", "9m_vs_10m")
RESULTS = Path(__file__).parent / "results" / "bucketed_sampling.md"


def medium_replay_like(spec, episodes: int, long: float, seed: int):
    from hissd.data import EpisodeData

    rng = np.random.default_rng(seed)
    lengths = rng.integers(15, 41, episodes)
    lengths[rng.random(episodes) < long] = 100
    n, t, k = episodes, 101, spec.num_allies
    steps = np.arange(t)[None, :]
    inside = steps < lengths[:, None]
    seen = (steps <= lengths[:, None]).astype(np.float32)
    reward = (rng.uniform(0, 0.1, (n, t)) * inside).astype(np.float32)
    return EpisodeData(
        obs=rng.uniform(0.05, 1, (n, t, k, spec.obs_size)).astype(np.float32)
        * seen[..., None, None],
        state=rng.uniform(0.05, 1, (n, t, spec.state_size)).astype(np.float32) * seen[..., None],
        actions=rng.integers(0, spec.num_actions, (n, t, k, 1)) * inside[..., None, None],
        avail_actions=np.ones((n, t, k, spec.num_actions), np.int32),
        reward=reward[..., None], terminated=np.zeros((n, t, 1), np.uint8),
        filled=inside[..., None], won=np.zeros(n, bool), episode_return=reward.sum(1),
        episode_length=lengths,
    )  # fmt: skip


def run_one(method_name: str, preset: str, buckets: int, episodes: int, long: float,
            updates: int) -> dict:  # fmt: skip
    import jax

    from hissd.data.sampler import MultiTaskSampler
    from hissd.envs import get_map
    from hissd.methods import build

    method, train = build(method_name, preset)
    datasets = [(get_map(m), medium_replay_like(get_map(m), episodes, long, i))
                for i, m in enumerate(TASKS)]  # fmt: skip
    sampler = MultiTaskSampler(datasets, train.batch_per_task, buckets=buckets)

    def step(state, data, key, i):  # sample_and_update's bucketed step
        sample_key, update_key = jax.random.split(jax.random.fold_in(key, i))
        return sampler.apply(method.update, state, data, sample_key, update_key)

    step = jax.jit(step)
    key = jax.random.PRNGKey(0)
    state = jax.jit(method.init)(key, sampler.sample_tasks(sampler.data, key))
    start = time.perf_counter()
    state, metrics = step(state, sampler.data, key, 0)
    jax.block_until_ready(metrics)
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    for i in range(1, updates + 1):
        state, metrics = step(state, sampler.data, key, i)
        jax.block_until_ready(metrics)
    seconds = (time.perf_counter() - start) / updates
    bucket = jax.jit(sampler.bucket)
    drawn = [int(bucket(sampler.data, jax.random.split(jax.random.fold_in(key, i))[0]))
             for i in range(1, updates + 1)]  # fmt: skip
    counts = np.bincount(drawn, minlength=len(sampler.bucket_sizes))
    return dict(
        method=method_name, preset=preset, batch=train.batch_per_task,
        buckets=" ".join("/".join(map(str, b)) for b in sampler.bucket_sizes),
        drawn=" ".join(map(str, counts)), compile_s=compile_s, seconds=seconds,
        loss=float(metrics["loss"]),
    )  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default="bc-t,hissd")
    parser.add_argument("--preset", default="small")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--long", type=float, default=0.02)
    parser.add_argument("--updates", type=int, default=20)
    parser.add_argument("--buckets", type=int, default=4)
    parser.add_argument("--out", default=str(RESULTS), help="Markdown file ('' : print only)")
    parser.add_argument("--one", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        method, buckets = args.one.split(":")
        print(json.dumps(run_one(method, args.preset, int(buckets), args.episodes, args.long,
                                 args.updates)))  # fmt: skip
        return
    import jax

    lines = [
        f"Data: {', '.join(TASKS)}, {args.episodes} synthetic episodes each, lengths 15..40 "
        f"and {args.long:.1%} at the 100-step limit; preset `{args.preset}`, "
        f"{args.updates} timed updates.",
        f"Machine: {platform.machine()}, {os.cpu_count()} cpus (affinity "
        f"{len(os.sched_getaffinity(0))}), jax {jax.__version__} on {jax.default_backend()}.",
        "",
        "| method | episodes / task | sampler | buckets (horizons 3m/5m_vs_6m/9m_vs_10m) "
        "| batches per bucket | compile s | s / update | speed-up |",
        "|---|---|---|---|---|---|---|---|",
    ]
    print("\n".join(lines), flush=True)
    for method in args.methods.split(","):
        before = None
        for buckets in (1, args.buckets):
            out = subprocess.run(
                [sys.executable, __file__, "--one", f"{method}:{buckets}", "--preset",
                 args.preset, "--episodes", str(args.episodes), "--long", str(args.long),
                 "--updates", str(args.updates)],
                capture_output=True, text=True, check=True,
            )  # fmt: skip
            r = json.loads(out.stdout.strip().splitlines()[-1])
            before = before or r
            name = "full" if buckets == 1 else "bucketed"
            line = (f"| {method} | {r['batch']} | {name} | {r['buckets']} | {r['drawn']} "
                    f"| {r['compile_s']:.0f} | {r['seconds']:.2f} "
                    f"| {before['seconds'] / r['seconds']:.2f}x |")  # fmt: skip
            lines.append(line)
            print(line, flush=True)
    if args.out:
        header = (f"# Length-bucketed sampling\n\n`python benchmarks/bucketed_sampling.py "
                  f"--methods {args.methods} --episodes {args.episodes} --long {args.long} "
                  f"--updates {args.updates}` "
                  "(pinned to one core, `taskset -c N`, the other busy with a training "
                  "run)\n\n")  # fmt: skip
        Path(args.out).write_text(header + "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
