"""The policy interface every method, scripted or learned, implements for evaluation.

A policy is a pair of pure functions over explicit state:

- ``initial_carry(layout)``: the recurrent state of one episode's agents (any pytree);
- ``act(params, carry, tokens, avail, key, greedy) -> (actions, carry)``: actions
  ``[max_agents]`` for one time step of one episode, from that episode's entity tokens
  and padded availability masks ``[max_agents, 5 + max_enemies]``.

A policy may also define ``observe_reward(carry, reward) -> carry``, called after every
step with the team reward (return-conditioned policies count what is left to reach their
target); :func:`observe_reward` makes it a no-op for the others.

The evaluator vmaps ``act`` over episodes and jit-compiles the whole rollout, so ``act``
must be jittable and must never choose an unavailable action. This module also holds
the two scripted references: uniform-random over available actions, and SMAX's own
heuristic driving the allies.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import jax
import jax.numpy as jnp
from jaxmarl.environments.smax.heuristic_enemy import (
    create_heuristic_policy,
    get_heuristic_policy_initial_state,
)

from hissd.envs.maps import STOP_ACTION, MapSpec
from hissd.envs.smax import SmaxTask
from hissd.envs.tokens import ObservationTokens, TokenLayout, tokens_to_observation

Params = Any
Carry = Any


@runtime_checkable
class Policy(Protocol):
    """Decentralised policy acting on entity tokens (see the module docstring)."""

    def initial_carry(self, layout: TokenLayout) -> Carry: ...

    def act(
        self,
        params: Params,
        carry: Carry,
        tokens: ObservationTokens,
        avail_actions: jax.Array,
        key: jax.Array,
        greedy: bool,
    ) -> tuple[jax.Array, Carry]: ...


def observe_reward(policy: Policy, carry: Carry, reward: jax.Array) -> Carry:
    """``policy.observe_reward(carry, reward)`` where the policy defines it, else ``carry``."""
    hook = getattr(policy, "observe_reward", None)
    return carry if hook is None else hook(carry, reward)


def masked_logits(logits: jax.Array, avail_actions: jax.Array) -> jax.Array:
    """Logits with unavailable actions at ``-inf`` (so they have probability zero).

    A row with no available action at all (an episode's padding) keeps *stop*, so that
    log-probabilities stay finite where a loss multiplies them by a zero mask.
    """
    nothing = ~avail_actions.any(-1, keepdims=True)
    stop = jnp.arange(avail_actions.shape[-1]) == STOP_ACTION
    return jnp.where(avail_actions | (nothing & stop), logits, -jnp.inf)


def select_actions(
    logits: jax.Array, avail_actions: jax.Array, key: jax.Array, greedy: bool
) -> jax.Array:
    """Greedy or sampled actions from ``[..., A]`` logits, over available actions only."""
    logits = masked_logits(logits, avail_actions)
    if greedy:
        return jnp.argmax(logits, axis=-1).astype(jnp.int32)
    return jax.random.categorical(key, logits, axis=-1).astype(jnp.int32)


class RandomPolicy:
    """Uniform over each agent's available actions (``greedy`` has no meaning here)."""

    def initial_carry(self, layout: TokenLayout) -> Carry:
        return ()

    def act(self, params, carry, tokens, avail_actions, key, greedy):
        logits = jnp.zeros(avail_actions.shape, jnp.float32)
        return select_actions(logits, avail_actions, key, greedy=False), carry


class HeuristicPolicy:
    """SMAX's scripted micro (``jaxmarl``'s heuristic, team 0) driving the allies.

    The heuristic reads SMAX's flat observations, so it is bound to one map; the tokens
    are turned back into observations by :func:`tokens_to_observation`.
    """

    def __init__(self, spec: MapSpec, attack_mode: str = "closest"):
        self.spec = spec
        self.layout = TokenLayout.for_map(spec)
        self._heuristic = create_heuristic_policy(
            SmaxTask(spec).env, team=0, shoot=True, attack_mode=attack_mode
        )

    def initial_carry(self, layout: TokenLayout) -> Carry:
        if (layout.num_agents, layout.num_enemies) != (self.spec.num_allies, self.spec.num_enemies):
            raise ValueError(f"HeuristicPolicy for {self.spec.name} cannot act on another map")
        state = get_heuristic_policy_initial_state()
        return jax.tree.map(lambda x: jnp.stack([jnp.asarray(x)] * layout.num_agents), state)

    def act(self, params, carry, tokens, avail_actions, key, greedy):
        k = self.spec.num_allies
        layout = TokenLayout(
            k, self.spec.num_enemies, tokens.own.shape[0], tokens.enemies.shape[1],
            self.spec.unit_types,
        )  # fmt: skip
        obs, _ = tokens_to_observation(layout, tokens)
        actions, carry = jax.vmap(self._heuristic)(jax.random.split(key, k), carry, obs)
        actions = actions.astype(jnp.int32)
        padded = jnp.full((tokens.own.shape[0],), STOP_ACTION, jnp.int32).at[:k].set(actions)
        # The heuristic measures ranges from rounded observations; never let it pick an
        # attack the environment would refuse.
        valid = jnp.take_along_axis(avail_actions, padded[:, None], axis=1)[:, 0]
        return jnp.where(valid, padded, STOP_ACTION), carry


SCRIPTED_POLICIES = ("heuristic", "random")


def scripted_policy(name: str, spec: MapSpec) -> Policy:
    """A scripted policy by name, bound to ``spec`` where it needs to be."""
    if name == "random":
        return RandomPolicy()
    if name == "heuristic":
        return HeuristicPolicy(spec)
    raise ValueError(f"unknown scripted policy {name!r}: expected one of {SCRIPTED_POLICIES}")
