"""Where a compile-bound run spends its time, in each compile mode (hissd.compilation).

    python benchmarks/compile_time.py                       # hissd and bc-t, tiny preset
    python benchmarks/compile_time.py --methods hissd --preset small --maps 3m,12m

For each method and mode, in a fresh process pinned to one core (as a sweep lane is):
the jit-compiled sampling and ``init``, the training step's tracing (``lower``) and XLA
compilation, one update, and per map the evaluator's tracing, compilation and one call.
Data: synthetic episodes at the SMAX shapes of Marine-Hard's source tasks (T = 101), as
many episodes per task as the preset draws; evaluation: the preset's episodes per task,
greedy.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

TASKS = ("3m", "5m_vs_6m", "9m_vs_10m")
HORIZON = 101


def _timed(fn, *args):
    import jax

    start = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return out, time.perf_counter() - start


def run_one(method_name: str, preset: str, mode: str, maps: list[str]) -> dict:
    import jax

    from hissd.envs.smax import SmaxTask
    from hissd.evaluation import make_evaluator, task_key
    from hissd.methods import build
    from hissd.training import compiled_programs

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from hissd_update import synthetic_sampler

    method, config = build(method_name, preset)
    sampler = synthetic_sampler(TASKS, config.batch_per_task, HORIZON)
    key = jax.random.PRNGKey(0)
    init, step = compiled_programs(method, sampler, mode)
    state, init_s = _timed(init, sampler.data, key)
    cpu = time.process_time()  # CPU seconds: robust to a busy machine, unlike wall time
    lowered, step_lower_s = _timed(step.lower, state, sampler.data, key, 0)
    compiled, step_compile_s = _timed(lowered.compile)
    step_cpu_s = time.process_time() - cpu
    _timed(compiled, state, sampler.data, key, 0)
    _, step_run_s = _timed(compiled, state, sampler.data, key, 1)
    out = dict(init_s=init_s, step_lower_s=step_lower_s, step_compile_s=step_compile_s,
               step_run_s=step_run_s, step_cpu_s=step_cpu_s, maps={})  # fmt: skip
    params = method.policy_params(state)
    for name in maps:
        run = make_evaluator(method.policy, SmaxTask(name), config.eval_episodes, True,
                             compile_mode=mode)  # fmt: skip
        lowered, lower_s = _timed(run.lower, params, task_key(0, name))
        compiled, compile_s = _timed(lowered.compile)
        _, run_s = _timed(compiled, params, task_key(0, name))
        out["maps"][name] = dict(lower_s=lower_s, compile_s=compile_s, run_s=run_s)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default="hissd,bc-t")
    parser.add_argument("--preset", default="tiny")
    parser.add_argument("--modes", default="optimized,fast")
    parser.add_argument("--maps", default="3m,12m")
    parser.add_argument("--one", nargs=2, metavar=("METHOD", "MODE"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    maps = args.maps.split(",")
    if args.one:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
        print(json.dumps(run_one(args.one[0], args.preset, args.one[1], maps)))
        return
    import jax

    print(f"machine: {platform.machine()}, {os.cpu_count()} cpus, jax {jax.__version__} on "
          f"{jax.default_backend()}; preset {args.preset}; one core per process")  # fmt: skip
    map_cols = " | ".join(f"{m} eval trace / compile / run s" for m in maps)
    print(f"| method | mode | init s | step trace s | step compile s | step trace + compile "
          f"CPU s | update s | {map_cols} |")
    print("|---" * (7 + len(maps)) + "|")
    for method in args.methods.split(","):
        for mode in args.modes.split(","):
            out = subprocess.run(
                [sys.executable, __file__, "--one", method, mode, "--preset", args.preset,
                 "--maps", args.maps],
                capture_output=True, text=True, check=True,
            )  # fmt: skip
            r = json.loads(out.stdout.strip().splitlines()[-1])
            cells = " | ".join(f"{r['maps'][m]['lower_s']:.1f} / {r['maps'][m]['compile_s']:.1f}"
                               f" / {r['maps'][m]['run_s']:.2f}" for m in maps)  # fmt: skip
            print(f"| {method} | {mode} | {r['init_s']:.1f} | {r['step_lower_s']:.1f} "
                  f"| {r['step_compile_s']:.1f} | {r['step_cpu_s']:.1f} | {r['step_run_s']:.2f} "
                  f"| {cells} |", flush=True)


if __name__ == "__main__":
    main()
