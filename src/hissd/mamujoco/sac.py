"""SAC behaviour learner for the MaMuJoCo tasks (makes the HalfCheetah expert / medium data).

Soft actor-critic (Haarnoja et al., 2018, "Soft Actor-Critic Algorithms and
Applications": twin critics and clipped double-Q, a tanh-squashed Gaussian actor and the
temperature tuned to a target entropy, its Eqs. 5, 7 and 18) over the *joint* action of a
task's agents, with one of two actors (:attr:`SACConfig.actor`):

- ``"decentralised"`` (the default): one MLP, shared by all agents, applied to each
  agent's own :func:`~hissd.mamujoco.env.policy_features` row (its masked local
  observation and one-hot id), giving that agent's tanh-Gaussian action; the joint
  action is the agents' actions stacked, and its log-probability the sum of theirs. The
  offline methods the data train act exactly so (per agent, on the local observation,
  shared weights), so they can imitate it; the paper's data came from HAPPO, whose
  actors are decentralised too. A centralised actor's action depends on joints an agent
  does not see: per-agent BC on such expert data (returns ~2,650-3,100) reached only
  1,358 +- 201 on the source tasks (``results/small-halfcheetah-expert-centralised/``);
- ``"centralised"``: one MLP on every agent's padded observation at once (together they
  cover HalfCheetah's whole state,
  :attr:`~hissd.mamujoco.env.MaMuJoCoEnv.observation_index`), outputting all six joints.
  The earlier data were made so; run configs and checkpoints without the field are
  read as this one (:func:`config_from_record`).

The twin critics are centralised with either actor (the 17-d state and the applied joint
action): centralised training, decentralised execution. The disabled joint's output
never reaches the environment or the critic (the critic sees the *applied* action), and
it is left out of the log-probability and of the entropy target, so the actor spends no
entropy on a joint that does nothing.

MuJoCo steps on the CPU outside JAX, so the environment loop is Python: ``num_envs``
environments step side by side with one compiled actor call per step for all of them.
Everything else is compiled: every ``update_every`` steps one call inserts the new
transitions into the replay buffer (a ring of device arrays in the learner state; it
stores the 17-d global state, from which the observations are a fixed gather) and runs
``update_every * num_envs * updates_per_step`` SAC updates under ``lax.scan``.

HalfCheetah episodes never terminate and all last ``episode_limit`` steps, so the
environments run in *rounds*: all start together, with reset seeds from the seed and
the round, and end together. Evaluations, checkpoints and the resume file fall on round
boundaries, where no environment holds state: a run killed at any point continues from
its last saved round and ends bit-identical to an uninterrupted one. The step limit is a
truncation (the target bootstraps through it); a task that terminates early keeps its
ended environments idle for the rest of the round.

A run directory holds ``config.json`` (config + provenance), ``metrics.jsonl`` (one line
per round), ``evaluations.jsonl`` and ``ckpt_<env steps>.msgpack/.json`` (actor and
critic) at every evaluation, ``resume.msgpack`` (the whole learner state, replay buffer
included) and ``summary.json`` when it stops.

The parts: settings in :mod:`~hissd.mamujoco.sac_config`, the networks and the trained
actor as a policy in :mod:`~hissd.mamujoco.sac_networks`, the learner state, replay ring,
losses and compiled update in :mod:`~hissd.mamujoco.sac_update`, checkpoints in
:mod:`~hissd.mamujoco.sac_checkpoints`; this module holds evaluation and the loop.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from hissd.errors import HissdError
from hissd.finite import STATE_TERM, first_nonfinite_row, refuse_stopped, stop_run, tree_is_finite
from hissd.io import atomic_write_bytes, provenance, write_json
from hissd.locks import one_writer
from hissd.mamujoco.env import MujocoTaskSpec, get_mujoco_task
from hissd.mamujoco.evaluation import SyncEpisodes, make_actor, run_episodes
from hissd.mamujoco.sac_checkpoints import save_checkpoint
from hissd.mamujoco.sac_config import LEGACY_ACTOR, SACConfig
from hissd.mamujoco.sac_networks import policy_for
from hissd.mamujoco.sac_update import TaskGeometry, init_state, make_explore, make_learn
from hissd.progress import progress_bar
from hissd.runs import (
    CONFIG,
    EVALUATIONS,
    METRICS,
    STOPPED,
    SUMMARY,
    append_jsonl,
    check_same_run,
    read_json,
    read_jsonl,
    remove_logs,
    segments_wall,
    truncate_logs,
)


# ------------------------------------------------------------------------------ evaluation
def evaluate(config: SACConfig, spec: MujocoTaskSpec, actor: Any, round_index: int,
             actors: dict) -> dict:  # fmt: skip
    """Sampled and greedy returns of ``eval_episodes`` episodes (batched, as the collector
    plays them); ``actors`` caches the compiled policies across evaluations."""
    out = {}
    for name, stochastic in (("sampled", True), ("greedy", False)):
        policy = policy_for(config, spec, stochastic)
        actors.setdefault(name, make_actor(policy))
        seed = config.seed * 100_003 + round_index  # fresh episodes at every evaluation
        result = run_episodes(policy, actor, spec, config.eval_episodes, seed=seed,
                              actor=actors[name])  # fmt: skip
        out[f"{name}_return"] = float(np.mean(result["returns"]))
        out[f"{name}_return_std"] = float(np.std(result["returns"]))
    return out


# ------------------------------------------------------------------------------ train loop
def _program_key(config: SACConfig) -> SACConfig:
    # the fields that shape the compiled programs (the rest live in the state or the loop)
    return dataclasses.replace(config, seed=0, total_env_steps=0, eval_every_steps=0,
                               eval_episodes=0, init_from=None, target_return=None)  # fmt: skip


_PROGRAMS: dict[tuple, tuple[Callable, Callable]] = {}


def _programs(
    key: SACConfig, spec: MujocoTaskSpec, geometry: TaskGeometry
) -> tuple[Callable, Callable]:
    """``learn`` and ``explore``, compiled once per process for a config and task (runs
    resumed or repeated in one process, e.g. the tests, reuse them)."""
    if (key, spec) not in _PROGRAMS:
        _PROGRAMS[(key, spec)] = (make_learn(key, geometry), make_explore(key, geometry))
    return _PROGRAMS[(key, spec)]


def round_seeds(seed: int, round_index: int, num_envs: int) -> list[int]:
    """The reset seeds of one round's environments (depend on the seed and round only)."""
    sequence = np.random.SeedSequence([seed, round_index])
    return [int(s) for s in sequence.generate_state(num_envs, np.uint32)]


