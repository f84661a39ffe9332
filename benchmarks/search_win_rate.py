"""How much rollout search (hissd.behavior.search) lifts a behaviour checkpoint's win rate.

    python benchmarks/search_win_rate.py --checkpoint behavior_runs/ppo_9m_vs_10m/ckpt_00896 \\
        --map 9m_vs_10m --search 8,24 16,24 8,48 --episodes 128

For one PPO checkpoint (``ckpt_NNNNN``: its ``.msgpack`` and ``.json``): the sampled win
rate of the policy alone (``collect_episodes``), then, per ``C,H`` setting, the win rate of
the data ``hissd data collect`` would make with ``--search C,H`` (``collect_quality`` on a
temporary policy directory whose ``behavior.json`` names the search), each on
``--episodes`` fresh episodes with seed 0, and the wall time of each on this process's
cores. A data maker's question, not a test: search reads the full environment state.
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True, help="path without the suffix")
    parser.add_argument("--map", required=True)
    parser.add_argument("--search", nargs="+", default=["8,24"], metavar="C,H")
    parser.add_argument("--episodes", type=int, default=128)
    parser.add_argument("--out", help="append the Markdown table to this file")
    args = parser.parse_args()

    import jax

    from hissd.behavior.collect import collect_episodes, collect_quality
    from hissd.behavior.families import DEFAULT_FAMILY, family_policy_dir
    from hissd.data import read_dataset
    from hissd.envs import get_map

    spec, checkpoint = get_map(args.map), Path(args.checkpoint)
    rows = []
    start = time.perf_counter()
    base = collect_episodes(checkpoint.with_suffix(".msgpack"), spec, args.episodes, seed=0,
                            chunk=args.episodes, progress=False)  # fmt: skip
    rows.append(("policy alone", float(np.mean(base.won)), time.perf_counter() - start))
    for setting in args.search:
        candidates, horizon = (int(x) for x in setting.split(","))
        with tempfile.TemporaryDirectory() as tmp:
            policies = Path(tmp) / "policies" / args.map
            policies.mkdir(parents=True)
            for suffix in (".msgpack", ".json"):
                shutil.copy(checkpoint.with_suffix(suffix), policies / f"expert{suffix}")
            record = family_policy_dir(DEFAULT_FAMILY) / args.map / "behavior.json"
            meta = json.loads(record.read_text())
            meta["search"] = {"candidates": candidates, "horizon": horizon}
            (policies / "behavior.json").write_text(json.dumps(meta))
            start = time.perf_counter()
            path = collect_quality(args.map, "expert", Path(tmp) / "data", policies.parent,
                                   episodes=args.episodes, progress=False)  # fmt: skip
            data, _ = read_dataset(path, spec)
            rows.append((f"search {candidates} candidates, {horizon}-step rollouts",
                         float(np.mean(data.won)), time.perf_counter() - start))  # fmt: skip
    table = [f"## {args.map}, {checkpoint.name}, {args.episodes} episodes each", "",
             f"Machine: {platform.machine()}, jax {jax.__version__}; sampled actions, seed 0.",
             "", "| policy | win rate | wall s |", "|---|---|---|",
             *(f"| {name} | {won:.3f} | {wall:.0f} |" for name, won, wall in rows), ""]  # fmt: skip
    text = "\n".join(table)
    print(text)
    if args.out:
        with open(args.out, "a") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
