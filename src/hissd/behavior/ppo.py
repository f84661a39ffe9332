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

Reads top to bottom: config, state, rollout, GAE, loss, update, evaluation, loop.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import serialization, struct

from hissd.behavior.agents import ActorCritic, make_agent
from hissd.behavior.mappo import load_params as load_mappo
from hissd.behavior.replay import ReplayWriter
from hissd.compilation import jit
from hissd.envs.maps import DEFAULT_EPISODE_LIMIT, OWN_FEATURES, STOP_ACTION, get_map
from hissd.envs.smax import SmaxTask, Transition
from hissd.envs.tokens import observation_tokens, parallel_step_tokens, state_tokens
from hissd.errors import HissdError
from hissd.evaluation import make_evaluator, task_key
from hissd.io import atomic_write_bytes, provenance, write_json
from hissd.progress import progress_bar
from hissd.rollout import make_episode_rollout
from hissd.runs import (
    CONFIG,
    EVALUATIONS,
    METRICS,
    SUMMARY,
    append_jsonl,
    check_same_run,
    read_json,
    read_jsonl,
    remove_logs,
    segments_wall,
    truncate_logs,
)

CHECKPOINT_FORMAT = "hissd-ppo-v2"


@dataclass(frozen=True)
class PPOConfig:
    """Learner settings. Defaults: MAT as in Wen et al. / Mava's SMAX runs (lr 5e-4, 128
    steps per chunk, 5 epochs, clip 0.2), sized for a CPU core."""

    map: str = "3m"
    agent: str = "mat"  # mat | mappo
    seed: int = 0
    num_envs: int = 128  # N environments stepped side by side
    rollout_steps: int = 128  # T steps per environment and update
    total_env_steps: int = 20_000_000
    hidden: int = 64
    entity_width: int = 32  # per-entity embedding width (see DeepSetEncoder)
    heads: int = 1
    blocks: int = 1
    lr: float = 5e-4
    anneal_lr: bool = False  # linear to 0 over total_env_steps; off so a run can be extended
    epochs: int = 5
    minibatches: int = 2
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    entropy_coef: float = 0.01
    value_coef: float = 0.5
    max_grad_norm: float = 0.5
    episode_limit: int = DEFAULT_EPISODE_LIMIT
    eval_every_steps: int = 500_000
    eval_episodes: int = 256
    replay_episodes: int = 128  # sampled-policy episodes kept at each evaluation
    init_from: str | None = None  # a checkpoint of this learner or of the MAPPO one
    target_win_rate: float | None = None  # stop once the sampled win rate reaches it
    compile: str = "optimized"

    @property
    def steps_per_update(self) -> int:
        return self.num_envs * self.rollout_steps

    @property
    def updates_per_call(self) -> int:
        return max(1, round(self.eval_every_steps / self.steps_per_update))

    @property
    def total_updates(self) -> int:
        return max(1, math.ceil(self.total_env_steps / self.steps_per_update))


def agent_for(config: PPOConfig) -> ActorCritic:
    return make_agent(config.agent, config.hidden, config.entity_width, config.heads,
                      config.blocks)


# ----------------------------------------------------------------------------------- state
@struct.dataclass
class LearnerState:
    """Everything a run needs to continue (all arrays; environments batched over ``N``)."""

    params: Any
    opt_state: Any
    env_state: Any
    transition: Transition
    last_actions: jax.Array  # [N, K], -1 at an episode's first step
    key: jax.Array
    update: jax.Array
    env_steps: jax.Array


def _optimizer(config: PPOConfig) -> optax.GradientTransformation:
    lr: Any = config.lr
    if config.anneal_lr:
        lr = optax.linear_schedule(
            config.lr, 0.0, config.total_updates * config.epochs * config.minibatches
        )
    return optax.chain(optax.clip_by_global_norm(config.max_grad_norm), optax.adam(lr, eps=1e-5))


def _where_done(done: jax.Array, new: Any, old: Any) -> Any:
    """Per environment: ``new`` where ``done`` else ``old`` (any pytree batched over N)."""
    return jax.tree.map(
        lambda a, b: jnp.where(done.reshape(done.shape + (1,) * (a.ndim - 1)), a, b), new, old
    )


