"""MAPPO behaviour learner for one SMAX map (makes the expert / medium / replay data).

The paper's data came from QMIX; on SMAX on a CPU, MAPPO with parameter sharing learns
faster (see the project's behaviour notes), so this is MAPPO (Yu et al., 2022): a shared
actor, a centralised critic that also reads the world state, clipped PPO with GAE.

The networks read entity tokens (``hissd.envs.tokens``) through a small Deep-Sets
encoder (per-kind embeddings, masked mean and max pooling), so one set of weights acts
on any number of allies and enemies. That allows a curriculum: a 5m policy initialises
5m_vs_6m. Training runs on *episode batches* (B whole episodes per update, the same
rollout the collector uses), so the episodes the learner saw can be kept as
medium-replay data without cutting them at update boundaries.

The parts: the networks and the policy wrapper in :mod:`~hissd.behavior.mappo_networks`,
checkpoints in :mod:`~hissd.behavior.mappo_checkpoints`; this module reads top to bottom:
config, state, loss, update, training loop.
"""

from __future__ import annotations

import dataclasses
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

# read as mappo.CHECKPOINT_FORMAT and mappo.load_mappo_actor (hissd.behavior.policies)
from hissd.behavior.mappo_checkpoints import CHECKPOINT_FORMAT as CHECKPOINT_FORMAT
from hissd.behavior.mappo_checkpoints import load_mappo_actor as load_mappo_actor
from hissd.behavior.mappo_checkpoints import load_params, save_checkpoint, save_resume_state
from hissd.behavior.mappo_networks import Actor, Critic, MappoPolicy
from hissd.behavior.replay import ReplayWriter
from hissd.envs.maps import DEFAULT_EPISODE_LIMIT, STOP_ACTION
from hissd.envs.smax import SmaxTask
from hissd.envs.tokens import episode_tokens, observation_tokens, state_tokens
from hissd.evaluation import make_evaluator, task_key
from hissd.finite import STATE_TERM, first_nonfinite_row, refuse_stopped, stop_run, tree_is_finite
from hissd.io import provenance, write_json
from hissd.locks import one_writer
from hissd.policy import masked_logits
from hissd.progress import progress_bar
from hissd.rollout import make_episode_rollout
from hissd.runs import (
    CONFIG,
    EVALUATIONS,
    METRICS,
    STOPPED,
    SUMMARY,
    append_jsonl,
    read_jsonl,
    remove_logs,
    truncate_logs,
)


@dataclass(frozen=True)
class MappoConfig:
    """MAPPO hyper-parameters (defaults: the recipe that learned SMAX on this CPU)."""

    map: str = "3m"
    seed: int = 0
    episodes_per_update: int = 128  # B whole episodes per PPO update
    total_env_steps: int = 1_000_000
    hidden: int = 128
    lr: float = 2e-3  # annealed linearly to 0
    epochs: int = 4
    minibatches: int = 4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    entropy_coef: float = 0.0
    value_coef: float = 0.5
    max_grad_norm: float = 0.25
    episode_limit: int = DEFAULT_EPISODE_LIMIT
    eval_every: int = 2  # updates between evaluated checkpoints; medium needs a fine curve
    eval_episodes: int = 128
    replay_episodes_per_update: int = 16  # training episodes kept for medium-replay data
    init_from: str | None = None  # checkpoint to start from (curriculum)
    target_win_rate: float | None = None  # stop once the sampled policy's win rate reaches it


# ----------------------------------------------------------------------------------- state
@struct.dataclass
class TrainState:
    actor: Any
    critic: Any
    opt_state: Any
    key: jax.Array
    update: jax.Array
    env_steps: jax.Array


def _optimizer(config: MappoConfig, num_updates: int) -> optax.GradientTransformation:
    steps = num_updates * config.epochs * config.minibatches
    schedule = optax.linear_schedule(config.lr, 0.0, max(steps, 1))
    return optax.chain(
        optax.clip_by_global_norm(config.max_grad_norm), optax.adam(schedule, eps=1e-5)
    )


def estimated_updates(config: MappoConfig, mean_length: float = 20.0) -> int:
    """Number of updates for ``total_env_steps`` (SMAX battles last ~20 steps)."""
    return max(1, int(config.total_env_steps / (config.episodes_per_update * mean_length)))


