"""MaMuJoCo evaluator throughput: environment steps per second with the policy in the loop,
for each way of holding the episodes' environments (hissd.mamujoco.evaluation).

    python benchmarks/mamujoco_evaluator.py [--episodes 32] [--steps 1000] [--workers 1,2]
        [--out benchmarks/results/mamujoco_evaluator.md]

One evaluation is the paper's protocol for one task: 32 episodes of 1000 steps of
HalfCheetah 6x1 (halfcheetah-back-shin: one joint disabled), a shared MLP policy (two
hidden layers of 64, tanh actions) jit-compiled once and batched over the episodes. Rows:

- sync: hissd's list of environments in this process (the evaluator's default);
- gymnasium sync: gymnasium.vector.SyncVectorEnv over the same environments, for
  reference (its batching and autoreset bookkeeping; autoreset disabled);
- workers W: hissd's pool of W processes, each stepping 32/W environments over pipes.
  "start s" is the pool's start (W fresh interpreters importing the environments),
  "steps/s" excludes it, "with start" includes it.

Also the two parts of a sync step alone: the policy call for all 32 episodes, and one
environment step. The policy is compiled before any timing.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from hissd.mamujoco.env import environment_version, get_mujoco_task, make_env
from hissd.mamujoco.evaluation import episode_seeds, make_actor, make_episodes, policy_key
from hissd.mamujoco.policy import MLPPolicy

TASK = "halfcheetah-back-shin"


def machine() -> str:
    model = "unknown cpu"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0))
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return (f"{platform.machine()} {model}, {os.cpu_count()} cpus, this process may use "
            f"{cores} (affinity), load average {load}; jax {jax.__version__} on "
            f"{jax.default_backend()}; {environment_version()}")  # fmt: skip


def play(envs, actor, params, spec, episodes: int, steps: int) -> float:
    """Seconds for ``steps`` steps of every episode, policy in the loop."""
    mask = jnp.asarray(spec.feature_mask())
    key = policy_key(0, spec.name)
    obs, _ = envs.reset(episode_seeds(0, spec.name, episodes))
    start = time.perf_counter()
    for t in range(steps):
        actions = np.asarray(actor(params, obs, mask, key, t))
        obs = envs.step(actions).obs
    return time.perf_counter() - start


class GymSync:
    """gymnasium.vector.SyncVectorEnv behind the evaluator's reset/step interface."""

    def __init__(self, spec, episodes: int):
        import gymnasium

        self.vector = gymnasium.vector.SyncVectorEnv(
            [lambda: make_env(spec)] * episodes,
            autoreset_mode=gymnasium.vector.AutoresetMode.DISABLED,
        )

    def reset(self, seeds):
        obs, info = self.vector.reset(seed=list(seeds))
        return obs, info["state"]

    def step(self, actions):
        obs, *_ = self.vector.step(actions)

        class Out:
            pass

        out = Out()
        out.obs = obs
        return out

    def close(self):
        self.vector.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=32)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--workers", default="1,2")
    parser.add_argument("--out", help="also write the table to this Markdown file")
    parser.add_argument("--note", default="", help="how the machine was shared, for the file")
    parser.add_argument("--no-full", dest="full", action="store_false",
                        help="skip the whole-set evaluation (7 tasks, the default way)")
    args = parser.parse_args()
    spec = get_mujoco_task(TASK).with_episode_limit(args.steps)
    policy = MLPPolicy(hidden=(64, 64))
    params = policy.init(jax.random.PRNGKey(0), spec)
    actor = make_actor(policy)
    n, total = args.episodes, args.episodes * args.steps
    rows = []

    def add(name, seconds, start_s=None):
        with_start = "" if start_s is None else f"{total / (seconds + start_s):,.0f}"
        rows.append((name, "-" if start_s is None else f"{start_s:.1f}", f"{seconds:.2f}",
                     f"{total / seconds:,.0f}", with_start or f"{total / seconds:,.0f}"))

    # compile once, outside every timing
    obs0 = np.zeros((n, spec.num_agents, spec.obs_size), np.float32)
    mask = jnp.asarray(spec.feature_mask())
    key = policy_key(0, spec.name)
    jax.block_until_ready(actor(params, obs0, mask, key, 0))
    start = time.perf_counter()
    for t in range(200):
        np.asarray(actor(params, obs0, mask, key, t))
    policy_us = (time.perf_counter() - start) / 200 * 1e6
    env = make_env(spec)
    env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(2000):
        env.step(np.zeros((spec.num_agents, spec.action_dim)))
    env_us = (time.perf_counter() - start) / 2000 * 1e6

    envs = make_episodes(spec, n, "sync")
    add("sync (hissd, default)", play(envs, actor, params, spec, n, args.steps))
    envs.close()
    envs = GymSync(spec, n)
    add("gymnasium SyncVectorEnv", play(envs, actor, params, spec, n, args.steps))
    envs.close()
    for workers in (int(w) for w in args.workers.split(",") if w):
        start = time.perf_counter()
        envs = make_episodes(spec, n, "workers", workers)
        envs.reset(episode_seeds(0, spec.name, n))  # the workers are up once they answer
        start_s = time.perf_counter() - start
        add(f"workers {workers}", play(envs, actor, params, spec, n, args.steps), start_s)
        envs.close()

    full = ""
    if args.full:
        from hissd.envs import get_task_set
        from hissd.mamujoco.evaluation import evaluate_mujoco_tasks

        task_set = get_task_set("halfcheetah")
        start = time.perf_counter()
        evaluate_mujoco_tasks(policy, params, task_set.tasks, n, episode_limit=args.steps,
                              progress=False)  # fmt: skip
        seconds = time.perf_counter() - start
        steps = len(task_set.tasks) * total
        full = (f"\nThe whole halfcheetah set the default way (`evaluate_mujoco_tasks`, "
                f"{len(task_set.tasks)} tasks x {n} episodes x {args.steps} steps, environment "
                f"construction and the policy's compilation included): {seconds:.1f} s, "
                f"{steps / seconds:,.0f} env steps/s.\n")  # fmt: skip
    lines = [
        "# MaMuJoCo evaluator throughput",
        "",
        f"`python benchmarks/mamujoco_evaluator.py --episodes {n} --steps {args.steps} "
        f"--workers {args.workers}`: one evaluation of {TASK} ({n} episodes x {args.steps} "
        "steps, shared MLP 64-64 policy batched over the episodes, compiled beforehand).",
        "",
        f"machine: {machine()}" + (f". {args.note}" if args.note else ""),
        "",
        f"policy call for all {n} episodes: {policy_us:.0f} us; one environment step: "
        f"{env_us:.0f} us",
        "",
        "| vectorisation | start s | play s | env steps/s | env steps/s with start |",
        "|---|---|---|---|---|",
        *(f"| {' | '.join(row)} |" for row in rows),
    ]
    text = "\n".join(lines) + "\n" + full
    print(text, end="")
    if args.out:
        from hissd.io import atomic_write_text

        atomic_write_text(args.out, text)


if __name__ == "__main__":
    main()