def init_state(config: PPOConfig, task: SmaxTask, agent: ActorCritic) -> LearnerState:
    """Fresh parameters (or ``init_from``'s), optimiser and ``N`` reset environments."""
    key = jax.random.PRNGKey(config.seed)
    key, init_key, reset_key = jax.random.split(key, 3)
    layout = task.layout()
    env_state, transition = jax.vmap(task.reset)(jax.random.split(reset_key, config.num_envs))
    # SMAX's reset returns some weakly typed arrays that its step returns strongly typed;
    # left as they are, the compiled training call would be compiled a second time
    env_state = jax.tree.map(lambda x: jnp.asarray(x, dtype=x.dtype), env_state)
    k = task.num_agents
    tokens = observation_tokens(layout, transition.obs[0], jnp.full((k,), -1))
    states = state_tokens(layout, transition.world_state[0])
    params = agent.init(init_key, tokens, states)
    if config.init_from:
        params = load_params(config.init_from, params)
    return LearnerState(
        params=params,
        opt_state=_optimizer(config).init(params),
        env_state=env_state,
        transition=transition,
        last_actions=jnp.full((config.num_envs, k), -1, jnp.int32),
        key=key,
        update=jnp.zeros((), jnp.int32),
        env_steps=jnp.zeros((), jnp.int32),
    )


# ----------------------------------------------------------------------------- the program
def make_train(config: PPOConfig, task: SmaxTask, agent: ActorCritic):
    """``train(state, updates) -> (state, metrics)``: ``updates`` PPO updates in one
    compiled call (``updates`` is static); metrics are per update, stacked."""
    layout = task.layout()
    n, t_len = config.num_envs, config.rollout_steps
    optimizer = _optimizer(config)
    batched_states = jax.vmap(lambda s: state_tokens(layout, s))

    def rollout_step(carry, _):
        params, env_state, tr, last, key = carry
        key, act_key, step_key, reset_key = jax.random.split(key, 4)
        tokens, avail = parallel_step_tokens(layout, tr.obs, last, tr.avail_actions)
        states = batched_states(tr.world_state)
        actions, log_prob, value = jax.vmap(agent.sample, in_axes=(None, 0, 0, 0, 0))(
            params, tokens, avail, states, jax.random.split(act_key, n)
        )
        actions = jnp.where(tokens.agent_alive, actions, STOP_ACTION)
        next_env, next_tr = jax.vmap(task.step)(jax.random.split(step_key, n), env_state, actions)
        truncated = next_tr.done & ~next_tr.battle_over

        def cut_value():
            cut_tokens, _ = parallel_step_tokens(layout, next_tr.obs, actions,
                                                 next_tr.avail_actions)  # fmt: skip
            cut_states = batched_states(next_tr.world_state)
            return jax.vmap(agent.value, in_axes=(None, 0, 0))(params, cut_tokens, cut_states)

        # only the steps where an episode hit the step limit pay for a second value pass
        cut = jax.lax.cond(truncated.any(), cut_value, lambda: jnp.zeros_like(value))
        reset_env, reset_tr = jax.vmap(task.reset)(jax.random.split(reset_key, n))
        done = next_tr.done
        step = dict(
            obs=tr.obs, world_state=tr.world_state, avail=tr.avail_actions, last=last,
            actions=actions, log_prob=log_prob, value=value, reward=next_tr.reward,
            done=done, terminal=next_tr.battle_over, cut_value=cut,
            won=done & next_tr.won,
        )  # fmt: skip
        carry = (
            params,
            _where_done(done, reset_env, next_env),
            _where_done(done, reset_tr, next_tr),
            jnp.where(done[:, None], -1, actions),
            key,
        )
        return carry, step

    def tokens_of(batch):
        """Tokens, state tokens and padded availability of a flat batch of steps."""
        tokens, avail = parallel_step_tokens(layout, batch["obs"], batch["last"], batch["avail"])
        return tokens, avail, batched_states(batch["world_state"])

    def loss_fn(params, batch):
        """Clipped surrogate + value regression - entropy (Schulman et al., 2017, Eq. 7, 9)."""
        tokens, avail, states = tokens_of(batch)
        log_prob, entropy, value = jax.vmap(agent.evaluate, in_axes=(None, 0, 0, 0, 0))(
            params, tokens, avail, states, batch["actions"]
        )
        acting = tokens.agent_alive.astype(jnp.float32)
        real = tokens.agent_mask.astype(jnp.float32)
        ratio = jnp.exp(log_prob - batch["log_prob"])
        adv = batch["advantages"]
        clipped_ratio = jnp.clip(ratio, 1 - config.clip, 1 + config.clip)
        surrogate = jnp.minimum(ratio * adv, clipped_ratio * adv)
        acting_count = jnp.maximum(acting.sum(), 1.0)
        policy_loss = -(surrogate * acting).sum() / acting_count
        # every agent's value is trained (a dead agent's value still bootstraps its last step)
        value_loss = 0.5 * (((value - batch["returns"]) ** 2) * real).sum() / real.sum()
        entropy_mean = (entropy * acting).sum() / acting_count
        loss = policy_loss + config.value_coef * value_loss - config.entropy_coef * entropy_mean
        approx_kl = (((ratio - 1) - jnp.log(ratio)) * acting).sum() / acting_count
        clipped = ((jnp.abs(ratio - 1) > config.clip) * acting).sum() / acting_count
        return loss, dict(policy_loss=policy_loss, value_loss=value_loss, entropy=entropy_mean,
                          approx_kl=approx_kl, clip_fraction=clipped)  # fmt: skip

    def one_update(state: LearnerState, _):
        carry = (state.params, state.env_state, state.transition, state.last_actions, state.key)
        (params, env_state, tr, last, key), traj = jax.lax.scan(
            rollout_step, carry, None, length=t_len
        )
        tokens, _ = parallel_step_tokens(layout, tr.obs, last, tr.avail_actions)
        last_value = jax.vmap(agent.value, in_axes=(None, 0, 0))(
            params, tokens, batched_states(tr.world_state)
        )
        advantages = gae(
            traj["reward"], traj["value"], traj["done"], traj["terminal"], traj["cut_value"],
            last_value, config.gamma, config.gae_lambda,
        )  # fmt: skip
        returns = advantages + traj["value"]
        alive = traj["obs"][..., -OWN_FEATURES] > 0  # own health > 0
        mask = alive.astype(jnp.float32)
        mean = (advantages * mask).sum() / jnp.maximum(mask.sum(), 1.0)
        std = jnp.sqrt((((advantages - mean) ** 2) * mask).sum() / jnp.maximum(mask.sum(), 1.0))
        data = {name: traj[name] for name in ("obs", "world_state", "avail", "last", "actions",
                                              "log_prob")}  # fmt: skip
        data["advantages"] = (advantages - mean) / (std + 1e-8)
        data["returns"] = returns
        data = jax.tree.map(lambda x: x.reshape(n * t_len, *x.shape[2:]), data)

        def epoch(carry, epoch_key):
            order = jax.random.permutation(epoch_key, n * t_len).reshape(config.minibatches, -1)

            def minibatch(carry, idx):
                params, opt_state = carry
                grads, metrics = jax.grad(loss_fn, has_aux=True)(
                    params, jax.tree.map(lambda x: x[idx], data)
                )
                updates, opt_state = optimizer.update(grads, opt_state, params)
                return (optax.apply_updates(params, updates), opt_state), metrics

            return jax.lax.scan(minibatch, carry, order)

        key, perm_key = jax.random.split(key)
        (params, opt_state), metrics = jax.lax.scan(
            epoch, (params, state.opt_state), jax.random.split(perm_key, config.epochs)
        )
        metrics = jax.tree.map(jnp.mean, metrics)
        episodes = traj["done"].sum()
        metrics.update(
            episodes=episodes,
            wins=traj["won"].sum(),
            train_return=(traj["reward"].sum() / jnp.maximum(episodes, 1)),
        )
        new_state = LearnerState(
            params=params, opt_state=opt_state, env_state=env_state, transition=tr,
            last_actions=last, key=key, update=state.update + 1,
            env_steps=state.env_steps + n * t_len,
        )  # fmt: skip
        return new_state, metrics

    def train(state: LearnerState, updates: int):
        return jax.lax.scan(one_update, state, None, length=updates)

    return jit(train, config.compile, static_argnums=1, donate_argnums=0)