@one_writer("run", "run_dir")
def train(
    config: SACConfig,
    run_dir: str | Path,
    resume: bool = True,
    progress: bool = True,
) -> dict:
    """Train on ``config.task`` until ``total_env_steps`` (or the target return); see the
    module docstring for the files of ``run_dir``. Returns the summary (``summary.json``)."""
    config.check()
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    spec = get_mujoco_task(config.task).with_episode_limit(config.episode_limit)
    geometry = TaskGeometry.of(spec)
    resume_path = run_dir / "resume.msgpack"
    resuming = resume and resume_path.exists()
    state = init_state(dataclasses.replace(config, init_from=None) if resuming else config,
                       geometry)  # fmt: skip
    if resuming:
        refuse_stopped(run_dir)
        recorded = read_json(run_dir / CONFIG, "behaviour run config")["config"]
        _check_same_run(recorded, config, run_dir)
        try:
            state = serialization.from_bytes(state, resume_path.read_bytes())
        except (ValueError, KeyError, TypeError) as e:
            raise HissdError(f"{resume_path}: cannot restore the learner state ({e})") from None
    else:
        write_json(run_dir / CONFIG,
                   {"config": dataclasses.asdict(config), "provenance": provenance()})  # fmt: skip
        remove_logs(run_dir, SUMMARY, STOPPED)
    truncate_logs(run_dir, int(state.rounds), key="round")
    # the env steps of the last checkpoint (the resume file is written with each one)
    saved = int(state.rounds) * config.num_envs * config.episode_limit if resuming else None
    learn, explore = _programs(_program_key(config), spec, geometry)
    envs = SyncEpisodes(spec, config.num_envs)
    eval_actors: dict = {}
    n, limit, chunk_len = config.num_envs, config.episode_limit, config.update_every
    action_size = int(geometry.action_mask.shape[0])
    started = time.perf_counter()
    try:
        with progress_bar(enabled=progress, unit="k steps") as bar:
            job = bar.add_task(f"sac {spec.name}", total=config.total_rounds * n * limit / 1e3,
                               completed=int(state.rounds) * n * limit / 1e3)  # fmt: skip
            while int(state.rounds) < config.total_rounds:
                r = int(state.rounds)
                _, states = envs.reset(round_seeds(config.seed, r, n))
                alive = np.ones(n, bool)
                returns = np.zeros(n)
                round_key = jax.random.fold_in(jax.random.PRNGKey(config.seed + 1), r)
                metrics = []
                chunk = _empty_chunk(chunk_len * n, spec.state_size, action_size)
                for t in range(limit):
                    env_steps = (r * limit + t) * n
                    actions = np.asarray(explore(state.actor, states,
                                                 jax.random.fold_in(round_key, t),
                                                 env_steps < config.random_steps))
                    step = envs.step(actions.reshape(n, spec.num_agents, spec.action_dim))
                    rows = slice((t % chunk_len) * n, (t % chunk_len + 1) * n)
                    chunk["state"][rows] = states
                    chunk["action"][rows] = actions
                    chunk["reward"][rows] = np.where(alive, step.reward, 0.0)
                    chunk["next_state"][rows] = step.state
                    chunk["terminated"][rows] = step.terminated
                    if not alive.all():  # an episode ended early (not on HalfCheetah)
                        _overwrite_dead(chunk, rows, alive)
                    returns += np.where(alive, step.reward, 0.0)
                    alive &= ~step.terminated
                    states = step.state
                    if (t + 1) % chunk_len == 0:
                        state, m = learn(state, {k: jnp.asarray(v) for k, v in chunk.items()})
                        metrics.append(m)
                        # before MuJoCo is stepped with the new actor's actions
                        _stop_if_nonfinite(run_dir, state, m, saved, resume_path)
                state = state.replace(rounds=jnp.int32(r + 1))
                env_steps = (r + 1) * n * limit
                wall = time.perf_counter() - started
                row = {k: float(np.mean([float(m[k]) for m in metrics])) for k in metrics[0]}
                append_jsonl(run_dir / METRICS, {**row, "round": r + 1, "env_steps": env_steps,
                                                 "updates": int(state.updates),
                                                 "train_return": float(np.mean(returns))})
                bar.update(job, completed=env_steps / 1e3)
                last = (r + 1) == config.total_rounds
                if (r + 1) % config.rounds_per_eval and not last:
                    continue
                evaluation = {"round": r + 1, "env_steps": env_steps,
                              "updates": int(state.updates),
                              **evaluate(config, spec, state.actor, r + 1, eval_actors),
                              "train_return": float(np.mean(returns)), "wall_s": wall}
                save_checkpoint(run_dir, state, config, env_steps, evaluation)
                atomic_write_bytes(resume_path, serialization.to_bytes(jax.device_get(state)))
                saved = env_steps
                append_jsonl(run_dir / EVALUATIONS, evaluation)
                bar.update(job, description=f"sac {spec.name} return "
                                            f"{evaluation['sampled_return']:,.0f}")  # fmt: skip
                if (config.target_return is not None
                        and evaluation["sampled_return"] >= config.target_return):  # fmt: skip
                    break
    finally:
        envs.close()
    return write_summary(run_dir, config)


