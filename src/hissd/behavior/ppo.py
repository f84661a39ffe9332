"""PPO behaviour learner in the PureJaxRL shape (makes the expert / medium / replay data).

``N`` SMAX environments run side by side and restart themselves when an episode ends;
an update collects a fixed-length chunk of ``T`` steps from each, computes GAE and runs
``epochs x minibatches`` clipped-PPO steps (Schulman et al., 2017), all inside one
compiled program; ``lax.scan`` runs many updates per call, so Python is visited only at
evaluations (every ``eval_every_steps`` environment steps). The actor-critic is either
MAPPO-size or MAT-style (:mod:`hissd.behavior.agents`).

Episode boundaries inside a chunk: GAE never bootstraps across them. After a battle's
end (one side wiped out) the next value is 0; after the step limit it is the value of
the observation the episode was cut at, computed only in the steps where some
environment hit the limit.

A run directory holds ``config.json`` (config + provenance), ``metrics.jsonl`` (one line
per update), ``evaluations.jsonl`` and ``ckpt_<update>.msgpack/.json`` at every
evaluation, ``resume.msgpack`` (the whole learner state: parameters, optimiser, every
environment's state, keys), ``replay/`` (episodes of the sampling policy at every
evaluation, the medium-replay data) and ``summary.json`` when it stops. Started again,
a run continues from its last evaluation and ends bit-identical to an uninterrupted run.

The parts: settings in :mod:`~hissd.behavior.ppo_config`, the learner state and the
compiled rollout, GAE, loss and update in :mod:`~hissd.behavior.ppo_update`, checkpoints
in :mod:`~hissd.behavior.ppo_checkpoints`; this module holds evaluation and the loop.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np
from flax import serialization

# read as ppo.CHECKPOINT_FORMAT and ppo.load_policy (hissd.behavior.policies)
from hissd.behavior.ppo_checkpoints import CHECKPOINT_FORMAT as CHECKPOINT_FORMAT
from hissd.behavior.ppo_checkpoints import load_policy as load_policy
from hissd.behavior.ppo_checkpoints import save_checkpoint
from hissd.behavior.ppo_config import PPOConfig, agent_for
from hissd.behavior.ppo_update import init_state, make_train
from hissd.behavior.replay import ReplayWriter
from hissd.envs.smax import SmaxTask
from hissd.evaluation import make_evaluator, task_key
from hissd.finite import STATE_TERM, first_nonfinite_row, refuse_stopped, stop_run, tree_is_finite
from hissd.io import atomic_write_bytes, provenance, write_json
from hissd.locks import one_writer
from hissd.progress import progress_bar
from hissd.rollout import make_episode_rollout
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


# ------------------------------------------------------------------------------ train loop
@one_writer("run", "run_dir")
def train(
    config: PPOConfig,
    run_dir: str | Path,
    resume: bool = True,
    progress: bool = True,
    on_evaluation: Callable[[dict], None] | None = None,
) -> dict:
    """Train on ``config.map`` until ``total_env_steps`` (or the target); see the module
    docstring for the files of ``run_dir``. Returns the summary (also ``summary.json``)."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    task, agent, train_fn, greedy_eval, sampled_eval, replay_rollout = _programs(
        _program_key(config))
    resume_path = run_dir / "resume.msgpack"
    resuming = resume and resume_path.exists()
    # a resumed run's parameters come from its own state: the checkpoint it started from
    # (init_from) need not exist any more, e.g. on another clone
    state = init_state(dataclasses.replace(config, init_from=None) if resuming else config,
                       task, agent)  # fmt: skip
    if resuming:
        refuse_stopped(run_dir)
        recorded = read_json(run_dir / CONFIG, "behaviour run config")["config"]
        _check_same_run(recorded, config, run_dir)
        state = serialization.from_bytes(state, resume_path.read_bytes())
    else:
        write_json(run_dir / CONFIG,
                   {"config": dataclasses.asdict(config), "provenance": provenance()})  # fmt: skip
        remove_logs(run_dir, SUMMARY, STOPPED)
    replay = ReplayWriter(run_dir / "replay", task.spec, config.episode_limit)
    replay.truncate(int(state.update))
    truncate_logs(run_dir, int(state.update), key="update")

    started = time.perf_counter()
    total = config.total_updates
    with progress_bar(enabled=progress, unit="M steps") as bar:
        job = bar.add_task(f"{config.agent} {config.map}", total=total * config.steps_per_update
                           / 1e6, completed=int(state.env_steps) / 1e6)  # fmt: skip
        while int(state.update) < total:
            updates = min(config.updates_per_call, total - int(state.update))
            first = int(state.update)
            state, metrics = train_fn(state, updates)
            metrics = jax.device_get(metrics)
            _stop_if_nonfinite(run_dir, config, metrics, state, first)
            wall = time.perf_counter() - started
            for i in range(updates):
                row = {name: float(v[i]) for name, v in metrics.items()}
                done = first + i + 1
                append_jsonl(run_dir / METRICS,
                             {**row, "update": done, "env_steps": done * config.steps_per_update})
            eval_key = task_key(config.seed, config.map)
            params = agent.policy_params(state.params)
            greedy = jax.device_get(greedy_eval(params, eval_key))
            sampled = jax.device_get(sampled_eval(params, eval_key))
            episodes = float(metrics["episodes"].sum())
            evaluation = dict(
                update=int(state.update), env_steps=int(state.env_steps),
                greedy_win_rate=float(np.mean(greedy["won"])),
                sampled_win_rate=float(np.mean(sampled["won"])),
                sampled_return=float(np.mean(sampled["returns"])),
                train_win_rate=float(metrics["wins"].sum()) / max(episodes, 1.0),
                wall_s=wall,
            )  # fmt: skip
            kept = jax.device_get(replay_rollout(params, jax.random.fold_in(eval_key,
                                                                             int(state.update))))
            replay.append(kept, int(state.update))
            save_checkpoint(run_dir, state, config, agent, evaluation)
            replay.flush()
            atomic_write_bytes(resume_path, serialization.to_bytes(jax.device_get(state)))
            append_jsonl(run_dir / EVALUATIONS, evaluation)
            if on_evaluation:
                on_evaluation(evaluation)
            bar.update(job, completed=int(state.env_steps) / 1e6,
                       description=f"{config.agent} {config.map} win "
                                   f"{evaluation['sampled_win_rate']:.2f}")  # fmt: skip
            if (config.target_win_rate is not None
                    and evaluation["sampled_win_rate"] >= config.target_win_rate):  # fmt: skip
                break
    replay.close()
    return write_summary(run_dir, config)


