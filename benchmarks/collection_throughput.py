"""Dataset collection speed: episodes per second of the jit-compiled episode-batch rollout.

    python benchmarks/collection_throughput.py [--map 3m] [--episodes 2000] [--chunk 500]

Uses the committed behaviour policy of the map (behavior_policies/MAP/expert.msgpack).
Compilation is reported apart from collection.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import jax
import numpy as np

from hissd.behavior.families import DEFAULT_FAMILY, family_policy_dir
from hissd.behavior.policies import load_actor
from hissd.envs import SmaxTask
from hissd.rollout import make_episode_rollout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="3m")
    parser.add_argument("--episodes", type=int, default=2000)
    parser.add_argument("--chunk", type=int, default=500)
    args = parser.parse_args()
    policy, params = load_actor(family_policy_dir(DEFAULT_FAMILY) / args.map / "expert.msgpack")
    task = SmaxTask(args.map)
    rollout = jax.jit(make_episode_rollout(policy, task, args.chunk))
    start = time.perf_counter()
    jax.block_until_ready(rollout(params, jax.random.PRNGKey(0)))
    compile_s = time.perf_counter() - start
    start, steps, done = time.perf_counter(), 0, 0
    key = jax.random.PRNGKey(1)
    while done < args.episodes:
        key, sub = jax.random.split(key)
        out = jax.device_get(rollout(params, sub))
        steps += int(np.sum(out["length"]))
        done += args.chunk
    seconds = time.perf_counter() - start
    print(f"machine: {platform.machine()}, {os.cpu_count()} cpus, jax {jax.__version__} on "
          f"{jax.default_backend()}")  # fmt: skip
    print("| map | episodes | chunk | compile s | collect s | episodes/s | env steps/s |")
    print("|---|---|---|---|---|---|---|")
    print(f"| {args.map} | {done} | {args.chunk} | {compile_s:.1f} | {seconds:.1f} | "
          f"{done / seconds:,.0f} | {steps / seconds:,.0f} |")  # fmt: skip


if __name__ == "__main__":
    main()
