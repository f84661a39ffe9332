"""Episode-batch rollouts: B whole episodes of one SMAX task, padded to the step limit.

Both the behaviour learner (whose training episodes become the medium-replay data) and
the dataset collector call :func:`make_episode_rollout`. It returns the arrays of the
field's common offline format (PyMARL / ODIS episode batches) with ``T = limit + 1``
time steps: observations, state and availability at ``t = 0 .. len`` (the last one is
the observation after the final step), actions, rewards and ``terminated`` at
``t < len``, and ``filled[t] = 1`` for ``t < len``. The loop is a ``lax.while_loop``
that stops when every episode of the batch is over; nothing here learns.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from hissd.envs.maps import STOP_ACTION
from hissd.envs.smax import SmaxTask
from hissd.envs.tokens import TokenLayout, parallel_step_tokens
from hissd.policy import Params, Policy

EpisodeArrays = dict[str, jax.Array]
"""``obs [B,T,K,D]``, ``state [B,T,S]``, ``avail_actions [B,T,K,A]``, ``actions [B,T,K]``,
``reward [B,T]``, ``terminated [B,T]``, ``filled [B,T]``, ``won [B]``, ``length [B]``,
plus whatever per-step extras the caller records (e.g. skills, unit positions)."""


def make_episode_rollout(
    policy: Policy,
    task: SmaxTask,
    episodes: int,
    greedy: bool = False,
    extras: Callable[..., dict[str, jax.Array]] | None = None,
) -> Callable[[Params, jax.Array], EpisodeArrays]:
    """Build ``rollout(params, key) -> EpisodeArrays`` (jit-compile it at the call site).

    Args:
        policy: acts on tokens of the task's own (unpadded) layout. A policy with
            ``plans_with_state = True`` (:class:`hissd.behavior.search.RolloutSearch`)
            is called as ``plan(params, carry, env_state, tokens, avail, last, key)``
            instead of ``act``: it may read the environment's state.
        task: the task to play.
        episodes: B, episodes run in parallel.
        greedy: passed to ``policy.act``; datasets are sampled from the stochastic policy.
        extras: optional ``(params, carry, env_state, tokens, avail) -> {name: array}`` of
            one episode, recorded like the observations at ``t = 0 .. len`` (``carry`` is
            the policy's recurrent state before it acts on ``tokens``). The skill plots
            record skills this way, the replays the units' positions and health.
    """
    layout: TokenLayout = task.layout()
    k, limit = task.num_agents, task.episode_limit
    length = limit + 1
    spec = task.spec

    def rollout(params: Params, key: jax.Array) -> EpisodeArrays:
        key, reset_key = jax.random.split(key)
        env_state, tr = jax.vmap(task.reset)(jax.random.split(reset_key, episodes))
        carry = jax.vmap(lambda _: policy.initial_carry(layout))(jnp.arange(episodes))
        last = jnp.full((episodes, k), -1, jnp.int32)

        def buffer(shape, dtype):
            return jnp.zeros((episodes, length, *shape), dtype)

        buffers = dict(
            obs=buffer((k, spec.obs_size), jnp.float32),
            state=buffer((spec.state_size,), jnp.float32),
            avail_actions=buffer((k, spec.num_actions), jnp.bool_),
            actions=buffer((k,), jnp.int32),
            reward=buffer((), jnp.float32),
            terminated=buffer((), jnp.bool_),
            filled=buffer((), jnp.bool_),
        )
        def record(carry, env_state, tr, last):
            tokens, avail = parallel_step_tokens(layout, tr.obs, last, tr.avail_actions)
            return jax.vmap(extras, in_axes=(None, 0, 0, 0, 0))(
                params, carry, env_state, tokens, avail
            )

        if extras is not None:
            probe = jax.eval_shape(lambda: record(carry, env_state, tr, last))
            for name, leaf in probe.items():
                buffers[name] = buffer(leaf.shape[1:], leaf.dtype)

        def write(buffers, t, values, active):
            """Write ``values`` at time ``t`` of the episodes that are ``active``."""

            def put(buf, value):
                start = (0, t) + (0,) * (buf.ndim - 2)
                old = jax.lax.dynamic_slice(buf, start, (buf.shape[0], 1, *buf.shape[2:]))
                value = jnp.expand_dims(value, 1).astype(buf.dtype)
                keep = active.reshape((-1,) + (1,) * (buf.ndim - 1))
                return jax.lax.dynamic_update_slice(buf, jnp.where(keep, value, old), start)

            return {**buffers, **{n: put(buffers[n], v) for n, v in values.items()}}

        state = dict(
            key=key, t=jnp.zeros((), jnp.int32), env_state=env_state, tr=tr, carry=carry,
            last=last, done=jnp.zeros((episodes,), jnp.bool_),
            won=jnp.zeros((episodes,), jnp.bool_), length=jnp.zeros((episodes,), jnp.int32),
            buffers=buffers,
        )  # fmt: skip

        def running(s):
            return (s["t"] < limit) & ~s["done"].all()

        def step(s):
            key, act_key, env_key = jax.random.split(s["key"], 3)
            tr = s["tr"]
            tokens, avail = parallel_step_tokens(layout, tr.obs, s["last"], tr.avail_actions)
            act_keys = jax.random.split(act_key, episodes)
            if getattr(policy, "plans_with_state", False):
                # a search-based data maker also reads the environment's state (its card says so)
                actions, carry = jax.vmap(policy.plan, in_axes=(None, 0, 0, 0, 0, 0, 0))(
                    params, s["carry"], s["env_state"], tokens, avail, s["last"], act_keys
                )
            else:
                actions, carry = jax.vmap(policy.act, in_axes=(None, 0, 0, 0, 0, None))(
                    params, s["carry"], tokens, avail, act_keys, greedy
                )
            actions = jnp.where(tokens.agent_alive, actions[:, :k], STOP_ACTION).astype(jnp.int32)
            env_state, new_tr = jax.vmap(task.step)(
                jax.random.split(env_key, episodes), s["env_state"], actions
            )
            active = ~s["done"]
            values = dict(
                obs=tr.obs, state=tr.world_state, avail_actions=tr.avail_actions,
                actions=actions, reward=new_tr.reward, terminated=new_tr.battle_over,
                filled=jnp.ones_like(active),
            )  # fmt: skip
            if extras is not None:
                values.update(record(s["carry"], s["env_state"], tr, s["last"]))
            buffers = write(s["buffers"], s["t"], values, active)
            # The observation after this step; overwritten by the next step while the
            # episode runs, so it ends up as the observation after the final step.
            following = dict(
                obs=new_tr.obs, state=new_tr.world_state, avail_actions=new_tr.avail_actions
            )
            if extras is not None:
                following.update(record(carry, env_state, new_tr, actions))
            buffers = write(buffers, s["t"] + 1, following, active)
            finished_now = active & new_tr.done
            return dict(
                key=key, t=s["t"] + 1, env_state=env_state, tr=new_tr, carry=carry,
                last=actions, done=s["done"] | new_tr.done,
                won=jnp.where(finished_now, new_tr.won, s["won"]),
                length=s["length"] + active.astype(jnp.int32), buffers=buffers,
            )  # fmt: skip

        final = jax.lax.while_loop(running, step, state)
        return {**final["buffers"], "won": final["won"], "length": final["length"]}

    return rollout
