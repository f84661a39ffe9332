"""How a sweep should use this machine's cores: seeds vmapped in one process, or one
process per core. Throughput is seed-updates per second at the same preset.

    python benchmarks/sweep_parallelism.py                  # HiSSD, small preset
    python benchmarks/sweep_parallelism.py --method bc-t --seeds 2
    taskset -c 1 python benchmarks/sweep_parallelism.py --seeds 3 --horizon 25  # one core

Modes, each in fresh processes (so compilation and memory are their own):
- ``alone``: one process, one seed, all cores (what a single ``hissd train`` gets);
- ``vmapped``: one process, S seeds in one ``vmap``-ed update, all cores;
- ``pinned``: S processes at once, one seed each, each pinned to its own core (what
  ``hissd sweep`` does). Needs at least S cores.

Data: synthetic episodes at the SMAX shapes of Marine-Hard's source tasks (T = 101 for
3m, 5m_vs_6m and 9m_vs_10m by default, the padded length of the collected datasets;
``--horizon`` sets it, e.g. 25, about the expert data's bucketed length), as many episodes
per task as the preset draws. Started under ``taskset``, every process inherits its cores
(``pinned`` is skipped when they are fewer than the seeds).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys

TASKS = ("3m", "5m_vs_6m", "9m_vs_10m")
HORIZON = 101


def run_one(method_name: str, preset: str, seeds: int, updates: int,
            horizon: int = HORIZON) -> dict:
    import jax

    from hissd.methods import build
    from hissd.training import sample_and_update

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from hissd_update import synthetic_sampler, time_updates

    method, config = build(method_name, preset)
    sampler = synthetic_sampler(TASKS, config.batch_per_task, horizon)
    step = sample_and_update(method, sampler)
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    example = sampler.sample_tasks(sampler.data, keys[0])
    if seeds == 1:
        state, key, update = method.init(keys[0], example), keys[0], jax.jit(step)
    else:
        state = jax.vmap(lambda k: method.init(k, example))(keys)
        key, update = keys, jax.jit(jax.vmap(step, in_axes=(0, None, 0, None)))
    compile_s, seconds_per_update = time_updates(update, state, sampler.data, key, updates)
    return {"compile_s": compile_s, "seconds_per_update": seconds_per_update}


def _spawn(args, seeds: int, core: int | None) -> subprocess.Popen:
    argv = [sys.executable, __file__, "--one", "--method", args.method, "--preset", args.preset,
            "--seeds", str(seeds), "--updates", str(args.updates),
            "--horizon", str(args.horizon)]  # fmt: skip
    process = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    if core is not None:
        os.sched_setaffinity(process.pid, {core})
    return process


def _result(process: subprocess.Popen) -> dict:
    out, _ = process.communicate()
    if process.returncode != 0:
        raise SystemExit(f"benchmark process failed ({process.returncode})")
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", default="hissd")
    parser.add_argument("--preset", default="small")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--updates", type=int, default=5)
    parser.add_argument("--horizon", type=int, default=HORIZON,
                        help="steps per synthetic episode, every task (default: %(default)s)")
    parser.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(run_one(args.method, args.preset, args.seeds, args.updates, args.horizon)))
        return
    import jax

    cores = sorted(os.sched_getaffinity(0))
    print(f"machine: {platform.machine()}, {len(cores)} cores, "
          f"jax {jax.__version__} on {jax.default_backend()}; {args.method}, preset "
          f"{args.preset}, {args.seeds} seeds, T = {args.horizon}")  # fmt: skip
    rows = [("alone", 1, _result(_spawn(args, 1, None)))]
    rows.append(("vmapped", args.seeds, _result(_spawn(args, args.seeds, None))))
    if len(cores) >= args.seeds:
        lanes = [_spawn(args, 1, cores[i]) for i in range(args.seeds)]
        results = [_result(p) for p in lanes]
        slowest = max(results, key=lambda r: r["seconds_per_update"])
        rows.append(("pinned", args.seeds, slowest))
    base = 1 / rows[0][2]["seconds_per_update"]
    print("| mode | seeds | compile s | s / update | seed-updates / s | vs alone |\n"
          "|---|---|---|---|---|---|")  # fmt: skip
    for mode, seeds, r in rows:
        rate = seeds / r["seconds_per_update"]
        print(f"| {mode} | {seeds} | {r['compile_s']:.0f} | {r['seconds_per_update']:.2f} | "
              f"{rate:.2f} | {rate / base:.2f}x |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