# ------------------------------------------------------------------------------------ loss
def gae(
    reward: jax.Array, value: jax.Array, terminated: jax.Array, filled: jax.Array,
    gamma: float, lam: float,
) -> jax.Array:  # fmt: skip
    """Generalised advantage estimation over padded episodes (Schulman et al., 2016, Eq. 16).

    ``reward``, ``terminated``, ``filled``: ``[B, T]``; ``value``: ``[B, T, K]`` with the
    value of the observation after the last step at index ``len`` (bootstraps a
    time-limit cut, ignored after a true terminal).
    """
    not_term = (1.0 - terminated)[..., None]
    delta = reward[..., None] + gamma * not_term * value[:, 1:] - value[:, :-1]
    delta = delta * filled[..., None]
    continues = (
        gamma
        * lam
        * not_term
        * jnp.concatenate([filled[:, 1:], jnp.zeros_like(filled[:, :1])], axis=1)[..., None]
    )

    def backward(next_adv, xs):
        d, c = xs
        adv = d + c * next_adv
        return adv, adv

    _, adv = jax.lax.scan(
        backward,
        jnp.zeros_like(delta[:, 0]),
        (jnp.moveaxis(delta, 1, 0), jnp.moveaxis(continues, 1, 0)),
        reverse=True,
    )
    return jnp.moveaxis(adv, 0, 1)


def ppo_loss(
    actor_params, critic_params, actor: Actor, critic: Critic, config: MappoConfig,
    tokens, avail, states, actions, old_log_prob, advantages, returns, mask,
):  # fmt: skip
    """Clipped surrogate + value regression - entropy bonus (Schulman et al., 2017, Eq. 7, 9)."""
    logits = masked_logits(actor.apply(actor_params, tokens), avail)
    log_probs = jax.nn.log_softmax(logits)
    log_prob = jnp.take_along_axis(log_probs, actions[..., None], -1)[..., 0]
    ratio = jnp.exp(log_prob - old_log_prob)
    surrogate = jnp.minimum(
        ratio * advantages, jnp.clip(ratio, 1 - config.clip, 1 + config.clip) * advantages
    )
    # zero the -inf of unavailable actions first: 0 * -inf would poison the gradient
    safe_log_probs = jnp.where(jnp.isfinite(log_probs), log_probs, 0.0)
    entropy = -(jnp.exp(log_probs) * safe_log_probs).sum(-1)
    value = critic.apply(critic_params, tokens, states)
    denom = jnp.maximum(mask.sum(), 1.0)
    policy_loss = -(surrogate * mask).sum() / denom
    value_loss = 0.5 * (((value - returns) ** 2) * mask).sum() / denom
    entropy_mean = (entropy * mask).sum() / denom
    loss = policy_loss + config.value_coef * value_loss - config.entropy_coef * entropy_mean
    approx_kl = (((ratio - 1) - jnp.log(ratio)) * mask).sum() / denom
    return loss, dict(policy_loss=policy_loss, value_loss=value_loss, entropy=entropy_mean,
                      approx_kl=approx_kl)  # fmt: skip


# ---------------------------------------------------------------------------------- update
HORIZON_BUCKETS = (16, 24, 32, 48, 64, 101)


def horizon_for(lengths: np.ndarray, limit: int) -> int:
    """Static time horizon that covers every episode of a batch, plus the final obs.

    Training on the full limit would spend most compute on padding (SMAX battles last
    ~15-30 steps); a few buckets bound the number of compiled shapes.
    """
    need = int(lengths.max()) + 1
    return next((h for h in HORIZON_BUCKETS if h >= need), limit + 1)


