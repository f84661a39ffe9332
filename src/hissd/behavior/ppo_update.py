"""The PPO learner's state and compiled program: the learner state and a run's first one
(parameters or ``init_from``'s, ``N`` reset environments), :func:`make_train` (the
auto-reset rollout of a chunk, GAE, the clipped loss, the epochs of minibatch updates,
many updates in one compiled call) and :func:`gae` over auto-reset chunks."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from hissd.behavior.agents import ActorCritic
from hissd.behavior.ppo_checkpoints import load_params
from hissd.behavior.ppo_config import PPOConfig
from hissd.compilation import jit
from hissd.envs.maps import OWN_FEATURES, STOP_ACTION
from hissd.envs.smax import SmaxTask, Transition
from hissd.envs.tokens import observation_tokens, parallel_step_tokens, state_tokens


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
    """Fresh parameters (or ``init_from``'s), optimiser and ``N`` reset environments.

    The fresh state is one compiled program, which the persistent compilation cache keeps
    between processes. Run op by op, SMAX's reset and the initialisers were ~200 small
    programs, each too brief for the cache, compiled again at every start of a run (9 s of
    a tiny run's 22 s, and of each restart of a killed one); the state is the same bit for
    bit (tests/behavior/test_ppo.py)."""
    state = jax.jit(lambda key: _fresh_state(config, task, agent, key))(
        jax.random.PRNGKey(config.seed))
    if config.init_from:
        params = load_params(config.init_from, state.params)
        opt_state = jax.jit(_optimizer(config).init)(params)
        state = state.replace(params=params, opt_state=opt_state)
    return state


def _fresh_state(config: PPOConfig, task: SmaxTask, agent: ActorCritic,
                 key: jax.Array) -> LearnerState:  # fmt: skip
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
