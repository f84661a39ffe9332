"""Time per multi-task update of the MaMuJoCo methods (hissd-mujoco before and after its
update was restructured, and the baselines bc, td3-bc, iql) at a preset, all in one
process, so that their costs compare on one load.

    python benchmarks/hissd_mujoco_update.py --preset small [--updates 200] [--rounds 5]
        [--methods bc,td3-bc,iql,hissd-mujoco-before,hissd-mujoco] [--profile]
        [--out benchmarks/results/hissd_mujoco_update.md]

``hissd-mujoco-before`` is the frozen implementation before the restructuring
(``hissd_mujoco_reference.py`` beside this file, the reference that
tests/methods/test_hissd_mujoco_speed.py compares the current one with), built with the
preset's config. Shapes: the halfcheetah set's five source tasks, the preset's
``batch_per_task`` transitions each and its widths; synthetic transitions (random
observations, states, actions and rewards: an update's cost depends on the shapes only).
Each method's training step (sampling + update, as the trainer runs it) is compiled in the
``optimized`` mode; ``ms / update`` is the median wall time over ``--updates`` timed steps
after the first, which compiles, the methods taking turns in ``--rounds`` rounds so that a
changing background load reaches each alike; ``CPU ms`` the median CPU time of the process
over the same steps (what the step costs on a core of its own: a busy core stretches
the wall time of a long step more than a short one's median). Run it pinned to a core
(``taskset -c 1``) to measure one lane of a sweep.

``--profile`` adds hissd-mujoco's breakdown, before and after: each pass of the update
compiled on its own at the preset's shapes and timed in turns (the sampler, the EMA
targets, each loss's value and gradient, each Adam step, the value net's forward at the
updated parameters, the EMA and momentum updates, the whole step), and the whole step's
XLA operations from ``jax.profiler`` (the sum over its operations of each one's fastest
run, by kind), its floating-point operations (XLA's cost analysis) and operation count,
beside BC's.
"""

from __future__ import annotations

import argparse
import collections
import glob
import os
import platform
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np
import optax

from hissd.envs import get_task_set
from hissd.mamujoco.data import ContinuousEpisodeData
from hissd.mamujoco.env import get_mujoco_task
from hissd.mamujoco.sampler import TransitionSampler
from hissd.methods import METHODS, build
from hissd.methods.common import momentum_update
from hissd.training import compiled_programs, sample_and_update

sys.path.insert(0, str(Path(__file__).resolve().parent))
import hissd_mujoco_reference

BEFORE = "hissd-mujoco-before"
DEFAULT_METHODS = ("bc", "td3-bc", "iql", BEFORE, "hissd-mujoco")

