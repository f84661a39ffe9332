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

Reads top to bottom: config, networks, state, losses, update, acting, evaluation, loop.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import serialization, struct

from hissd.compilation import jit
from hissd.errors import HissdError
from hissd.io import atomic_write_bytes, provenance, write_json
from hissd.mamujoco.env import (
    EPISODE_LIMIT,
    MaMuJoCoEnv,
    MujocoTaskSpec,
    get_mujoco_task,
    policy_features,
)
from hissd.mamujoco.evaluation import SyncEpisodes, make_actor, run_episodes
from hissd.progress import progress_bar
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

CHECKPOINT_FORMAT = "hissd-sac-v1"
ACTORS = ("decentralised", "centralised")
LEGACY_ACTOR = "centralised"  # what a config or checkpoint without the field was made with
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0  # the usual clamp (CleanRL, SB3)


@dataclass(frozen=True)
class SACConfig:
    """Learner settings. Defaults: SAC's published MuJoCo values (Haarnoja et al.'s
    appendix: 256-unit critics and actor, lr 3e-4, batch 256, gamma 0.99, tau 0.005, one
    update per environment step, 10k uniform-random steps first).

    Cost on one core of this 2-core CPU, centralised actor
    (benchmarks/results/sac_behavior.md): 7.6 ms per update (compute-bound, ~0.76 GFLOP),
    so ~130 environment steps per second at ``updates_per_step = 1``; acting alone runs
    ~5,000 steps/s. A HalfCheetah source task passed a return of 2,900 after 30-41k
    steps with it: 4-6 min. The decentralised actor applies its two 256-unit layers to
    each of the six agents: measured side by side on one loaded core, 62 ms per update
    against the centralised 40 ms, and 21 ms with ``hidden = 128`` (actor and critics),
    which the HalfCheetah recipe (``scripts/train_behavior_sac.sh``) uses.
    """

    task: str = "halfcheetah-complete"
    seed: int = 0
    num_envs: int = 4  # environments stepped side by side (all start and end together)
    total_env_steps: int = 200_000
    random_steps: int = 10_000  # uniform-random actions first; updates start after them
    # transitions kept (a ring; part of the state, so fixed for a run): 300k states are
    # 50 MB, every step of a 300k-step run
    buffer_size: int = 300_000
    batch_size: int = 256
    hidden: int = 256
    lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    updates_per_step: float = 1.0  # SAC updates per environment step
    update_every: int = 50  # environment steps (of every environment) per update call
    initial_alpha: float = 1.0
    episode_limit: int = EPISODE_LIMIT
    eval_every_steps: int = 20_000
    eval_episodes: int = 10
    init_from: str | None = None  # a checkpoint of this learner (fine-tune on another task)
    target_return: float | None = None  # stop once the sampled return reaches it
    compile: str = "optimized"
    # "decentralised": a shared per-agent MLP on each agent's own features, the kind of
    # policy the offline methods are (module docstring); "centralised": all agents' at once
    actor: str = "decentralised"

    @property
    def steps_per_round(self) -> int:
        return self.num_envs * self.episode_limit

    @property
    def rounds_per_eval(self) -> int:
        return max(1, round(self.eval_every_steps / self.steps_per_round))

    @property
    def total_rounds(self) -> int:
        return max(1, math.ceil(self.total_env_steps / self.steps_per_round))

    @property
    def updates_per_call(self) -> int:
        return max(1, round(self.update_every * self.num_envs * self.updates_per_step))

    def check(self) -> None:
        if self.episode_limit % self.update_every:
            raise HissdError(f"SAC config: field 'update_every' is {self.update_every}, "
                             f"expected a divisor of episode_limit {self.episode_limit}")
        if self.actor not in ACTORS:
            raise HissdError(f"SAC config: field 'actor' is {self.actor!r}, expected one of "
                             f"{', '.join(ACTORS)}")  # fmt: skip
        if self.random_steps > self.buffer_size:
            raise HissdError(f"SAC config: field 'random_steps' is {self.random_steps}, "
                             f"expected at most the buffer's {self.buffer_size}")  # fmt: skip


