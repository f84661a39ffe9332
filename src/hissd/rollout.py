"""The one episode loop: B episodes of one SMAX task, stepped in parallel until all end.

The environment and the policy are vmapped over episodes, and a ``lax.while_loop`` steps
them until every episode is over (SMAX battles end far below the step limit, so stopping
early beats scanning the whole limit). The same loop serves

- evaluation (:func:`hissd.evaluation.make_evaluator`): per-episode outcomes only;
- collection and analysis (:func:`make_episode_rollout`): the step arrays of the field's
  common offline format too, through an optional recorder.

Rules both uses share, so a number never depends on which one played the episode: dead
agents take *stop*; an action the environment marks unavailable is replaced by stop and
counted (``invalid``), so a policy bug shows up instead of silently changing the battle;
the reward reaches the policy's carry (:func:`hissd.policy.observe_reward`, for
return-conditioned policies); a policy with ``plans_with_state = True``
(:class:`hissd.behavior.search.RolloutSearch`) is called as ``plan(params, carry,
env_state, tokens, avail, last, key)`` instead of ``act``. Nothing here learns.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp

from hissd.envs.maps import STOP_ACTION
from hissd.envs.smax import SmaxTask
from hissd.envs.tokens import TokenLayout, parallel_step_tokens
from hissd.policy import Params, Policy, observe_reward

EpisodeArrays = dict[str, jax.Array]
"""``obs [B,T,K,D]``, ``state [B,T,S]``, ``avail_actions [B,T,K,A]``, ``actions [B,T,K]``,
``reward [B,T]``, ``terminated [B,T]``, ``filled [B,T]``, ``won [B]``, ``length [B]``,
plus whatever per-step extras the caller records (e.g. skills, unit positions), with
``T = episode_limit + 1``."""

Extras = Callable[..., dict[str, jax.Array]]
"""``(params, carry, env_state, tokens, avail) -> {name: array}`` of one episode."""


def make_episode_loop(
    policy: Policy,
    task: SmaxTask,
    episodes: int,
    greedy: bool = True,
    layout: TokenLayout | None = None,
    record: bool = False,
    extras: Extras | None = None,
) -> Callable[[Params, jax.Array], dict[str, jax.Array]]:
    """Build ``run(params, key)`` (jit-compile it at the call site).

    Returns per-episode ``won``, ``returns``, ``lengths`` (env steps) and ``invalid``
    (unavailable actions replaced by stop); with ``record``, also the step arrays of
    :data:`EpisodeArrays` (and ``extras``' arrays), written while each episode runs.

    Args:
        policy: any policy; ``act`` (or ``plan``) is vmapped over episodes.
        task: the SMAX task to play.
        episodes: B, episodes run in parallel.
        greedy: passed to ``policy.act``.
        layout: token padding (default: the task's own sizes, no padding).
        record: keep the step arrays (collection); off for evaluation, which then
            carries no buffers.
        extras: recorded like the observations at ``t = 0 .. len`` (``carry`` is the
            policy's recurrent state before it acts on ``tokens``); needs ``record``.
    """
    layout = layout or task.layout()
    k, limit = task.num_agents, task.episode_limit
    spec = task.spec
    plans = getattr(policy, "plans_with_state", False)
    steps = limit + 1

    def run(params: Params, key: jax.Array) -> dict[str, jax.Array]:
        key, reset_key = jax.random.split(key)
        env_state, transition = jax.vmap(task.reset)(jax.random.split(reset_key, episodes))
        carry = jax.vmap(lambda _: policy.initial_carry(layout))(jnp.arange(episodes))
        last = jnp.full((episodes, k), -1, jnp.int32)

        def recorded_extras(carry, env_state, tr, last):
            tokens, avail = parallel_step_tokens(layout, tr.obs, last, tr.avail_actions)
            return jax.vmap(extras, in_axes=(None, 0, 0, 0, 0))(
                params, carry, env_state, tokens, avail
            )

        buffers = {}
        if record:
            def buffer(shape, dtype):
                return jnp.zeros((episodes, steps, *shape), dtype)

            buffers = dict(
                obs=buffer((k, spec.obs_size), jnp.float32),
                state=buffer((spec.state_size,), jnp.float32),
                avail_actions=buffer((k, spec.num_actions), jnp.bool_),
                actions=buffer((k,), jnp.int32),
                reward=buffer((), jnp.float32),
                terminated=buffer((), jnp.bool_),
                filled=buffer((), jnp.bool_),
            )
            if extras is not None:
                probe = jax.eval_shape(lambda: recorded_extras(carry, env_state, transition,
                                                               last))  # fmt: skip
                for name, leaf in probe.items():
                    buffers[name] = buffer(leaf.shape[1:], leaf.dtype)

        loop_state = dict(
            key=key,
            t=jnp.zeros((), jnp.int32),
            env_state=env_state,
            transition=transition,
            carry=carry,
            last_actions=last,
            done=jnp.zeros((episodes,), jnp.bool_),
            won=jnp.zeros((episodes,), jnp.bool_),
            returns=jnp.zeros((episodes,)),
            lengths=jnp.zeros((episodes,), jnp.int32),
            invalid=jnp.zeros((episodes,), jnp.int32),
            buffers=buffers,
        )

        def running(s):
            return (s["t"] < limit) & ~s["done"].all()

        def step(s):
            key, act_key, env_key = jax.random.split(s["key"], 3)
            tr, last = s["transition"], s["last_actions"]
            tokens, avail = parallel_step_tokens(layout, tr.obs, last, tr.avail_actions)
            act_keys = jax.random.split(act_key, episodes)
            if plans:  # a search-based data maker also reads the environment's state
                actions, carry = jax.vmap(policy.plan, in_axes=(None, 0, 0, 0, 0, 0, 0))(
                    params, s["carry"], s["env_state"], tokens, avail, last, act_keys
                )
            else:
                actions, carry = jax.vmap(policy.act, in_axes=(None, 0, 0, 0, 0, None))(
                    params, s["carry"], tokens, avail, act_keys, greedy
                )
            actions = actions[:, :k].astype(jnp.int32)
            actions = jnp.where(tokens.agent_alive[:, :k], actions, STOP_ACTION)
            env_avail = tr.avail_actions
            chosen_ok = jnp.take_along_axis(
                env_avail, jnp.clip(actions, 0, env_avail.shape[-1] - 1)[..., None], axis=-1
            )[..., 0] & (actions < env_avail.shape[-1]) & (actions >= 0)
            actions = jnp.where(chosen_ok, actions, STOP_ACTION)
            env_state, new_tr = jax.vmap(task.step)(
                jax.random.split(env_key, episodes), s["env_state"], actions
            )
            active = ~s["done"]
            carry = jax.vmap(functools.partial(observe_reward, policy))(carry, new_tr.reward)
            buffers = s["buffers"]
            if record:
                values = dict(
                    obs=tr.obs, state=tr.world_state, avail_actions=tr.avail_actions,
                    actions=actions, reward=new_tr.reward, terminated=new_tr.battle_over,
                    filled=jnp.ones_like(active),
                )  # fmt: skip
                if extras is not None:
                    values.update(recorded_extras(s["carry"], s["env_state"], tr, last))
                buffers = _write(buffers, s["t"], values, active)
                # The observation after this step; overwritten by the next step while the
                # episode runs, so it ends up as the observation after the final step.
                following = dict(obs=new_tr.obs, state=new_tr.world_state,
                                 avail_actions=new_tr.avail_actions)  # fmt: skip
                if extras is not None:
                    following.update(recorded_extras(carry, env_state, new_tr, actions))
                buffers = _write(buffers, s["t"] + 1, following, active)
            return dict(
                key=key,
                t=s["t"] + 1,
                env_state=env_state,
                transition=new_tr,
                carry=carry,
                last_actions=actions,
                done=s["done"] | new_tr.done,
                won=jnp.where(active & new_tr.done, new_tr.won, s["won"]),
                returns=s["returns"] + jnp.where(active, new_tr.reward, 0.0),
                lengths=s["lengths"] + active.astype(jnp.int32),
                invalid=s["invalid"] + jnp.where(active, (~chosen_ok).sum(-1), 0),
                buffers=buffers,
            )

        final = jax.lax.while_loop(running, step, loop_state)
        out = {name: final[name] for name in ("won", "returns", "lengths", "invalid")}
        if record:
            out.update(final["buffers"], length=final["lengths"])
        return out

    return run


def _write(buffers: dict, t: jax.Array, values: dict, active: jax.Array) -> dict:
    """Write ``values`` at time ``t`` of the episodes that are ``active``."""

    def put(buf, value):
        start = (0, t) + (0,) * (buf.ndim - 2)
        old = jax.lax.dynamic_slice(buf, start, (buf.shape[0], 1, *buf.shape[2:]))
        value = jnp.expand_dims(value, 1).astype(buf.dtype)
        keep = active.reshape((-1,) + (1,) * (buf.ndim - 1))
        return jax.lax.dynamic_update_slice(buf, jnp.where(keep, value, old), start)

    return {**buffers, **{n: put(buffers[n], v) for n, v in values.items()}}


def make_episode_rollout(
    policy: Policy,
    task: SmaxTask,
    episodes: int,
    greedy: bool = False,
    extras: Extras | None = None,
) -> Callable[[Params, jax.Array], EpisodeArrays]:
    """``rollout(params, key) -> EpisodeArrays``: the recording episode loop, in the
    common offline format (PyMARL / ODIS episode batches): observations, state and
    availability at ``t = 0 .. len`` (the last one is the observation after the final
    step), actions, rewards and ``terminated`` at ``t < len``, ``filled[t] = 1`` for
    ``t < len``. Datasets are sampled from the stochastic policy (``greedy=False``)."""
    loop = make_episode_loop(policy, task, episodes, greedy, record=True, extras=extras)

    def rollout(params: Params, key: jax.Array) -> EpisodeArrays:
        out = loop(params, key)
        return {name: value for name, value in out.items()
                if name not in ("returns", "lengths", "invalid")}  # fmt: skip

    return rollout