HEADER = """# Cost of one MaMuJoCo update: HiSSD beside the baselines

Each table is one process: every method's training step (sampling + update) compiled in
the optimized mode, then timed in rounds taking turns. Synthetic transitions of the
halfcheetah set's five source tasks at the preset's sizes. `hissd-mujoco-before` is the
implementation before its update was restructured for speed (the frozen copy
`benchmarks/hissd_mujoco_reference.py`), `hissd-mujoco` the current one: the same
numbers to float32 rounding (tests/methods/test_hissd_mujoco_speed.py). Command:
`taskset -c 1 python benchmarks/hissd_mujoco_update.py --preset P --updates U --profile
--out FILE`. Other jobs shared the core throughout: compare the methods within a table;
the CPU column is each step's CPU time, less stretched by the shared core than its wall
time.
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


def method_and_config(name: str, preset: str):
    """``build(name, preset)``, or the frozen implementation for ``BEFORE``."""
    if name != BEFORE:
        return build(name, preset)
    method, config = build("hissd-mujoco", preset)
    before = hissd_mujoco_reference.HissdMujoco(method.config)
    before.name = BEFORE
    return before, config


def sampler_of(config) -> TransitionSampler:
    specs = [get_mujoco_task(t) for t in get_task_set(config.task_set).source]
    return TransitionSampler([synthetic(s, seed=i) for i, s in enumerate(specs)],
                             config.batch_per_task)  # fmt: skip


def compiled_step(name: str, preset: str):
    """``(program, compile + first step s)``: ``program = [step, state, data, key]`` of
    ``name`` at ``preset``, its training step (sampling + update) compiled and run once."""
    method, config = method_and_config(name, preset)
    sampler = sampler_of(config)
    init, step = compiled_programs(method, sampler, "optimized")
    key = jax.random.PRNGKey(0)
    state = init(sampler.data, key)
    start = time.perf_counter()
    state, metrics = step(state, sampler.data, key, 0)
    jax.block_until_ready(metrics)
    return [step, state, sampler.data, key], time.perf_counter() - start


def time_round(program: list, updates: int) -> list[tuple[float, float]]:
    """``(wall s, CPU s)`` of each of ``updates`` further steps (the state carried on)."""
    step, state, data, key = program
    times = []
    for _ in range(updates):
        wall, cpu = time.perf_counter(), time.process_time()
        state, metrics = step(state, data, key, len(times) + 1)
        jax.block_until_ready(metrics)
        times.append((time.perf_counter() - wall, time.process_time() - cpu))
    program[1] = state
    return times


# ------------------------------------------------------------------------------ the profile
def passes(method, sampler) -> dict[str, tuple]:
    """``{pass: (function, args)}``: each pass of ``method``'s update (a HiSSD) on its own,
    at the inputs the update gives it, and the whole step."""
    key = jax.random.PRNGKey(0)
    state = jax.jit(lambda d, k: method.init(k, sampler.sample_tasks(d, k),
                                             sampler.statistics(d)))(sampler.data, key)  # fmt: skip
    batch = jax.jit(lambda d: state.normaliser.batch(sampler.sample_tasks(d, key)))(sampler.data)
    opt, c = method._optimizer(), method.config
    local_target, next_value = jax.jit(method.targets)(state.value_target, batch)
    if hasattr(method, "value"):  # the current implementation
        value_now = lambda p: method.value(p, batch)[1]
    else:
        value_now = lambda p: method.value_net(batch).apply(
            p, hissd_mujoco_reference.features(batch), batch.state)
    value_then = jax.jit(value_now)(state.value)
    planner_loss = lambda p: method.planner_loss(p, state.value_target, batch, value_then,
                                                 local_target, state.state_scale)  # fmt: skip
    controller_params = (state.planner, state.controller)

    def adam(params, opt_state, loss):
        grads = jax.jit(jax.grad(lambda p: loss(p)[0]))(params)
        step = lambda g, s, p: optax.apply_updates(p, opt.update(g, s, p)[0])
        return step, (grads, opt_state, params)

    value_loss = lambda p: method.value_loss(p, batch, next_value)
    controller_loss = lambda p: method.controller_loss(p, state.task_target, batch, key)
    return {
        "sample a batch": (sampler.sample_tasks, (sampler.data, key)),
        "EMA targets (value net forward, next obs)": (method.targets, (state.value_target,
                                                                       batch)),
        "value loss (Eq. 3) value and gradient": (
            jax.value_and_grad(value_loss, has_aux=True), (state.value,)),
        "value Adam step": adam(state.value, state.value_opt, value_loss),
        "V_tot(o_t) at the updated value net (forward)": (value_now, (state.value,)),
        "planner loss (Eq. 6) value and gradient": (
            jax.value_and_grad(planner_loss, has_aux=True), (state.planner,)),
        "planner Adam step": adam(state.planner, state.planner_opt, planner_loss),
        "controller loss (Eq. 9) value and gradient": (
            jax.value_and_grad(controller_loss, has_aux=True), (controller_params,)),
        "controller Adam step": adam(controller_params, state.controller_opt, controller_loss),
        "EMA and momentum updates": (lambda s: (
            momentum_update(s.value, s.value_target, c.target_rate),
            momentum_update(s.controller["task_encoder"], s.task_target, c.momentum_rate)),
            (state,)),
        "whole step (sample + update)": (sample_and_update(method, sampler),
                                         (state, sampler.data, key, 0)),
    }  # fmt: skip


def timed_passes(programs: dict[str, dict], rounds: int, calls: int) -> dict:
    """``{(implementation, pass): (wall ms, CPU ms)}``, medians, the passes taking turns."""
    jitted = {(impl, name): (jax.jit(f), args) for impl, ps in programs.items()
              for name, (f, args) in ps.items()}  # fmt: skip
    for f, args in jitted.values():
        jax.block_until_ready(f(*args))
    times = {k: [] for k in jitted}
    for _ in range(rounds):
        for k, (f, args) in jitted.items():
            for _ in range(calls):
                wall, cpu = time.perf_counter(), time.process_time()
                jax.block_until_ready(f(*args))
                times[k].append((time.perf_counter() - wall, time.process_time() - cpu))
    return {k: tuple(1e3 * np.median(np.array(v), 0)) for k, v in times.items()}


KINDS = ("matrix products", "elementwise and reductions", "copies and transposes",
         "concatenations and slices", "random numbers and integers")  # fmt: skip


def op_kind(name: str, line: str) -> str:
    """The kind of one operation of a compiled CPU program, by its name and HLO line."""
    shape = line.split("=", 1)[1].strip() if "=" in line else ""
    if name.startswith("dot") or (name.startswith("ynn_fusion") and (
            " dot(" in line or "dot_general" in line or "->" in line)):  # fmt: skip
        return KINDS[0]
    if shape.startswith(("u32", "s32")) or "threefry" in line:
        return KINDS[4]
    if "copy" in name or "transpose" in name:
        return KINDS[2]
    if any(s in name for s in ("concatenate", "slice", "pad", "reduce-window")):
        return KINDS[3]
    return KINDS[1]


def op_profile(f, args, iters: int = 20) -> dict:
    """The compiled program of ``f`` in ``jax.profiler``: ``{kind: ms}``, each operation's
    fastest run over ``iters`` runs summed by kind (the time a quiet core would take), with
    ``"ops"`` its operation count and ``"GFLOP"`` XLA's estimate of its work."""
    from jax.profiler import ProfileData

    f = jax.jit(f)
    compiled = f.lower(*args).compile()
    lines = {}
    for line in compiled.as_text().splitlines():
        m = re.match(r"\s*(?:ROOT )?%(\S+) = ", line)
        if m:
            lines[m.group(1)] = line
    jax.block_until_ready(f(*args))
    directory = tempfile.mkdtemp()
    try:
        with jax.profiler.trace(directory):
            for _ in range(iters):
                jax.block_until_ready(f(*args))
        data = ProfileData.from_file(glob.glob(f"{directory}/**/*.xplane.pb", recursive=True)[0])
        fastest: dict[str, float] = {}
        for plane in data.planes:
            for line in plane.lines:
                if not line.name.startswith("tf_XLA"):  # XLA's threads, not Python's
                    continue
                for event in line.events:
                    if event.name in lines:
                        fastest[event.name] = min(fastest.get(event.name, np.inf),
                                                  event.duration_ns / 1e6)  # fmt: skip
    finally:
        shutil.rmtree(directory, ignore_errors=True)
    kinds = collections.Counter()
    for name, ms in fastest.items():
        kinds[op_kind(name, lines[name])] += ms
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    return {**kinds, "ops": len(fastest), "GFLOP": cost.get("flops", 0.0) / 1e9}