def make_update(config: MappoConfig, task: SmaxTask, num_updates: int):
    """``(rollout, learn)``: ``rollout(actor_params, key) -> episodes`` and
    ``learn(state, episodes, key) -> (state, metrics)``, both jit-compiled.

    ``learn`` takes episodes cut to a horizon from :func:`horizon_for` and recompiles
    once per horizon bucket.
    """
    actor, critic = Actor(config.hidden), Critic(config.hidden)
    policy = MappoPolicy(config.hidden)
    rollout = make_episode_rollout(policy, task, config.episodes_per_update, greedy=False)
    optimizer = _optimizer(config, num_updates)
    layout = task.layout()
    b = config.episodes_per_update

    def learn(state: TrainState, episodes: dict[str, jax.Array]):
        key, perm_key = jax.random.split(state.key)
        tokens, states, avail = episode_tokens(
            layout, episodes["obs"], episodes["state"], episodes["actions"],
            episodes["avail_actions"],
        )  # fmt: skip
        filled = episodes["filled"].astype(jnp.float32)
        terminated = episodes["terminated"].astype(jnp.float32)
        valid = (filled[..., None] > 0) & tokens.agent_alive
        # padding steps store action 0, which is unavailable there; stop is always valid
        actions = jnp.where(valid, episodes["actions"], STOP_ACTION)
        logits = masked_logits(actor.apply(state.actor, tokens), avail)
        old_log_prob = jnp.take_along_axis(jax.nn.log_softmax(logits), actions[..., None], -1)
        old_log_prob = old_log_prob[..., 0]
        value = critic.apply(state.critic, tokens, states)  # [B, H, K]
        # index H-1 holds only the observation after the last step of the longest episode
        advantages = gae(
            episodes["reward"][:, :-1], value, terminated[:, :-1], filled[:, :-1],
            config.gamma, config.gae_lambda,
        )  # fmt: skip
        returns = advantages + value[:, :-1]
        mask = valid[:, :-1].astype(jnp.float32)
        adv_mean = (advantages * mask).sum() / mask.sum()
        adv_std = jnp.sqrt((((advantages - adv_mean) ** 2) * mask).sum() / mask.sum())
        advantages = (advantages - adv_mean) / (adv_std + 1e-8)

        def cut(x):
            return jax.tree.map(lambda a: a[:, :-1], x)

        data = (cut(tokens), avail[:, :-1], cut(states), actions[:, :-1],
                old_log_prob[:, :-1], advantages, returns, mask)  # fmt: skip

        def epoch(carry, key):
            order = jax.random.permutation(key, b).reshape(config.minibatches, -1)

            def minibatch(carry, idx):
                params, opt_state = carry
                mb = jax.tree.map(lambda a: a[idx], data)
                grads, metrics = jax.grad(
                    lambda p: ppo_loss(p[0], p[1], actor, critic, config, *mb), has_aux=True
                )(params)
                updates, opt_state = optimizer.update(grads, opt_state, params)
                return (optax.apply_updates(params, updates), opt_state), metrics

            return jax.lax.scan(minibatch, carry, order)

        (params, opt_state), metrics = jax.lax.scan(
            epoch, ((state.actor, state.critic), state.opt_state),
            jax.random.split(perm_key, config.epochs),
        )  # fmt: skip
        metrics = jax.tree.map(jnp.mean, metrics)
        metrics.update(
            train_win_rate=episodes["won"].mean(),
            train_return=(episodes["reward"] * filled).sum(1).mean(),
            mean_length=episodes["length"].mean(),
        )
        new_state = TrainState(
            actor=params[0], critic=params[1], opt_state=opt_state, key=key,
            update=state.update + 1, env_steps=state.env_steps + episodes["length"].sum(),
        )  # fmt: skip
        return new_state, metrics

    return jax.jit(rollout), jax.jit(learn), optimizer


def init_state(config: MappoConfig, task: SmaxTask, optimizer) -> TrainState:
    key = jax.random.PRNGKey(config.seed)
    key, actor_key, critic_key, reset_key = jax.random.split(key, 4)
    layout = task.layout()
    _, tr = task.reset(reset_key)
    tokens = observation_tokens(layout, tr.obs, jnp.full((task.num_agents,), -1))
    states = state_tokens(layout, tr.world_state)
    actor_params = Actor(config.hidden).init(actor_key, tokens)
    critic_params = Critic(config.hidden).init(critic_key, tokens, states)
    if config.init_from:
        actor_params, critic_params = load_params(config.init_from, actor_params, critic_params)
    return TrainState(
        actor=actor_params, critic=critic_params,
        opt_state=optimizer.init((actor_params, critic_params)), key=key,
        update=jnp.zeros((), jnp.int32), env_steps=jnp.zeros((), jnp.int32),
    )  # fmt: skip


