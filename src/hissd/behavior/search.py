"""A behaviour policy improved by search over simulated futures (a data maker only).

SMAX's state is a pure value: a copy of it can be stepped forward without touching the
real battle. :class:`RolloutSearch` uses that for one-step policy improvement by Monte
Carlo rollouts (Tesauro & Galperin, 1996; Bertsekas' rollout algorithm): at every step
it draws ``candidates`` joint actions from a trained base policy (the first is the base
policy's greedy action), plays each forward in a copy of the environment with the base
policy's sampled actions for up to ``horizon`` steps, and takes the joint action whose
simulated future returned most (team reward, which includes SMAX's win bonus). The
simulations use their own random keys, never the real environment's, so the planner
does not know the heuristic enemies' future random choices; it does read the full
environment state (unit positions, health and cooldowns beyond the agents' sight) and
decides for all agents at once.

It is therefore a centralised, privileged *data-generating* expert, which the project
allows for making datasets; a dataset made with it says so on its card. It is never a
method's policy: it implements ``plan`` (which the episode rollout calls with the
environment state) instead of the decentralised ``act``.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from hissd.envs.maps import STOP_ACTION
from hissd.envs.smax import SmaxTask
from hissd.envs.tokens import observation_tokens, pad_avail_actions


class RolloutSearch:
    """One-step lookahead over ``candidates`` joint actions, each scored by a simulated
    rollout of the (stateless) base policy of up to ``horizon`` steps."""

    plans_with_state = True
    centralised = True

    def __init__(self, base: Any, task: SmaxTask, candidates: int = 8, horizon: int = 24):
        if candidates < 1 or horizon < 1:
            raise ValueError("RolloutSearch needs at least one candidate and one step")
        self.base, self.task = base, task
        self.candidates, self.horizon = candidates, horizon
        self.layout = task.layout()

    def initial_carry(self, layout):
        return self.base.initial_carry(layout)

    def _simulate(self, params, env_state, actions, key):
        """Return of playing ``actions`` then the base policy for ``horizon - 1`` steps."""
        task, layout, k = self.task, self.layout, self.task.num_agents
        step_key, key = jax.random.split(key)
        env_state, tr = task.step(step_key, env_state, actions[:k])

        def body(carry):
            i, env_state, tr, last, total, key = carry
            key, act_key, step_key = jax.random.split(key, 3)
            tokens = observation_tokens(layout, tr.obs, last)
            avail = pad_avail_actions(layout, tr.avail_actions)
            chosen, _ = self.base.act(params, (), tokens, avail, act_key, False)
            chosen = jnp.where(tokens.agent_alive, chosen, STOP_ACTION)[:k]
            env_state, next_tr = task.step(step_key, env_state, chosen)
            return i + 1, env_state, next_tr, chosen, total + next_tr.reward, key

        def running(carry):
            i, _, tr, *_ = carry
            return (i < self.horizon - 1) & ~tr.done

        start = (jnp.zeros((), jnp.int32), env_state, tr, actions[:k], tr.reward, key)
        return jax.lax.while_loop(running, body, start)[4]

    def plan(self, params, carry, env_state, tokens, avail, last, key):
        """Joint action ``[max_agents]`` for one episode (see the module docstring)."""
        sample_key, simulate_key = jax.random.split(key)
        keys = jax.random.split(sample_key, self.candidates)
        drawn = jax.vmap(lambda k_: self.base.act(params, carry, tokens, avail, k_, False)[0])(
            keys
        )
        greedy, _ = self.base.act(params, carry, tokens, avail, keys[0], True)
        drawn = drawn.at[0].set(greedy)
        drawn = jnp.where(tokens.agent_alive[None], drawn, STOP_ACTION)
        returns = jax.vmap(self._simulate, in_axes=(None, None, 0, 0))(
            params, env_state, drawn, jax.random.split(simulate_key, self.candidates)
        )
        return drawn[jnp.argmax(returns)], carry