# ------------------------------------------------------------------------------------- GAE
def gae(
    reward: jax.Array, value: jax.Array, done: jax.Array, terminal: jax.Array,
    cut_value: jax.Array, last_value: jax.Array, gamma: float, lam: float,
) -> jax.Array:  # fmt: skip
    """Generalised advantage estimation over auto-reset chunks (Schulman et al., 2016, Eq. 16).

    ``reward``, ``done``, ``terminal``: ``[T, N]``; ``value``, ``cut_value``: ``[T, N, K]``;
    ``last_value``: ``[N, K]``, the value after the chunk. Where an episode ends at step
    ``t`` the recursion restarts: the next value is ``0`` after a terminal and
    ``cut_value[t]`` after a step-limit cut, never the next episode's first value.
    """
    next_value = jnp.concatenate([value[1:], last_value[None]], axis=0)
    end = done[..., None]
    bootstrap = jnp.where(end, jnp.where(terminal[..., None], 0.0, cut_value), next_value)
    delta = reward[..., None] + gamma * bootstrap - value
    continues = gamma * lam * (1.0 - end.astype(value.dtype))

    def backward(next_adv, xs):
        d, c = xs
        adv = d + c * next_adv
        return adv, adv

    _, adv = jax.lax.scan(backward, jnp.zeros_like(last_value), (delta, continues), reverse=True)
    return adv


