"""Evaluation (and episode recording) of a continuous policy on MaMuJoCo tasks, beside the
SMAX evaluator of :mod:`hissd.evaluation` and with its result record
(:class:`~hissd.evaluation.EvalResult`, ``metric = "return"``), so run records, reports,
curves and the marl-eval export read it unchanged.

MuJoCo runs on the CPU outside JAX, so episodes cannot be vmapped into one program as
SMAX's are. Instead the policy (:mod:`hissd.mamujoco.policy`) is jit-compiled once and
batched over all episodes: each step, one call acts for every agent of every episode,
then every episode's environment steps. Two ways to hold the environments:

- ``"sync"``: a list of environments stepped in this process (the default: measured
  faster here, ``benchmarks/results/mamujoco_evaluator.md``);
- ``"workers"``: worker processes, each stepping a slice of the episodes (the shape of
  ``gymnasium.vector.AsyncVectorEnv``, with several environments per process), talking
  over pipes; it pays off only with idle cores to spread the physics over.

The paper's protocol (docs/design.md section 7): 32 episodes of 1000 steps per task; the metric is
the average episode return. Same policy, parameters, task, episode count and seed give
the same result, whichever vectorisation runs them. This module never trains anything.
"""

from __future__ import annotations

import contextlib
import itertools
import multiprocessing
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from hissd.cores import available_cores
from hissd.errors import HissdError
from hissd.evaluation import EvalResult
from hissd.mamujoco.env import MaMuJoCoEnv, MujocoTaskSpec, get_mujoco_task, make_env
from hissd.mamujoco.policy import ContinuousPolicy, Params
from hissd.progress import progress_bar

VECTORISATIONS = ("sync", "workers")
DEFAULT_VECTORISATION = "sync"  # benchmarks/results/mamujoco_evaluator.md
# spawn: a worker starts a fresh interpreter, so no JAX thread state is forked (forking
# from a forkserver that preloads this package's environments is faster to start but
# forks JAX, which jaxmarl's import brings in, and JAX warns of deadlocks). The price is
# one import of hissd.envs per worker (~6 s of a busy core), paid once per pool.
START_METHOD = "spawn"


def episode_seeds(seed: int, task: str, episodes: int) -> list[int]:
    """The reset seed of each episode: depends on the seed, the task name and the episode
    index only (as :func:`hissd.evaluation.task_key`), so adding tasks or episodes never
    changes the others."""
    sequence = np.random.SeedSequence([seed, zlib.crc32(task.encode())])
    return [int(s) for s in sequence.generate_state(episodes, np.uint32)]


def policy_key(seed: int, task: str) -> jax.Array:
    """The policy's random key for one task (sampled actions; greedy policies ignore it)."""
    return jax.random.fold_in(jax.random.PRNGKey(seed), zlib.crc32(task.encode()))


# ------------------------------------------------------------------ vectorised episodes
@dataclass
class Steps:
    """One step of N environments: observations ``[N, K, O]``, rewards ``[N]``,
    ``terminated`` / ``truncated`` ``[N]``, global states ``[N, S]``, applied actions
    ``[N, K, A]``."""

    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    state: np.ndarray
    applied: np.ndarray


def _reset_all(envs: Sequence[MaMuJoCoEnv], seeds: Sequence[int]) -> tuple[np.ndarray, ...]:
    out = [env.reset(seed=s) for env, s in zip(envs, seeds, strict=True)]
    return np.stack([o for o, _ in out]), np.stack([i["state"] for _, i in out])


def _step_all(envs: Sequence[MaMuJoCoEnv], actions: np.ndarray) -> tuple[np.ndarray, ...]:
    out = [env.step(a) for env, a in zip(envs, actions, strict=True)]
    return (np.stack([o[0] for o in out]), np.array([o[1] for o in out]),
            np.array([o[2] for o in out]), np.array([o[3] for o in out]),
            np.stack([o[4]["state"] for o in out]),
            np.stack([o[4]["applied_action"] for o in out]))  # fmt: skip