def profile(preset: str, rounds: int, calls: int) -> str:
    """The ``--profile`` tables (markdown)."""
    current, config = build("hissd-mujoco", preset)
    before, _ = method_and_config(BEFORE, preset)
    sampler = sampler_of(config)
    programs = {"before": passes(before, sampler), "after": passes(current, sampler)}
    timed = timed_passes(programs, rounds, calls)
    lines = [f"### Where hissd-mujoco's update spends its time ({preset} preset)", "",
             f"Each pass compiled on its own at the preset's shapes, medians of {rounds} x "
             f"{calls} calls taking turns, wall and CPU ms. Machine: {machine()}.", "",
             "| pass | before wall ms | before CPU ms | after wall ms | after CPU ms |",
             "|---|---|---|---|---|"]  # fmt: skip
    for name in programs["after"]:
        (bw, bc), (aw, ac) = timed[("before", name)], timed[("after", name)]
        lines.append(f"| {name} | {bw:.2f} | {bc:.2f} | {aw:.2f} | {ac:.2f} |")
    bc_program, _ = compiled_step("bc", preset)
    step, state, data, key = bc_program
    ops = {"bc": op_profile(step, (state, data, key, 0))}
    for impl in ("before", "after"):
        ops[f"hissd-mujoco {impl}"] = op_profile(*programs[impl]["whole step (sample + update)"])
    names = list(ops)
    lines += ["", "The whole step's XLA operations (`jax.profiler`): the sum over its "
              "operations of each one's fastest run, ms, by kind; XLA's count of its "
              "floating-point work.", "",
              "| | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]  # fmt: skip
    for kind in KINDS:
        lines.append(f"| {kind} | " + " | ".join(f"{ops[n].get(kind, 0):.2f}" for n in names)
                     + " |")  # fmt: skip
    total = {n: sum(ops[n].get(k, 0) for k in KINDS) for n in names}
    row = lambda title, cells: f"| {title} | " + " | ".join(cells) + " |"
    lines += [
        row("**all operations**", [f"**{total[n]:.2f}** ({total[n] / total['bc']:.1f}x bc)"
                                   for n in names]),
        row("operations", [str(ops[n]["ops"]) for n in names]),
        row("GFLOP", [f"{ops[n]['GFLOP']:.2f} ({ops[n]['GFLOP'] / ops['bc']['GFLOP']:.1f}x bc)"
                      for n in names]),
    ]  # fmt: skip
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="small")
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--methods", default=",".join(DEFAULT_METHODS))
    parser.add_argument("--profile", action="store_true")
    parser.add_argument("--profile-calls", type=int, default=10)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    names = args.methods.split(",")
    for name in names:
        if name != BEFORE and (name not in METHODS or METHODS[name].benchmark != "mamujoco"):
            raise SystemExit(f"not a MaMuJoCo method: {name}")
    programs, first = {}, {}
    for name in names:
        programs[name], first[name] = compiled_step(name, args.preset)
    # round robin: every method sees the same background load over the measurement
    times: dict[str, list] = {name: [] for name in names}
    per_round = max(1, args.updates // args.rounds)
    for _ in range(args.rounds):
        for name in names:
            times[name] += time_round(programs[name], per_round)
    medians = {name: 1e3 * np.median(np.array(times[name]), 0) for name in names}
    _, config = build("bc", args.preset)
    lines = [
        f"## {args.preset} preset: {config.batch_per_task} transitions per task, "
        f"{config.updates} updates", "",
        f"Machine: {machine()}. Median of {per_round * args.rounds} timed updates per "
        f"method, in {args.rounds} rounds taking turns.", "",
        "| method | compile + first step s | ms / update | vs. bc | CPU ms / update | "
        "vs. bc (CPU) | all updates h |", "|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    bc = medians.get("bc")
    for name in names:
        (wall, cpu), ratio = medians[name], ["-", "-"]
        if bc is not None:
            ratio = [f"{medians[name][i] / bc[i]:.1f}x" for i in (0, 1)]
        lines.append(f"| {name} | {first[name]:.1f} | {wall:.1f} | {ratio[0]} | {cpu:.1f} | "
                     f"{ratio[1]} | {wall * config.updates / 3.6e6:.2f} |")  # fmt: skip
    table = "\n".join(lines) + "\n"
    print(table, flush=True)
    if args.profile:
        table += "\n" + profile(args.preset, args.rounds, args.profile_calls)
        print("###" + table.split("\n###", 1)[1], flush=True)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        header = "" if args.out.exists() else HEADER
        with args.out.open("a") as handle:
            handle.write(header + "\n" + table)


if __name__ == "__main__":
    main()