def _stop_if_nonfinite(run_dir: Path, state: Any, metrics: dict, saved: int | None,
                       resume_path: Path) -> None:  # fmt: skip
    """Stop at a learning step whose losses or new parameters hold a NaN or an infinity."""
    bad = first_nonfinite_row({k: [v] for k, v in jax.device_get(metrics).items()})
    if bad is None and bool(tree_is_finite((state.actor, state.critic))):
        return
    kept = None if saved is None else f"{saved} env steps in {resume_path}"
    stop_run(run_dir, "SAC", int(state.updates), bad[1] if bad else STATE_TERM, kept)


def _empty_chunk(rows: int, state_size: int, action_size: int) -> dict[str, np.ndarray]:
    return {"state": np.zeros((rows, state_size), np.float32),
            "action": np.zeros((rows, action_size), np.float32),
            "reward": np.zeros(rows, np.float32),
            "next_state": np.zeros((rows, state_size), np.float32),
            "terminated": np.zeros(rows, np.float32)}  # fmt: skip


def _overwrite_dead(chunk: dict[str, np.ndarray], rows: slice, alive: np.ndarray) -> None:
    # The ring takes a fixed number of transitions per call (one compiled program), so an
    # environment whose episode already ended contributes a copy of a live one's
    # transition this step (or, when none is alive, repeats the terminal transitions).
    live = np.flatnonzero(alive)
    if not len(live):
        return
    for field in chunk.values():
        block = field[rows]
        block[~alive] = block[live[0]]


def write_summary(run_dir: Path, config: SACConfig) -> dict:
    evaluations = read_jsonl(run_dir / EVALUATIONS)
    best = max(evaluations, key=lambda e: e["sampled_return"])
    summary = dict(task=config.task, learner="sac", env_steps=evaluations[-1]["env_steps"],
                   updates=evaluations[-1]["updates"], wall_s=segments_wall(evaluations), best=best,
                   curve=evaluations)  # fmt: skip
    write_json(run_dir / SUMMARY, summary)
    return summary


def _check_same_run(recorded: dict, config: SACConfig, run_dir: Path) -> None:
    """A run resumes only under the config it was started with (but see ``free``)."""
    # none of these changes the learner's state (evaluations have their own seeds): a
    # run can be extended, evaluated more often, its target moved
    free = {"total_env_steps", "target_return", "eval_episodes", "eval_every_steps",
            "init_from"}  # fmt: skip
    # a run started before the actor option had the centralised actor: resuming it under
    # the new default is refused by name, not by a parameter shape
    check_same_run({"actor": LEGACY_ACTOR, **recorded}, config, run_dir, free)
