"""SAC behaviour learner throughput (hissd.mamujoco.sac) on one core: SAC updates per second,
environment steps per second with the actor in the loop, and the whole learner's rate.

    taskset -c 0 python benchmarks/sac_behavior.py [--batch 256] [--hidden 256]
        [--actor centralised|decentralised] [--out benchmarks/results/sac_behavior.md]

``--actor`` defaults to the centralised actor, the one ``benchmarks/results/sac_behavior.md``
was measured with (the learner's default is now the decentralised one).

Rows:

- update: one compiled call of ``update_every * num_envs`` SAC updates (critic, actor and
  temperature steps, target update) from a full replay ring, per update;
- acting: ``num_envs`` HalfCheetah environments stepped with the compiled exploring actor
  (one call for all of them per step), per environment step;
- learner: a short run of ``hissd.mamujoco.sac.train`` (uniform-random steps, then one
  update per environment step), environment steps per second after the first round,
  evaluations included; and the process's peak resident memory.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from hissd.io import peak_memory_gb
from hissd.mamujoco.env import get_mujoco_task
from hissd.mamujoco.evaluation import SyncEpisodes
from hissd.mamujoco.sac import round_seeds, train
from hissd.mamujoco.sac_config import SACConfig
from hissd.mamujoco.sac_update import TaskGeometry, init_state, make_explore, make_learn

sys.path.insert(0, str(Path(__file__).resolve().parent))
from mamujoco_evaluator import machine

TASK = "halfcheetah-back-thigh"


def time_updates(config: SACConfig, geometry: TaskGeometry, calls: int = 5) -> float:
    """Seconds per SAC update (compiled call of ``updates_per_call`` updates)."""
    learn = make_learn(config, geometry)
    state = init_state(config, geometry)
    rows = config.update_every * config.num_envs
    rng = np.random.default_rng(0)
    chunk = {"state": rng.normal(size=(rows, geometry.spec.state_size)).astype(np.float32),
             "action": rng.uniform(-1, 1, (rows, 6)).astype(np.float32),
             "reward": rng.normal(size=rows).astype(np.float32),
             "next_state": rng.normal(size=(rows, geometry.spec.state_size)).astype(np.float32),
             "terminated": np.zeros(rows, np.float32)}  # fmt: skip
    chunk = {k: jnp.asarray(v) for k, v in chunk.items()}
    while int(state.replay.size) < config.random_steps:  # fill past the warm-up
        state, _ = learn(state, chunk)
    state, metrics = learn(state, chunk)  # compiled, with updates
    jax.block_until_ready(metrics)
    started = time.perf_counter()
    for _ in range(calls):
        state, metrics = learn(state, chunk)
    jax.block_until_ready(metrics)
    return (time.perf_counter() - started) / (calls * config.updates_per_call)


def time_acting(config: SACConfig, geometry: TaskGeometry, steps: int = 500) -> float:
    """Seconds per environment step, the exploring actor in the loop."""
    spec = geometry.spec
    explore = make_explore(config, geometry)
    state = init_state(config, geometry)
    envs = SyncEpisodes(spec, config.num_envs)
    _, states = envs.reset(round_seeds(0, 0, config.num_envs))
    key = jax.random.PRNGKey(0)
    explore(state.actor, states, key, False).block_until_ready()
    started = time.perf_counter()
    for t in range(steps):
        actions = np.asarray(explore(state.actor, states, jax.random.fold_in(key, t), False))
        states = envs.step(actions.reshape(config.num_envs, 6, 1)).state
    envs.close()
    return (time.perf_counter() - started) / (steps * config.num_envs)


def time_learner(config: SACConfig) -> float:
    """Environment steps per second of ``train`` after its first round (compilation)."""
    with tempfile.TemporaryDirectory() as run:
        first = dataclasses.replace(config, total_env_steps=config.steps_per_round)
        train(first, run, progress=False)
        started = time.perf_counter()
        summary = train(config, run, progress=False)
        return (summary["env_steps"] - config.steps_per_round) / (time.perf_counter() - started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--hidden", type=int, default=256)
    parser.add_argument("--actor", default="centralised", choices=["centralised",
                                                                    "decentralised"])
    parser.add_argument("--out", default="benchmarks/results/sac_behavior.md")
    args = parser.parse_args()
    config = SACConfig(task=TASK, batch_size=args.batch, hidden=args.hidden, actor=args.actor,
                       random_steps=4000, eval_every_steps=8000, total_env_steps=16000)  # fmt: skip
    geometry = TaskGeometry.of(get_mujoco_task(TASK))
    update_s = time_updates(config, geometry)
    acting_s = time_acting(config, geometry)
    learner = time_learner(config)
    peak_mb = peak_memory_gb() * 1024
    lines = [
        "# SAC behaviour learner throughput", "",
        f"Machine: {machine()}.", "",
        f"Task {TASK}, {config.num_envs} environments, batch {config.batch_size}, hidden "
        f"{config.hidden} (two layers, actor and twin critics), {config.actor} actor, one "
        "update per environment "
        f"step, {config.updates_per_call} updates per compiled call. Written by "
        "`benchmarks/sac_behavior.py`.", "",
        "| part | time | rate |", "|---|---|---|",
        f"| SAC update | {update_s * 1e3:.2f} ms | {1 / update_s:,.0f} updates/s |",
        f"| acting (env step + actor) | {acting_s * 1e6:.0f} us "
        f"| {1 / acting_s:,.0f} env steps/s |",
        f"| learner (train, evaluations included) | {1e3 / learner:.2f} ms per env step "
        f"| {learner:,.0f} env steps/s |",
        "", f"Peak resident memory: {peak_mb:,.0f} MB (replay ring of {config.buffer_size:,} "
        "transitions included).", "",
        "The update is compute-bound: about 0.76 GFLOP (batch 256 through two 256-unit "
        "layers of the actor, the twin critics and their target, forward and backward), so "
        "SAC's one update per environment step, not MuJoCo, sets the learner's rate.",
    ]  # fmt: skip
    text = "\n".join(lines) + "\n"
    Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
