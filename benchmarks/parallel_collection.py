"""Collection on one core vs every core of the process: the same episodes, faster.

    python benchmarks/parallel_collection.py [--map 3m] [--episodes 512] [--chunk 128]
    python benchmarks/parallel_collection.py --chunks 500 256 128 64 32   (one core each)

With ``--chunks``: the episodes' wall time on one core per chunk size instead (a chunk
runs until its longest episode ends; under rollout search each step simulates C x H
steps for every episode of the chunk, so the size matters; it also decides the
episodes' keys, so the win rates differ by chance).

``collect_episodes`` plays its chunks in one thread per core the process may use (the
chunks' keys are drawn in order, so the episodes are the same). Each setting runs in a
fresh process, pinned with ``taskset`` to one core or to all of them, on the committed
expert of the map with its own rollout search settings (``behavior.json``), as
``hissd data collect`` does. Reports compile + collection wall seconds, episodes/s and
whether the two runs' episodes are identical.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

CHILD = """
import hashlib, json, sys, time
import numpy as np
from hissd.behavior.collect import collect_episodes
from hissd.behavior.families import DEFAULT_FAMILY, family_policy_dir
from hissd.behavior.policies import expert_search
from hissd.envs import get_map
name, episodes, chunk = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
start = time.perf_counter()
policies = family_policy_dir(DEFAULT_FAMILY)
data = collect_episodes(policies / name / "expert.msgpack", get_map(name), episodes,
                        seed=0, chunk=chunk, progress=False,
                        search=expert_search(family_policy_dir(DEFAULT_FAMILY) / name))
digest = hashlib.sha256(np.ascontiguousarray(data.actions).tobytes()).hexdigest()[:16]
print(json.dumps({"wall_s": time.perf_counter() - start, "won": float(np.mean(data.won)),
                  "actions_sha256": digest}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="3m")
    parser.add_argument("--episodes", type=int, default=512)
    parser.add_argument("--chunk", type=int, default=128)
    parser.add_argument("--chunks", type=int, nargs="+", help="compare chunk sizes instead")
    args = parser.parse_args()
    cores = sorted(os.sched_getaffinity(0))
    if args.chunks:
        return compare_chunks(args, cores[0])
    rows = []
    for label, pinned in (("1 core", cores[:1]), (f"{len(cores)} cores", cores)):
        cmd = ["taskset", "-c", ",".join(map(str, pinned)), sys.executable, "-c", CHILD,
               args.map, str(args.episodes), str(args.chunk)]  # fmt: skip
        out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
        rows.append((label, json.loads(out.strip().splitlines()[-1])))
    print(f"machine: {platform.machine()}, {os.cpu_count()} cpus; {args.map}, "
          f"{args.episodes} episodes in chunks of {args.chunk} (wall includes compilation)")
    print("| cores | wall s | episodes/s | win rate | actions sha256 |")
    print("|---|---|---|---|---|")
    for label, r in rows:
        print(f"| {label} | {r['wall_s']:.1f} | {args.episodes / r['wall_s']:.1f} | "
              f"{r['won']:.3f} | {r['actions_sha256']} |")
    (_, one), (_, every) = rows
    same = one["actions_sha256"] == every["actions_sha256"]
    print(f"\nidentical episodes: {same}; speed-up {one['wall_s'] / every['wall_s']:.2f}x "
          f"({time.strftime('%Y-%m-%d')})")


def compare_chunks(args: argparse.Namespace, core: int) -> None:
    print(f"machine: {platform.machine()}, {os.cpu_count()} cpus; {args.map}, "
          f"{args.episodes} episodes on core {core} (wall includes compilation)")
    print("| chunk | wall s | episodes/s | win rate |")
    print("|---|---|---|---|")
    for chunk in args.chunks:
        cmd = ["taskset", "-c", str(core), sys.executable, "-c", CHILD, args.map,
               str(args.episodes), str(chunk)]  # fmt: skip
        out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
        r = json.loads(out.strip().splitlines()[-1])
        print(f"| {chunk} | {r['wall_s']:.1f} | {args.episodes / r['wall_s']:.1f} | "
              f"{r['won']:.3f} |", flush=True)
    print(f"\n({time.strftime('%Y-%m-%d')})")


if __name__ == "__main__":
    main()