# ---------------------------------------------------------------------------- train loop
@one_writer("run", "run_dir")
def train(
    config: MappoConfig,
    run_dir: str | Path,
    resume: bool = True,
    progress: bool = True,
    on_checkpoint: Callable[[dict], None] | None = None,
) -> dict:
    """Train MAPPO on ``config.map``; checkpoints, metrics and replay episodes go in ``run_dir``.

    Each checkpoint is evaluated greedily and stochastically with the vectorised
    evaluator. A killed run started again with ``resume=True`` continues from its last
    checkpoint. Returns the summary that is also written to ``summary.json``.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    task = SmaxTask(config.map, config.episode_limit)
    num_updates = estimated_updates(config)
    rollout_fn, learn_fn, optimizer = make_update(config, task, num_updates)
    state = init_state(config, task, optimizer)
    resume_path = run_dir / "resume.msgpack"
    if resume and resume_path.exists():
        refuse_stopped(run_dir)
        state = serialization.from_bytes(state, resume_path.read_bytes())
    else:
        record = {"config": dataclasses.asdict(config), "provenance": provenance()}
        write_json(run_dir / CONFIG, record)
        remove_logs(run_dir, STOPPED)
    policy = MappoPolicy(config.hidden)
    greedy_eval = make_evaluator(policy, task, config.eval_episodes, greedy=True)
    sampled_eval = make_evaluator(policy, task, config.eval_episodes, greedy=False)
    replay = ReplayWriter(run_dir / "replay", task.spec, config.episode_limit)
    replay.truncate(int(state.update))
    truncate_logs(run_dir, int(state.update), key="update")
    rng = np.random.default_rng(config.seed)

    start_update = int(state.update)
    saved = start_update or None  # the update of the last checkpoint (resume file)
    started = time.perf_counter()
    with progress_bar(enabled=progress, unit="updates") as bar:
        job = bar.add_task(f"MAPPO {config.map}", total=num_updates, completed=start_update)
        while int(state.update) < num_updates:
            rollout_key, key = jax.random.split(state.key)
            state = state.replace(key=key)
            episodes = jax.device_get(rollout_fn(state.actor, rollout_key))
            horizon = horizon_for(episodes["length"], config.episode_limit)
            state, metrics = learn_fn(state, {k: v[:, :horizon] if v.ndim > 1 else v
                                              for k, v in episodes.items()})  # fmt: skip
            metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
            bad = first_nonfinite_row({k: [v] for k, v in metrics.items()})
            if bad is not None or not bool(tree_is_finite((state.actor, state.critic))):
                kept = None if saved is None else f"update {saved} in {resume_path}"
                stop_run(run_dir, f"MAPPO on {config.map}", int(state.update),
                         bad[1] if bad else STATE_TERM, kept)  # fmt: skip
            metrics.update(update=int(state.update), env_steps=int(state.env_steps),
                           wall_s=time.perf_counter() - started)  # fmt: skip
            append_jsonl(run_dir / METRICS, metrics)
            keep = rng.choice(config.episodes_per_update, config.replay_episodes_per_update,
                              replace=False)  # fmt: skip
            replay.append({k: v[keep] for k, v in episodes.items()}, int(state.update))
            win = metrics["train_win_rate"]
            bar.update(job, completed=int(state.update), description=f"{config.map} win {win:.2f}")
            stop = False
            if int(state.update) % config.eval_every == 0 or int(state.update) == num_updates:
                key = task_key(config.seed, config.map)
                g = jax.device_get(greedy_eval(state.actor, key))
                s = jax.device_get(sampled_eval(state.actor, key))
                evaluation = dict(
                    update=int(state.update),
                    env_steps=int(state.env_steps),
                    greedy_win_rate=float(np.mean(g["won"])),
                    sampled_win_rate=float(np.mean(s["won"])),
                    sampled_return=float(np.mean(s["returns"])),
                    wall_s=time.perf_counter() - started,
                )
                save_checkpoint(run_dir, state, config, evaluation)
                replay.flush()
                save_resume_state(run_dir, state)
                saved = int(state.update)
                append_jsonl(run_dir / EVALUATIONS, evaluation)
                if on_checkpoint:
                    on_checkpoint(evaluation)
                stop = (config.target_win_rate is not None
                        and evaluation["sampled_win_rate"] >= config.target_win_rate)  # fmt: skip
            if stop:
                break
    replay.close()
    evaluations = read_jsonl(run_dir / EVALUATIONS)
    best = max(evaluations, key=lambda e: e["sampled_win_rate"])
    summary = dict(map=config.map, updates=int(state.update), env_steps=int(state.env_steps),
                   wall_s=sum_wall(run_dir), best=best, curve=evaluations)  # fmt: skip
    write_json(run_dir / SUMMARY, summary)
    return summary


def sum_wall(run_dir: Path) -> float:
    """Wall time over all (resumed) segments of a run, from its metrics log."""
    total, last = 0.0, 0.0
    for record in read_jsonl(run_dir / METRICS):
        wall = record["wall_s"]
        if wall < last:
            total += last
        last = wall
    return total + last