class SyncEpisodes:
    """N environments of one task, stepped one after another in this process."""

    def __init__(self, spec: MujocoTaskSpec, num_envs: int):
        self.spec, self.num_envs = spec, num_envs
        self.envs = [make_env(spec) for _ in range(num_envs)]

    def reset(self, seeds: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        return _reset_all(self.envs, seeds)

    def step(self, actions: np.ndarray) -> Steps:
        return Steps(*_step_all(self.envs, actions))

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _worker(connection: Any, spec: MujocoTaskSpec, num_envs: int) -> None:
    # One worker process: its slice of the environments, commands over the pipe. Nothing
    # here touches JAX.
    envs = [make_env(spec) for _ in range(num_envs)]
    try:
        while True:
            command, payload = connection.recv()
            if command == "reset":
                connection.send(_reset_all(envs, payload))
            elif command == "step":
                connection.send(_step_all(envs, payload))
            else:
                break
    except (EOFError, KeyboardInterrupt):
        pass
    finally:
        for env in envs:
            env.close()
        connection.close()


class WorkerEpisodes:
    """N environments of one task spread over ``workers`` processes (started with
    :data:`START_METHOD`), each stepping its slice; actions and results travel over pipes
    (pickled in memory, never to disk)."""

    def __init__(self, spec: MujocoTaskSpec, num_envs: int, workers: int):
        if workers < 1:
            raise HissdError(f"workers: expected at least 1, got {workers}")
        self.spec, self.num_envs = spec, num_envs
        workers = min(workers, num_envs)
        bounds = np.linspace(0, num_envs, workers + 1).astype(int)
        self.slices = [slice(a, b) for a, b in itertools.pairwise(bounds)]
        context = multiprocessing.get_context(START_METHOD)
        self.connections, self.processes = [], []
        for part in self.slices:
            ours, theirs = context.Pipe()
            process = context.Process(target=_worker, args=(theirs, spec, part.stop - part.start),
                                      daemon=True)  # fmt: skip
            process.start()
            theirs.close()
            self.connections.append(ours)
            self.processes.append(process)

    def _gather(self, command: str, payloads: Sequence[Any]) -> list[np.ndarray]:
        for connection, payload in zip(self.connections, payloads, strict=True):
            connection.send((command, payload))
        parts = [connection.recv() for connection in self.connections]
        return [np.concatenate(field) for field in zip(*parts, strict=True)]

    def reset(self, seeds: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        obs, state = self._gather("reset", [list(seeds[s]) for s in self.slices])
        return obs, state

    def step(self, actions: np.ndarray) -> Steps:
        return Steps(*self._gather("step", [actions[s] for s in self.slices]))

    def close(self) -> None:
        for connection in self.connections:
            with contextlib.suppress(BrokenPipeError, OSError):
                connection.send(("close", None))
            connection.close()
        for process in self.processes:
            process.join(timeout=5)


def make_episodes(
    spec: MujocoTaskSpec, num_envs: int, vector: str = DEFAULT_VECTORISATION,
    workers: int | None = None,
) -> SyncEpisodes | WorkerEpisodes:  # fmt: skip
    """``num_envs`` environments of ``spec`` held as ``vector`` says (see the module
    docstring); ``workers`` defaults to the cores this process may use."""
    if vector == "sync":
        return SyncEpisodes(spec, num_envs)
    if vector == "workers":
        return WorkerEpisodes(spec, num_envs, workers or len(available_cores()))
    raise HissdError(f"vector {vector!r}: expected one of {', '.join(VECTORISATIONS)}")


# ------------------------------------------------------------------------ the episode loop
def make_actor(policy: ContinuousPolicy):
    """``actor(params, obs [N, K, O], feature_mask [K, F], key, t) -> actions [N, K, A]``,
    jit-compiled once per batch shape (so once for all tasks of a set): the policy's
    features (:func:`~hissd.mamujoco.env.policy_features`), the policy and the per-step
    key in one call, so each step costs one dispatch."""

    @jax.jit
    def actor(params: Params, obs: jax.Array, feature_mask: jax.Array, key: jax.Array,
              t: jax.Array) -> jax.Array:  # fmt: skip
        k, o = obs.shape[-2:]
        ids = jnp.broadcast_to(jnp.eye(k, dtype=obs.dtype), (*obs.shape[:-1], k))
        features = jnp.concatenate([obs * feature_mask[:, :o], ids], axis=-1)
        return policy.act(params, features, feature_mask, jax.random.fold_in(key, t))

    return actor


def run_episodes(
    policy: ContinuousPolicy,
    params: Params,
    task: MujocoTaskSpec | str,
    episodes: int = 32,
    seed: int = 0,
    vector: str = DEFAULT_VECTORISATION,
    workers: int | None = None,
    record: bool = False,
    actor: Any = None,
) -> dict[str, np.ndarray]:
    """Play ``episodes`` episodes of ``task`` with the policy batched over all of them.

    Returns per-episode ``returns`` ``[N]``, ``lengths`` ``[N]``, ``clipped`` (action values
    the policy gave outside [-1, 1], clipped by the environment) and, with ``record``, the
    episode arrays in the dataset convention (:mod:`hissd.mamujoco.data`): ``obs``
    ``[N, T+1, K, O]``, ``state`` ``[N, T+1, S]``, ``actions`` (the applied actions)
    ``[N, T, K, A]``, ``reward`` and ``terminated`` ``[N, T]``, with ``T`` the episode
    limit. ``actor`` (:func:`make_actor`) reuses one compiled policy across calls.
    """
    spec = get_mujoco_task(task)
    steps_max = spec.episode_limit
    actor = actor or make_actor(policy)
    mask = jnp.asarray(spec.feature_mask())
    key = policy_key(seed, spec.name)
    k, o, a = spec.num_agents, spec.obs_size, spec.action_dim
    envs = make_episodes(spec, episodes, vector, workers)
    try:
        obs, state = envs.reset(episode_seeds(seed, spec.name, episodes))
        returns = np.zeros(episodes)
        lengths = np.zeros(episodes, np.int64)
        alive = np.ones(episodes, bool)
        clipped = 0
        if record:
            out = {"obs": np.zeros((episodes, steps_max + 1, k, o), np.float32),
                   "state": np.zeros((episodes, steps_max + 1, spec.state_size), np.float32),
                   "actions": np.zeros((episodes, steps_max, k, a), np.float32),
                   "reward": np.zeros((episodes, steps_max), np.float32),
                   "terminated": np.zeros((episodes, steps_max), np.uint8)}  # fmt: skip
            out["obs"][:, 0], out["state"][:, 0] = obs, state
        for t in range(steps_max):
            actions = np.asarray(actor(params, obs, mask, key, t))
            clipped += int(np.sum(np.abs(actions[alive]) > 1.0))
            # every environment steps; a finished episode's results are ignored (episodes
            # end together on HalfCheetah, which only truncates)
            result = envs.step(actions)
            reward = np.where(alive, result.reward, 0.0)
            returns += reward
            lengths += alive
            if record:
                live = np.flatnonzero(alive)
                out["obs"][live, t + 1] = result.obs[live]
                out["state"][live, t + 1] = result.state[live]
                out["actions"][live, t] = result.applied[live]
                out["reward"][live, t] = result.reward[live]
                out["terminated"][live, t] = result.terminated[live]
            obs = np.where(alive[:, None, None], result.obs, obs)
            alive &= ~(result.terminated | result.truncated)
            if not alive.any():
                break
    finally:
        envs.close()
    summary = {"returns": returns, "lengths": lengths, "clipped": np.int64(clipped)}
    return {**summary, **out} if record else summary


def evaluate_mujoco(
    policy: ContinuousPolicy,
    params: Params,
    task: MujocoTaskSpec | str,
    episodes: int = 32,
    seed: int = 0,
    vector: str = DEFAULT_VECTORISATION,
    workers: int | None = None,
    actor: Any = None,
) -> EvalResult:
    """The average return of ``episodes`` episodes of ``task`` as an
    :class:`~hissd.evaluation.EvalResult` with ``metric = "return"`` (``won`` all False,
    ``win_rate`` 0; ``invalid_actions`` counts action values clipped into [-1, 1])."""
    spec = get_mujoco_task(task)
    out = run_episodes(policy, params, spec, episodes, seed, vector, workers, actor=actor)
    return EvalResult(
        task=spec.name,
        win_rate=0.0,
        mean_return=float(np.mean(out["returns"])),
        mean_length=float(np.mean(out["lengths"])),
        won=np.zeros(episodes, bool),
        returns=out["returns"].astype(np.float32),
        lengths=out["lengths"].astype(np.int32),
        invalid_actions=int(out["clipped"]),
        metric="return",
    )


def evaluate_mujoco_tasks(
    policy: ContinuousPolicy,
    params: Params,
    tasks: Sequence[str | MujocoTaskSpec],
    episodes: int = 32,
    seed: int = 0,
    vector: str = DEFAULT_VECTORISATION,
    workers: int | None = None,
    episode_limit: int | None = None,
    progress: bool = True,
    actor: Any = None,
) -> dict[str, EvalResult]:
    """:func:`evaluate_mujoco` on every task, one after another, with a progress bar;
    ``episode_limit`` shortens every episode (smoke runs and tests); ``actor``
    (:func:`make_actor`) reuses one compiled policy across calls (a trainer's evaluations)."""
    specs = [get_mujoco_task(t) for t in tasks]
    if episode_limit is not None:
        specs = [s.with_episode_limit(episode_limit) for s in specs]
    actor = actor or make_actor(policy)  # one compilation for every task (their shapes agree)
    results: dict[str, EvalResult] = {}
    with progress_bar(enabled=progress, unit="tasks") as bar:
        job = bar.add_task("evaluating", total=len(specs))
        for spec in specs:
            bar.update(job, description=f"evaluating {spec.name}")
            results[spec.name] = evaluate_mujoco(policy, params, spec, episodes, seed, vector,
                                                 workers, actor)  # fmt: skip
            bar.advance(job)
    return results