# ----------------------------------------------------------------------------- checkpoints
def save_checkpoint(
    directory: Path, state: LearnerState, config: PPOConfig, agent: ActorCritic, evaluation: dict
) -> Path:
    """``ckpt_<update>.msgpack`` (the acting policy's parameters) and its ``.json``."""
    update = int(state.update)
    path = directory / f"ckpt_{update:05d}.msgpack"
    params = jax.device_get(agent.policy_params(state.params))
    atomic_write_bytes(path, serialization.msgpack_serialize(serialization.to_state_dict(params)))
    meta = {"format": CHECKPOINT_FORMAT, "update": update, "env_steps": int(state.env_steps),
            "agent": config.agent, "centralised": agent.centralised,
            "config": dataclasses.asdict(config), "evaluation": evaluation}  # fmt: skip
    write_json(path.with_suffix(".json"), meta)
    return path


def _policy_template(agent: ActorCritic, task: SmaxTask):
    def init():
        _, tr = task.reset(jax.random.PRNGKey(0))
        layout = task.layout()
        tokens = observation_tokens(layout, tr.obs, jnp.full((task.num_agents,), -1))
        return agent.policy_params(agent.init(jax.random.PRNGKey(0), tokens,
                                              state_tokens(layout, tr.world_state)))  # fmt: skip

    return jax.eval_shape(init)


def _restore(path: Path, template: Any, what: str) -> Any:
    try:
        raw = serialization.msgpack_restore(path.read_bytes())
        restored = serialization.from_state_dict(template, raw)
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise HissdError(f"{path}: cannot read {what} ({e})") from None
    for got, want in zip(jax.tree.leaves(restored), jax.tree.leaves(template), strict=True):
        if np.shape(got) != np.shape(want):
            raise HissdError(f"{path}: a parameter has shape {np.shape(got)}, expected "
                             f"{np.shape(want)} (checkpoint of another network size?)")  # fmt: skip
    return restored


def load_params(path: str | Path, template: Any) -> Any:
    """Learner parameters from a checkpoint of this learner (policy params, plus a fresh
    critic where the agent's policy holds none) or of the episode-batch MAPPO learner."""
    path = Path(path)
    meta = _read_meta(path.with_suffix(".json"))
    if meta.get("format") != CHECKPOINT_FORMAT:  # a MAPPO-v1 checkpoint: actor + critic
        if set(template) != {"actor", "critic"}:
            raise HissdError(f"{path}: a MAPPO checkpoint cannot start a "
                             f"{meta.get('agent', 'MAT')} learner")  # fmt: skip
        actor, critic = load_mappo(path, template["actor"], template["critic"])
        return {"actor": actor, "critic": critic}
    if set(template) == {"actor", "critic"}:
        if meta.get("agent") != "mappo":
            raise HissdError(f"{path}: field 'agent' is {meta.get('agent')!r}, expected 'mappo'")
        return {"actor": _restore(path, template["actor"], "checkpoint"),
                "critic": template["critic"]}  # fmt: skip
    if meta.get("agent") != "mat":
        raise HissdError(f"{path}: field 'agent' is {meta.get('agent')!r}, expected 'mat'")
    return _restore(path, template, "checkpoint")


def _read_meta(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise HissdError(f"{path}: cannot read checkpoint metadata ({e})") from None


def checkpoint_config(path: str | Path) -> tuple[dict, PPOConfig]:
    """``(metadata, config of the run)`` of a checkpoint of this learner."""
    path = Path(path)
    meta = _read_meta(path.with_suffix(".json"))
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise HissdError(f"{path.with_suffix('.json')}: field 'format' is "
                         f"{meta.get('format')!r}, expected {CHECKPOINT_FORMAT!r}")  # fmt: skip
    fields = {f.name for f in dataclasses.fields(PPOConfig)}
    return meta, PPOConfig(**{k: v for k, v in meta["config"].items() if k in fields})


def load_policy(path: str | Path):
    """``(policy, params)`` of a checkpoint of this learner, ready for the evaluator."""
    path = Path(path)
    _, config = checkpoint_config(path)
    agent = agent_for(config)
    task = SmaxTask(get_map(config.map))
    params = _restore(path, _policy_template(agent, task), "behaviour checkpoint")
    return agent.policy(), params


# ------------------------------------------------------------------------------ train loop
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
        recorded = read_json(run_dir / CONFIG, "behaviour run config")["config"]
        _check_same_run(recorded, config, run_dir)
        state = serialization.from_bytes(state, resume_path.read_bytes())
    else:
        write_json(run_dir / CONFIG,
                   {"config": dataclasses.asdict(config), "provenance": provenance()})  # fmt: skip
        remove_logs(run_dir, SUMMARY)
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


