"""The SAC learner's state and compiled update: the replay ring and the learner state,
the task geometry (a global state to the networks' features), SAC's losses, ``learn``
(insert a chunk of transitions, then many updates under ``lax.scan``) and ``explore``
(the environment loop's acting call)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from hissd.compilation import jit
from hissd.mamujoco.env import MaMuJoCoEnv, MujocoTaskSpec, policy_features
from hissd.mamujoco.sac_checkpoints import load_actor_critic
from hissd.mamujoco.sac_config import SACConfig
from hissd.mamujoco.sac_networks import TwinCritic, actor_for, squashed_sample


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
    """Fresh networks (or ``init_from``'s), optimisers and an empty replay buffer. The
    networks are initialised in one compiled program, which the compilation cache keeps
    between processes (op by op they were ~70 programs too brief for the cache, 2.7 s of
    every start), the same bit for bit (tests/behavior/test_sac.py)."""
    spec = geometry.spec
    key, actor, critic = jax.jit(lambda k: _fresh_networks(config, spec, k))(
        jax.random.PRNGKey(config.seed))
    if config.init_from:
        actor, critic = load_actor_critic(config.init_from, actor, critic)
    log_alpha = jnp.log(jnp.float32(config.initial_alpha))
    opt = _optimizer(config)
    c, s, a = config.buffer_size, spec.state_size, spec.num_agents * spec.action_dim
    replay = Replay(jnp.zeros((c, s)), jnp.zeros((c, a)), jnp.zeros(c), jnp.zeros((c, s)),
                    jnp.zeros(c), jnp.int32(0), jnp.int32(0))  # fmt: skip
    # the target starts as a copy (its own buffers: the update call donates the state)
    target = jax.tree.map(jnp.copy, critic)
    return LearnerState(actor, critic, target, log_alpha, opt.init(actor), opt.init(critic),
                        opt.init(log_alpha), replay, key, jnp.int32(0), jnp.int32(0))  # fmt: skip


def _fresh_networks(config: SACConfig, spec: MujocoTaskSpec, key: jax.Array) -> tuple:
    """``(key, actor, critic)``: the learner's key and the networks' first parameters."""
    key, actor_key, critic_key = jax.random.split(key, 3)
    features = jnp.zeros((1, spec.num_agents * spec.feature_size))
    actions = jnp.zeros((1, spec.num_agents * spec.action_dim))
    actor = actor_for(config, spec).init(actor_key, features)
    critic = TwinCritic(config.hidden).init(critic_key, features, actions)
    return key, actor, critic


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
    actor_net = actor_for(config, geometry.spec)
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
def make_explore(config: SACConfig, geometry: TaskGeometry) -> Callable:
    """``explore(actor, states [N, S], key, uniform) -> applied actions [N, K*A]``."""
    actor_net = actor_for(config, geometry.spec)
    active = geometry.action_mask

    @jax.jit
    def explore(actor, states, key, uniform):
        mean, log_std = actor_net.apply(actor, geometry.features(states))
        sampled, _ = squashed_sample(mean, log_std, key, active)
        random = jax.random.uniform(key, mean.shape, minval=-1.0, maxval=1.0)
        return jnp.where(uniform, random, sampled) * active

    return explore
