"""Evaluator throughput: environment steps per second of the jit-compiled, vmapped rollout.

    python benchmarks/evaluator_throughput.py [--maps 3m,10m_vs_11m] [--episodes 64,256]

"env steps/s" counts the steps of episodes still running (the steps a user gets);
"batch steps/s" counts every vmapped step the while-loop executed, finished episodes
included, i.e. what the hardware computed. Compile time is reported separately.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import jax
import numpy as np

from hissd.envs import SmaxTask, get_map
from hissd.evaluation import make_evaluator
from hissd.policy import HeuristicPolicy, RandomPolicy


def measure(policy_name: str, map_name: str, episodes: int, repeats: int) -> dict:
    task = SmaxTask(map_name)
    policy = RandomPolicy() if policy_name == "random" else HeuristicPolicy(get_map(map_name))
    run = make_evaluator(policy, task, episodes)
    start = time.perf_counter()
    jax.block_until_ready(run(None, jax.random.PRNGKey(0)))
    compile_s = time.perf_counter() - start
    steps, batch_steps, seconds = 0, 0, 0.0
    for seed in range(1, repeats + 1):
        start = time.perf_counter()
        out = jax.block_until_ready(run(None, jax.random.PRNGKey(seed)))
        seconds += time.perf_counter() - start
        lengths = np.asarray(out["lengths"])
        steps += int(lengths.sum())
        batch_steps += int(lengths.max()) * episodes
    return dict(
        policy=policy_name, map=map_name, episodes=episodes, compile_s=compile_s,
        env_steps_per_s=steps / seconds, batch_steps_per_s=batch_steps / seconds,
        seconds_per_call=seconds / repeats,
    )  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", default="3m,10m_vs_11m")
    parser.add_argument("--episodes", default="64,256")
    parser.add_argument("--policies", default="random,heuristic")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cpus, "
          f"jax {jax.__version__} on {jax.default_backend()}")  # fmt: skip
    print("| policy | map | episodes | compile s | s / call | env steps/s | batch steps/s |")
    print("|---|---|---|---|---|---|---|")
    for policy in args.policies.split(","):
        for map_name in args.maps.split(","):
            for episodes in (int(e) for e in args.episodes.split(",")):
                r = measure(policy, map_name, episodes, args.repeats)
                print(f"| {r['policy']} | {r['map']} | {r['episodes']} | {r['compile_s']:.1f} | "
                      f"{r['seconds_per_call']:.3f} | {r['env_steps_per_s']:,.0f} | "
                      f"{r['batch_steps_per_s']:,.0f} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
