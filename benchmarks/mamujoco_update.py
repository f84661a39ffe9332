"""Update cost of the MaMuJoCo methods (BC, TD3-BC, IQL) at a preset, as the trainer runs
them: one compiled step (draw a task-balanced batch of transitions, update) per call.

    python benchmarks/mamujoco_update.py [--preset small] [--methods bc,td3-bc,iql]
        [--updates 2000] [--out benchmarks/results/mamujoco_update.md] [key=value ...]

Data: uniform-random play on the halfcheetah set's five source tasks (10 episodes of 1000
steps each, collected here; the sampler's cost does not depend on the dataset's size).
Rows: compile time of the step, milliseconds per update (the median of five blocks of
``--updates / 5`` calls, the result waited for at the end of each block), and the
preset's updates at that rate. Trailing ``key=value`` overrides change the preset (as
``hissd train``'s do), e.g. ``hidden=[256,256] batch_per_task=128`` for the paper's sizes.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import numpy as np

from hissd.envs import get_task_set
from hissd.mamujoco.collect import collect_mujoco_episodes
from hissd.mamujoco.policy import UniformRandomPolicy
from hissd.methods import build
from hissd.training import compiled_programs, make_sampler

sys.path.insert(0, str(Path(__file__).resolve().parent))
from mamujoco_evaluator import machine


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="small")
    parser.add_argument("--methods", default="bc,td3-bc,iql")
    parser.add_argument("--updates", type=int, default=2000)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--out", default="benchmarks/results/mamujoco_update.md")
    parser.add_argument("--note", default="", help="how the machine was shared, for the file")
    parser.add_argument("overrides", nargs="*", metavar="key=value")
    args = parser.parse_args()

    task_set = get_task_set("halfcheetah")
    datasets = [(spec, collect_mujoco_episodes(UniformRandomPolicy(), None, spec,
                                               episodes=args.episodes, seed=i))
                for i, spec in enumerate(task_set.mujoco_tasks()[: len(task_set.source)])]
    rows = []
    for name in args.methods.split(","):
        method, config = build(name, args.preset, args.overrides)
        sampler = make_sampler(datasets, config.batch_per_task)
        key = jax.random.PRNGKey(0)
        start = time.perf_counter()
        init, step = compiled_programs(method, sampler, config.compile)
        state = jax.block_until_ready(init(sampler.data, key))
        state, _ = step(state, sampler.data, key, 0)
        jax.block_until_ready(state)
        compile_s = time.perf_counter() - start
        block = max(args.updates // 5, 1)
        times, i = [], 1
        for _ in range(5):
            start = time.perf_counter()
            for _ in range(block):
                state, metrics = step(state, sampler.data, key, i)
                i += 1
            jax.block_until_ready((state, metrics))
            times.append((time.perf_counter() - start) / block)
        ms = 1e3 * float(np.median(times))
        rows.append((name, compile_s, ms, config.updates, config.updates * ms / 1e3 / 60))
        print(f"{name}: compile {compile_s:.1f} s, {ms:.2f} ms per update", flush=True)

    c = config
    lines = [
        "# MaMuJoCo update cost",
        "",
        f"`python benchmarks/mamujoco_update.py --preset {args.preset} --updates {args.updates}"
        f"{''.join(' ' + o for o in args.overrides)}`: "
        f"one compiled trainer step (sample {c.batch_per_task} transitions from each of the "
        f"{len(datasets)} source tasks, update) per call, at the `{args.preset}` preset "
        f"(hidden {tuple(method.config.hidden)}).",
        "",
        f"machine: {machine()}" + (f". {args.note}" if args.note else ""),
        "",
        "| method | compile s | ms per update | preset updates | minutes for them |",
        "|---|---|---|---|---|",
        *[f"| {n} | {cs:.1f} | {ms:.2f} | {u:,} | {minutes:.1f} |"
          for n, cs, ms, u, minutes in rows],
        "",
    ]  # fmt: skip
    text = "\n".join(lines)
    print(text)
    if args.out:
        Path(args.out).write_text(text)


if __name__ == "__main__":
    main()