def config_from_record(record: dict) -> SACConfig:
    """The :class:`SACConfig` of a recorded ``config`` (a run's ``config.json``, a
    checkpoint's ``.json``): unknown fields dropped, and a record without ``actor``
    (written before the field existed) read as the centralised actor it was made with."""
    fields = {f.name for f in dataclasses.fields(SACConfig)}
    return SACConfig(**{"actor": LEGACY_ACTOR,
                        **{k: v for k, v in record.items() if k in fields}})  # fmt: skip


# -------------------------------------------------------------------------------- networks
class Actor(nn.Module):
    """The centralised actor: joint features ``[B, K*F]`` -> mean and log-std of the
    pre-tanh Gaussian ``[B, K*A]``."""

    action_size: int
    hidden: int = 256

    @nn.compact
    def __call__(self, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        x = nn.relu(nn.Dense(self.hidden)(x))
        x = nn.relu(nn.Dense(self.hidden)(x))
        mean = nn.Dense(self.action_size)(x)
        log_std = jnp.clip(nn.Dense(self.action_size)(x), LOG_STD_MIN, LOG_STD_MAX)
        return mean, log_std


class AgentActor(nn.Module):
    """The decentralised actor, with :class:`Actor`'s signature: joint features
    ``[B, K*F]`` are split into the ``K`` agents' rows ``[B, K, F]``, one MLP (the same
    weights for every agent; the one-hot id in the row tells the joints apart) maps each
    row to that agent's mean and log-std ``[B, K, A]``, stacked back to ``[B, K*A]``. So
    agent k's action depends on agent k's features only."""

    num_agents: int
    action_dim: int = 1
    hidden: int = 256

    @nn.compact
    def __call__(self, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        batch = x.shape[:-1]
        x = x.reshape(*batch, self.num_agents, -1)  # Dense acts on the last axis: per agent
        x = nn.relu(nn.Dense(self.hidden)(x))
        x = nn.relu(nn.Dense(self.hidden)(x))
        mean = nn.Dense(self.action_dim)(x)
        log_std = jnp.clip(nn.Dense(self.action_dim)(x), LOG_STD_MIN, LOG_STD_MAX)
        return mean.reshape(*batch, -1), log_std.reshape(*batch, -1)


def actor_network(kind: str, num_agents: int, action_dim: int, hidden: int) -> nn.Module:
    """The actor of :attr:`SACConfig.actor` for ``num_agents`` agents of ``action_dim``
    (padded) action dimensions; both map ``[B, K*F]`` to ``[B, K*A]`` means and log-stds."""
    if kind == "decentralised":
        return AgentActor(num_agents, action_dim, hidden)
    if kind == "centralised":
        return Actor(num_agents * action_dim, hidden)
    raise HissdError(f"SAC actor {kind!r}: expected one of {', '.join(ACTORS)}")


def _actor_of(config: SACConfig, spec: MujocoTaskSpec) -> nn.Module:
    return actor_network(config.actor, spec.num_agents, spec.action_dim, config.hidden)


class Critic(nn.Module):
    """``Q(features, applied action)`` -> ``[B]``."""

    hidden: int = 256

    @nn.compact
    def __call__(self, x: jax.Array, action: jax.Array) -> jax.Array:
        x = jnp.concatenate([x, action], axis=-1)
        x = nn.relu(nn.Dense(self.hidden)(x))
        x = nn.relu(nn.Dense(self.hidden)(x))
        return nn.Dense(1)(x)[..., 0]


class TwinCritic(nn.Module):
    """Two independent critics in one module (clipped double-Q): ``[2, B]``."""

    hidden: int = 256

    @nn.compact
    def __call__(self, x: jax.Array, action: jax.Array) -> jax.Array:
        twins = nn.vmap(Critic, variable_axes={"params": 0}, split_rngs={"params": True},
                        in_axes=None, out_axes=0, axis_size=2)  # fmt: skip
        return twins(self.hidden)(x, action)


def squashed_sample(
    mean: jax.Array, log_std: jax.Array, key: jax.Array, active: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """A tanh-squashed Gaussian sample and its log-density over the ``active`` dimensions
    (SAC's appendix C: ``log pi(a) = log N(u) - sum log(1 - tanh(u)^2)``)."""
    u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
    log_normal = -0.5 * (((u - mean) / jnp.exp(log_std)) ** 2 + 2 * log_std + jnp.log(2 * jnp.pi))
    # log(1 - tanh(u)^2), written stably: 2 (log 2 - u - softplus(-2u))
    log_jacobian = 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))
    return jnp.tanh(u), jnp.sum((log_normal - log_jacobian) * active, axis=-1)


# ----------------------------------------------------------------------------------- state
@struct.dataclass
class Replay:
    """A ring of transitions (states, not observations: they are a fixed gather)."""

    state: jax.Array  # [C, S]
    action: jax.Array  # [C, K*A], the applied actions
    reward: jax.Array  # [C]
    next_state: jax.Array  # [C, S]
    terminated: jax.Array  # [C]
    size: jax.Array  # () int32
    position: jax.Array  # () int32


@struct.dataclass
class LearnerState:
    """Everything a run needs to continue (all arrays)."""

    actor: Any
    critic: Any
    target_critic: Any
    log_alpha: jax.Array
    actor_opt: Any
    critic_opt: Any
    alpha_opt: Any
    replay: Replay
    key: jax.Array
    rounds: jax.Array  # () int32, finished rounds
    updates: jax.Array  # () int32


@dataclass(frozen=True)
class TaskGeometry:
    """What turns a task's global state into the networks' inputs, as device constants."""

    observation_index: jax.Array  # [K, O] into the state with a zero appended
    feature_mask: jax.Array  # [K, F]
    action_mask: jax.Array  # [K*A]: 1 on the joints the task drives
    spec: MujocoTaskSpec

    @classmethod
    def of(cls, spec: MujocoTaskSpec) -> TaskGeometry:
        env = MaMuJoCoEnv(spec)  # the installed factorisation, checked against the spec
        index = jnp.asarray(env.observation_index)
        env.close()
        return cls(index, jnp.asarray(spec.feature_mask()),
                   jnp.asarray(spec.action_mask().reshape(-1)), spec)  # fmt: skip

    def features(self, state: jax.Array) -> jax.Array:
        """``[..., S]`` states -> ``[..., K*F]`` joint features (padding zeroed, agent ids)."""
        padded = jnp.concatenate([state, jnp.zeros((*state.shape[:-1], 1), state.dtype)], -1)
        obs = padded[..., self.observation_index]
        return (policy_features(self.spec, obs) * self.feature_mask).reshape(
            *state.shape[:-1], -1)


def _optimizer(config: SACConfig) -> optax.GradientTransformation:
    return optax.adam(config.lr)


def init_state(config: SACConfig, geometry: TaskGeometry) -> LearnerState:
    spec = geometry.spec
    key = jax.random.PRNGKey(config.seed)
    key, actor_key, critic_key = jax.random.split(key, 3)
    features = jnp.zeros((1, spec.num_agents * spec.feature_size))
    actions = jnp.zeros((1, spec.num_agents * spec.action_dim))
    actor = _actor_of(config, spec).init(actor_key, features)
    critic = TwinCritic(config.hidden).init(critic_key, features, actions)
    if config.init_from:
        actor, critic = load_actor_critic(config.init_from, actor, critic)
    log_alpha = jnp.log(jnp.float32(config.initial_alpha))
    opt = _optimizer(config)
    c, s, a = config.buffer_size, spec.state_size, actions.shape[-1]
    replay = Replay(jnp.zeros((c, s)), jnp.zeros((c, a)), jnp.zeros(c), jnp.zeros((c, s)),
                    jnp.zeros(c), jnp.int32(0), jnp.int32(0))  # fmt: skip
    # the target starts as a copy (its own buffers: the update call donates the state)
    target = jax.tree.map(jnp.copy, critic)
    return LearnerState(actor, critic, target, log_alpha, opt.init(actor), opt.init(critic),
                        opt.init(log_alpha), replay, key, jnp.int32(0), jnp.int32(0))  # fmt: skip


# ---------------------------------------------------------------------------------- losses
def critic_loss(q: jax.Array, target: jax.Array) -> jax.Array:
    """SAC's soft Bellman residual (its Eq. 5), summed over the twin critics:
    ``sum_i E[(Q_i(s, a) - y)^2] / 2`` with ``y`` held fixed."""
    return 0.5 * jnp.sum(jnp.mean((q - jax.lax.stop_gradient(target)[None]) ** 2, axis=-1))


def soft_target(
    reward: jax.Array, terminated: jax.Array, next_q: jax.Array, next_log_prob: jax.Array,
    alpha: jax.Array, gamma: float,
) -> jax.Array:  # fmt: skip
    """``y = r + gamma (1 - d) (min_i Q'_i(s', a') - alpha log pi(a'|s'))`` (Eq. 3 with
    clipped double-Q); ``d`` marks termination only, never the step limit."""
    return reward + gamma * (1.0 - terminated) * (jnp.min(next_q, axis=0) - alpha * next_log_prob)


def actor_loss(q: jax.Array, log_prob: jax.Array, alpha: jax.Array) -> jax.Array:
    """``E[alpha log pi(a|s) - min_i Q_i(s, a)]``, a ~ pi reparameterised (Eq. 7)."""
    return jnp.mean(alpha * log_prob - jnp.min(q, axis=0))


def temperature_loss(log_alpha: jax.Array, log_prob: jax.Array, target_entropy: float) -> jax.Array:
    """``E[-alpha (log pi(a|s) + H_target)]`` (Eq. 18), on ``log alpha`` for positivity."""
    return -jnp.mean(log_alpha * jax.lax.stop_gradient(log_prob + target_entropy))


# ---------------------------------------------------------------------------------- update
def make_learn(config: SACConfig, geometry: TaskGeometry) -> Callable:
    """``learn(state, chunk) -> (state, metrics)``: insert ``chunk`` (flat transitions)
    into the replay ring, then :attr:`SACConfig.updates_per_call` SAC updates (none
    while the buffer holds fewer than ``random_steps`` transitions)."""
    actor_net = _actor_of(config, geometry.spec)
    critic_net = TwinCritic(config.hidden)
    opt = _optimizer(config)
    active = geometry.action_mask
    target_entropy = -float(np.sum(np.asarray(active)))  # -|A|, the driven joints only

    def one_update(state: LearnerState, key: jax.Array) -> tuple[LearnerState, dict]:
        replay = state.replay
        pick, next_key, new_key = jax.random.split(key, 3)
        idx = jax.random.randint(pick, (config.batch_size,), 0, replay.size)
        s, a = geometry.features(replay.state[idx]), replay.action[idx]
        s_next = geometry.features(replay.next_state[idx])
        alpha = jnp.exp(state.log_alpha)

        mean, log_std = actor_net.apply(state.actor, s_next)
        a_next, logp_next = squashed_sample(mean, log_std, next_key, active)
        next_q = critic_net.apply(state.target_critic, s_next, a_next * active)
        target = soft_target(replay.reward[idx], replay.terminated[idx], next_q, logp_next,
                             alpha, config.gamma)  # fmt: skip

        def critic_objective(params):
            q = critic_net.apply(params, s, a)
            return critic_loss(q, target), jnp.mean(q)

        (c_loss, q_mean), grads = jax.value_and_grad(critic_objective, has_aux=True)(state.critic)
        updates, critic_opt = opt.update(grads, state.critic_opt, state.critic)
        critic = optax.apply_updates(state.critic, updates)

        def actor_objective(params):
            mean, log_std = actor_net.apply(params, s)
            a_new, logp = squashed_sample(mean, log_std, new_key, active)
            q = critic_net.apply(critic, s, a_new * active)
            return actor_loss(q, logp, alpha), logp

        (a_loss, logp), grads = jax.value_and_grad(actor_objective, has_aux=True)(state.actor)
        updates, actor_opt = opt.update(grads, state.actor_opt, state.actor)
        actor = optax.apply_updates(state.actor, updates)

        t_loss, grad = jax.value_and_grad(temperature_loss)(state.log_alpha, logp,
                                                            target_entropy)  # fmt: skip
        updates, alpha_opt = opt.update(grad, state.alpha_opt, state.log_alpha)
        log_alpha = optax.apply_updates(state.log_alpha, updates)
        target_critic = optax.incremental_update(critic, state.target_critic, config.tau)
        state = state.replace(actor=actor, critic=critic, target_critic=target_critic,
                              log_alpha=log_alpha, actor_opt=actor_opt, critic_opt=critic_opt,
                              alpha_opt=alpha_opt, updates=state.updates + 1)  # fmt: skip
        metrics = {"critic_loss": c_loss, "actor_loss": a_loss, "temperature_loss": t_loss,
                   "alpha": alpha, "q_mean": q_mean, "entropy": -jnp.mean(logp)}  # fmt: skip
        return state, metrics

    def insert(replay: Replay, chunk: dict[str, jax.Array]) -> Replay:
        n = chunk["reward"].shape[0]
        idx = (replay.position + jnp.arange(n)) % replay.reward.shape[0]
        return replay.replace(
            state=replay.state.at[idx].set(chunk["state"]),
            action=replay.action.at[idx].set(chunk["action"]),
            reward=replay.reward.at[idx].set(chunk["reward"]),
            next_state=replay.next_state.at[idx].set(chunk["next_state"]),
            terminated=replay.terminated.at[idx].set(chunk["terminated"]),
            size=jnp.minimum(replay.size + n, replay.reward.shape[0]),
            position=(replay.position + n) % replay.reward.shape[0],
        )

    def learn(state: LearnerState, chunk: dict[str, jax.Array]) -> tuple[LearnerState, dict]:
        state = state.replace(replay=insert(state.replay, chunk))
        key, run_key = jax.random.split(state.key)
        state = state.replace(key=key)

        def run(state):
            keys = jax.random.split(run_key, config.updates_per_call)
            state, metrics = jax.lax.scan(one_update, state, keys)
            return state, jax.tree.map(jnp.mean, metrics)

        def skip(state):
            zeros = {k: jnp.float32(0.0) for k in ("critic_loss", "actor_loss",
                     "temperature_loss", "alpha", "q_mean", "entropy")}  # fmt: skip
            return state, zeros

        return jax.lax.cond(state.replay.size >= config.random_steps, run, skip, state)

    return jit(learn, config.compile, donate_argnums=0)


# ---------------------------------------------------------------------------------- acting
@dataclass(frozen=True)
class SACPolicy:
    """The trained actor as a :class:`~hissd.mamujoco.policy.ContinuousPolicy`: all
    agents' features ``[N, K, F]`` in, the joint action ``[N, K, A]`` out (each agent's
    from its own row with the decentralised ``actor``); ``stochastic`` samples from the
    squashed Gaussian (the behaviour policy of the datasets), otherwise ``tanh(mean)``."""

    num_agents: int
    action_dim: int = 1
    hidden: int = 256
    stochastic: bool = True
    actor: str = LEGACY_ACTOR

    def act(self, params: Any, obs: jax.Array, mask: jax.Array, key: jax.Array) -> jax.Array:
        n = obs.shape[0]
        joint = (obs * mask).reshape(n, -1)
        network = actor_network(self.actor, self.num_agents, self.action_dim, self.hidden)
        mean, log_std = network.apply(params, joint)
        if self.stochastic:
            action, _ = squashed_sample(mean, log_std, key, jnp.ones_like(mean))
        else:
            action = jnp.tanh(mean)
        return action.reshape(n, self.num_agents, self.action_dim)


def policy_for(config: SACConfig, spec: MujocoTaskSpec, stochastic: bool = True) -> SACPolicy:
    return SACPolicy(spec.num_agents, spec.action_dim, config.hidden, stochastic, config.actor)


def make_explore(config: SACConfig, geometry: TaskGeometry) -> Callable:
    """``explore(actor, states [N, S], key, uniform) -> applied actions [N, K*A]``."""
    actor_net = _actor_of(config, geometry.spec)
    active = geometry.action_mask

    @jax.jit
    def explore(actor, states, key, uniform):
        mean, log_std = actor_net.apply(actor, geometry.features(states))
        sampled, _ = squashed_sample(mean, log_std, key, active)
        random = jax.random.uniform(key, mean.shape, minval=-1.0, maxval=1.0)
        return jnp.where(uniform, random, sampled) * active

    return explore


# ------------------------------------------------------------------------------ checkpoints
def save_checkpoint(directory: Path, state: LearnerState, config: SACConfig, env_steps: int,
                    evaluation: dict) -> Path:  # fmt: skip
    """``ckpt_<env steps>.msgpack`` (actor and critic) and its ``.json``."""
    path = directory / f"ckpt_{env_steps:08d}.msgpack"
    params = jax.device_get({"actor": state.actor, "critic": state.critic})
    atomic_write_bytes(path, serialization.msgpack_serialize(serialization.to_state_dict(params)))
    meta = {"format": CHECKPOINT_FORMAT, "task": config.task, "env_steps": env_steps,
            "updates": int(state.updates), "config": dataclasses.asdict(config),
            "evaluation": evaluation}  # fmt: skip
    write_json(path.with_suffix(".json"), meta)
    return path


def _read_meta(path: Path) -> dict:
    try:
        meta = json.loads(path.with_suffix(".json").read_text())
    except (OSError, ValueError) as e:
        raise HissdError(f"{path.with_suffix('.json')}: cannot read checkpoint metadata "
                         f"({e})") from None  # fmt: skip
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise HissdError(f"{path.with_suffix('.json')}: field 'format' is "
                         f"{meta.get('format')!r}, expected {CHECKPOINT_FORMAT!r}")  # fmt: skip
    return meta


def _restore(path: Path, template: Any) -> Any:
    try:
        raw = serialization.msgpack_restore(path.read_bytes())
        restored = serialization.from_state_dict(template, raw)
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise HissdError(f"{path}: cannot read the SAC checkpoint ({e})") from None
    for got, want in zip(jax.tree.leaves(restored), jax.tree.leaves(template), strict=True):
        if np.shape(got) != np.shape(want):
            raise HissdError(f"{path}: a parameter has shape {np.shape(got)}, expected "
                             f"{np.shape(want)} (checkpoint of another network size?)")  # fmt: skip
    return restored


def load_actor_critic(path: str | Path, actor: Any, critic: Any) -> tuple[Any, Any]:
    """Actor and critic parameters of a checkpoint, shaped like the templates."""
    path = Path(path)
    _read_meta(path)
    restored = _restore(path, {"actor": actor, "critic": critic})
    return restored["actor"], restored["critic"]


def load_policy(path: str | Path, stochastic: bool = True) -> tuple[SACPolicy, Any]:
    """``(policy, actor params)`` of a checkpoint (or an exported actor), for the evaluator
    and the collector. An exported ``expert.msgpack`` holds the actor only."""
    path = Path(path)
    meta = _read_meta(path)
    config = config_from_record(meta["config"])
    spec = get_mujoco_task(config.task)
    joint = jnp.zeros((1, spec.num_agents * spec.feature_size))
    template = jax.eval_shape(lambda: _actor_of(config, spec).init(jax.random.PRNGKey(0), joint))
    try:
        stored = set(serialization.msgpack_restore(path.read_bytes()))
    except (OSError, ValueError) as e:
        raise HissdError(f"{path}: cannot read the SAC checkpoint ({e})") from None
    target = {"actor": template}
    if "critic" in stored:
        target["critic"] = _critic_template(config, spec)
    return policy_for(config, spec, stochastic), _restore(path, target)["actor"]


def _critic_template(config: SACConfig, spec: MujocoTaskSpec) -> Any:
    joint = jnp.zeros((1, spec.num_agents * spec.feature_size))
    actions = jnp.zeros((1, spec.num_agents * spec.action_dim))
    return jax.eval_shape(lambda: TwinCritic(config.hidden).init(jax.random.PRNGKey(0), joint,
                                                                  actions))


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
        recorded = read_json(run_dir / CONFIG, "behaviour run config")["config"]
        _check_same_run(recorded, config, run_dir)
        try:
            state = serialization.from_bytes(state, resume_path.read_bytes())
        except (ValueError, KeyError, TypeError) as e:
            raise HissdError(f"{resume_path}: cannot restore the learner state ({e})") from None
    else:
        write_json(run_dir / CONFIG,
                   {"config": dataclasses.asdict(config), "provenance": provenance()})  # fmt: skip
        remove_logs(run_dir, SUMMARY)
    truncate_logs(run_dir, int(state.rounds), key="round")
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
                append_jsonl(run_dir / EVALUATIONS, evaluation)
                bar.update(job, description=f"sac {spec.name} return "
                                            f"{evaluation['sampled_return']:,.0f}")  # fmt: skip
                if (config.target_return is not None
                        and evaluation["sampled_return"] >= config.target_return):  # fmt: skip
                    break
    finally:
        envs.close()
    return write_summary(run_dir, config)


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
