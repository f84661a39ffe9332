"""Time per multi-task update of the MaMuJoCo methods (hissd-mujoco and the baselines bc,
td3-bc, iql) at a preset, all in one process, so that their costs compare on one load.

    python benchmarks/hissd_mujoco_update.py --preset small [--updates 200] [--rounds 5]
        [--methods hissd-mujoco,bc,td3-bc,iql] [--out benchmarks/results/hissd_mujoco_update.md]

Shapes: the halfcheetah set's five source tasks, the preset's ``batch_per_task``
transitions each and its widths; synthetic transitions (random observations, states,
actions and rewards: an update's cost depends on the shapes only). Each method's training
step (sampling + update, as the trainer runs it) is compiled in the ``optimized`` mode;
``ms / update`` is the median over ``--updates`` timed steps after the first, which
compiles, the methods taking turns in ``--rounds`` rounds so that a changing background
load reaches each alike. Run it pinned to a core (``taskset -c 0``) to measure one lane of
a sweep.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np

from hissd.envs import get_task_set
from hissd.mamujoco.data import ContinuousEpisodeData
from hissd.mamujoco.env import get_mujoco_task
from hissd.mamujoco.sampler import TransitionSampler
from hissd.methods import METHODS, build
from hissd.training import compiled_programs

HEADER = """# Cost of one MaMuJoCo update: HiSSD beside the baselines

Each table is one process: every method's training step (sampling + update) compiled in
the optimized mode, then timed in rounds taking turns. Synthetic transitions of the
halfcheetah set's five source tasks at the preset's sizes. Command:
`taskset -c 0 python benchmarks/hissd_mujoco_update.py --preset P --updates U --out FILE`.
The other core ran background jobs throughout: compare the methods within a table.
"""


def machine() -> str:
    model = "unknown cpu"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return (f"{platform.machine()} {model}, {os.cpu_count()} cpus, this process may use "
            f"{len(os.sched_getaffinity(0))} (affinity), load average {load}; "
            f"jax {jax.__version__} on {jax.default_backend()}")  # fmt: skip


def synthetic(spec, episodes: int = 4, steps: int = 100, seed: int = 0):
    """``(spec, data)``: ``episodes`` random episodes of ``steps`` transitions."""
    rng = np.random.default_rng(seed)
    n, t, k = episodes, steps + 1, spec.num_agents
    filled = np.zeros((n, t, 1), np.int64)
    filled[:, :steps] = 1
    action_mask = spec.action_mask()
    data = ContinuousEpisodeData(
        obs=(rng.normal(size=(n, t, k, spec.obs_size)) * spec.obs_mask()).astype(np.float32),
        state=rng.normal(size=(n, t, spec.state_size)).astype(np.float32),
        actions=(rng.uniform(-1, 1, (n, t, k, spec.action_dim)) * action_mask * filled[..., None]
                 ).astype(np.float32),
        reward=(rng.normal(size=(n, t, 1)) * filled).astype(np.float32),
        terminated=np.zeros((n, t, 1), np.uint8), filled=filled,
        obs_mask=spec.obs_mask().astype(np.uint8), action_mask=action_mask.astype(np.uint8),
        episode_return=np.zeros(n, np.float32), episode_length=np.full(n, steps, np.int32),
    )  # fmt: skip
    return spec, data


def compiled_step(name: str, preset: str):
    """``(step, state, data, key, compile + first step s)`` of ``name`` at ``preset``: its
    training step (sampling + update) compiled and run once."""
    method, config = build(name, preset)
    specs = [get_mujoco_task(t) for t in get_task_set(config.task_set).source]
    sampler = TransitionSampler([synthetic(s, seed=i) for i, s in enumerate(specs)],
                                config.batch_per_task)  # fmt: skip
    init, step = compiled_programs(method, sampler, "optimized")
    key = jax.random.PRNGKey(0)
    state = init(sampler.data, key)
    start = time.perf_counter()
    state, metrics = step(state, sampler.data, key, 0)
    jax.block_until_ready(metrics)
    return [step, state, sampler.data, key], time.perf_counter() - start


def time_round(program: list, updates: int) -> list[float]:
    """Seconds of each of ``updates`` further steps (the state carried on)."""
    step, state, data, key = program
    times = []
    for _ in range(updates):
        start = time.perf_counter()
        state, metrics = step(state, data, key, len(times) + 1)
        jax.block_until_ready(metrics)
        times.append(time.perf_counter() - start)
    program[1] = state
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="small")
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--methods", default=",".join(
        n for n, e in METHODS.items() if e.benchmark == "mamujoco"))  # fmt: skip
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    names = args.methods.split(",")
    programs, first = {}, {}
    for name in names:
        programs[name], first[name] = compiled_step(name, args.preset)
    # round robin: every method sees the same background load over the measurement
    times: dict[str, list[float]] = {name: [] for name in names}
    per_round = max(1, args.updates // args.rounds)
    for _ in range(args.rounds):
        for name in names:
            times[name] += time_round(programs[name], per_round)
    rows = [(name, first[name], float(np.median(times[name]))) for name in names]
    for name, compile_s, median in rows:
        print(f"{name}: compile + first {compile_s:.1f} s, {median * 1e3:.1f} ms / update",
              flush=True)  # fmt: skip
    _, config = build(names[0], args.preset)
    reference = dict((n, m) for n, _, m in rows).get("bc")
    lines = [
        f"## {args.preset} preset: {config.batch_per_task} transitions per task, "
        f"{config.updates} updates", "",
        f"Machine: {machine()}. Median of {per_round * args.rounds} timed updates per "
        f"method, in {args.rounds} rounds taking turns.", "",
        "| method | compile + first step s | ms / update | vs. bc | all updates h |",
        "|---|---|---|---|---|",
    ]  # fmt: skip
    for name, first, median in rows:
        ratio = f"{median / reference:.1f}x" if reference else "-"
        lines.append(f"| {name} | {first:.1f} | {median * 1e3:.1f} | {ratio} | "
                     f"{median * config.updates / 3600:.2f} |")  # fmt: skip
    table = "\n".join(lines) + "\n"
    print(table)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        header = "" if args.out.exists() else HEADER
        with args.out.open("a") as handle:
            handle.write(header + "\n" + table)


if __name__ == "__main__":
    main()
