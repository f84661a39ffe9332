"""The episode-batch MAPPO learner's networks: the Deep-Sets encoder over entity tokens
(also :mod:`hissd.behavior.agents`' MAPPO-size actor-critic reads through it), the actor,
the centralised critic, and the actor as a :class:`hissd.policy.Policy`
(:class:`MappoPolicy`)."""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from hissd.envs.maps import NUM_NON_ATTACK_ACTIONS
from hissd.envs.tokens import ObservationTokens, StateTokens, TokenLayout
from hissd.policy import select_actions


# ------------------------------------------------------------------------------- networks
def masked_pool(x: jax.Array, mask: jax.Array) -> jax.Array:
    """Masked mean and max over axis -2 (entities), concatenated; zeros when none is real."""
    m = mask[..., None].astype(x.dtype)
    count = m.sum(-2)
    mean = (x * m).sum(-2) / jnp.maximum(count, 1.0)
    largest = jnp.where(mask[..., None], x, -jnp.inf).max(-2)
    largest = jnp.where(count > 0, largest, 0.0)
    return jnp.concatenate([mean, largest], axis=-1)


class DeepSetEncoder(nn.Module):
    """Per-agent summary of own, ally and enemy tokens; also returns enemy embeddings.

    ``entity_width`` (default ``hidden``) is the width of the per-entity embeddings: the
    ally and enemy activations are ``K x (A + E)`` times wider than the summary, so on a
    CPU a narrow entity width is what makes a wide actor fast.
    """

    hidden: int
    entity_width: int | None = None

    @nn.compact
    def __call__(self, tokens: ObservationTokens) -> tuple[jax.Array, jax.Array]:
        width = self.entity_width or self.hidden
        own = nn.relu(nn.Dense(self.hidden, name="own")(tokens.own))
        allies = nn.relu(nn.Dense(width, name="ally")(tokens.allies))
        enemies = nn.relu(nn.Dense(width, name="enemy")(tokens.enemies))
        z = jnp.concatenate(
            [own, masked_pool(allies, tokens.ally_mask), masked_pool(enemies, tokens.enemy_mask)],
            axis=-1,
        )
        z = nn.relu(nn.Dense(self.hidden)(z))
        z = nn.relu(nn.Dense(self.hidden)(z))
        return z, enemies


class Actor(nn.Module):
    """Logits ``[K, 5 + E]``: non-attack actions from the agent summary, one attack logit
    per enemy token from (summary, enemy embedding)."""

    hidden: int

    @nn.compact
    def __call__(self, tokens: ObservationTokens) -> jax.Array:
        z, enemies = DeepSetEncoder(self.hidden)(tokens)
        move = nn.Dense(NUM_NON_ATTACK_ACTIONS, kernel_init=nn.initializers.orthogonal(0.01))(z)
        pair = jnp.concatenate(
            [jnp.broadcast_to(z[..., None, :], (*enemies.shape[:-1], z.shape[-1])), enemies], -1
        )
        attack = nn.Dense(1, kernel_init=nn.initializers.orthogonal(0.01))(
            nn.relu(nn.Dense(self.hidden)(pair))
        )[..., 0]
        return jnp.concatenate([move, attack], axis=-1)


class Critic(nn.Module):
    """Per-agent value ``[K]`` from the agent's tokens and the pooled world-state tokens."""

    hidden: int

    @nn.compact
    def __call__(self, tokens: ObservationTokens, state: StateTokens) -> jax.Array:
        z, _ = DeepSetEncoder(self.hidden)(tokens)
        allies = nn.relu(nn.Dense(self.hidden, name="state_ally")(state.allies))
        enemies = nn.relu(nn.Dense(self.hidden, name="state_enemy")(state.enemies))
        s = jnp.concatenate(
            [masked_pool(allies, state.ally_alive), masked_pool(enemies, state.enemy_alive)], -1
        )
        s = jnp.broadcast_to(s[..., None, :], (*z.shape[:-1], s.shape[-1]))
        h = nn.relu(nn.Dense(self.hidden)(jnp.concatenate([z, s], -1)))
        h = nn.relu(nn.Dense(self.hidden)(h))
        return nn.Dense(1)(h)[..., 0]


# -------------------------------------------------------------------------- policy wrapper
class MappoPolicy:
    """The MAPPO actor behind the :class:`hissd.policy.Policy` interface (any map)."""

    def __init__(self, hidden: int = 128):
        self.actor = Actor(hidden)

    def initial_carry(self, layout: TokenLayout):
        return ()

    def act(self, params, carry, tokens, avail_actions, key, greedy):
        logits = self.actor.apply(params, tokens)
        return select_actions(logits, avail_actions, key, greedy), carry