def _stop_if_nonfinite(run_dir: Path, config: PPOConfig, metrics: dict, state: Any,
                       first: int) -> None:  # fmt: skip
    """Stop at the first update of this call whose metrics, or whose parameters after it,
    hold a NaN or an infinity (nothing of the call is written; the checkpoint of update
    ``first``, written at the end of the previous call, is kept)."""
    bad = first_nonfinite_row(metrics)
    if bad is None and not bool(tree_is_finite(state.params)):
        bad = (len(next(iter(metrics.values()))) - 1, STATE_TERM)
    if bad is not None:
        kept = f"update {first} in {run_dir / 'resume.msgpack'}" if first else None
        stop_run(run_dir, f"{config.agent} on {config.map}", first + bad[0] + 1, bad[1], kept)


def _program_key(config: PPOConfig) -> PPOConfig:
    """``config`` without the settings its compiled programs do not depend on: the seed and
    the evaluation key are arguments, the budget enters only the annealed learning rate,
    the evaluation interval only the static number of updates per call."""
    return dataclasses.replace(
        config, seed=0, init_from=None, target_win_rate=None, eval_every_steps=0,
        total_env_steps=config.total_env_steps if config.anneal_lr else 0,
    )  # fmt: skip


@functools.lru_cache(maxsize=4)
def _programs(key: PPOConfig):
    """``(task, agent, train, greedy evaluator, sampled evaluator, replay rollout)`` of a
    :func:`_program_key`, jitted once per process: a run resumed, extended or repeated in
    the same process (a notebook, the tests) is not traced and compiled again."""
    task = SmaxTask(key.map, key.episode_limit)
    agent = agent_for(key)
    policy = agent.policy()
    return (task, agent, make_train(key, task, agent),
            make_evaluator(policy, task, key.eval_episodes, greedy=True),
            make_evaluator(policy, task, key.eval_episodes, greedy=False),
            jax.jit(make_episode_rollout(policy, task, key.replay_episodes)))  # fmt: skip


def write_summary(run_dir: Path, config: PPOConfig) -> dict:
    evaluations = read_jsonl(run_dir / EVALUATIONS)
    metrics = read_jsonl(run_dir / METRICS)
    best = max(evaluations, key=lambda e: e["sampled_win_rate"])
    summary = dict(map=config.map, agent=config.agent, updates=evaluations[-1]["update"],
                   env_steps=evaluations[-1]["env_steps"], wall_s=segments_wall(evaluations),
                   best=best, curve=evaluations, updates_logged=len(metrics))  # fmt: skip
    write_json(run_dir / SUMMARY, summary)
    return summary


def _check_same_run(recorded: dict, config: PPOConfig, run_dir: Path) -> None:
    """A run resumes only under the config it was started with (but see ``free``)."""
    # none of these changes the learner's state: a run can be extended, its stopping
    # target moved, and the number of kept replay episodes per evaluation changed
    free = {"total_env_steps", "target_win_rate", "replay_episodes", "eval_episodes"}
    check_same_run(recorded, config, run_dir, free)
