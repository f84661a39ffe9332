"""Shared Flax building blocks of the population-invariant methods (the paper's section 4;
docs/design.md section 4).

- :class:`EntityEmbedding`: one linear embedding per token kind (own, ally, enemy, ...);
- :class:`EntityTransformer`: pre-norm transformer layers with key masks, so padded,
  dead and unseen entities never contribute to any output;
- :class:`ObservationEncoder`: per-kind embeddings of one agent's [own, allies, enemies,
  *extra] tokens, then the masked transformer;
- :class:`RecurrentEntityEncoder`: the same with a history token carried over time;
- :class:`MLP` and :class:`EntityActionHead` (the own token's output scores the
  non-attack actions, each enemy token's output the attack on that enemy);
- :class:`AttentionMixer`: QMIX-style monotonic mixing of per-agent values with
  non-negative weights computed by attention over the world-state tokens.

Modules take token arrays with any leading batch axes; nothing here knows a method.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from hissd.envs.maps import NUM_NON_ATTACK_ACTIONS
from hissd.envs.tokens import ObservationTokens


class MLP(nn.Module):
    """Dense layers with ReLU between them (none after the last)."""

    features: Sequence[int]

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for i, width in enumerate(self.features):
            x = nn.Dense(width)(x)
            if i < len(self.features) - 1:
                x = nn.relu(x)
        return x


class EntityEmbedding(nn.Module):
    """Linear embedding of one token kind to the model width."""

    dim: int

    @nn.compact
    def __call__(self, tokens: jax.Array) -> jax.Array:
        return nn.Dense(self.dim)(tokens)


class TransformerLayer(nn.Module):
    """Pre-norm self-attention + MLP over ``[..., L, D]`` tokens with a ``[..., L]`` key mask."""

    dim: int
    heads: int
    mlp_dim: int

    @nn.compact
    def __call__(self, x: jax.Array, mask: jax.Array) -> jax.Array:
        attention_mask = mask[..., None, None, :]  # every query sees the real keys only
        h = nn.LayerNorm()(x)
        h = nn.MultiHeadDotProductAttention(num_heads=self.heads, qkv_features=self.dim)(
            h, h, mask=attention_mask
        )
        x = x + h
        h = MLP((self.mlp_dim, self.dim))(nn.LayerNorm()(x))
        return x + h


class EntityTransformer(nn.Module):
    """A stack of masked transformer layers (paper: 1 layer, 1 head, width 64).

    A query whose keys are all masked would attend uniformly; every token kind the
    methods use includes the agent's own token or the history token, which are never
    masked for a living agent, so rows are never empty where outputs are used.
    """

    dim: int = 64
    heads: int = 1
    layers: int = 1
    mlp_dim: int = 128

    @nn.compact
    def __call__(self, x: jax.Array, mask: jax.Array) -> jax.Array:
        for _ in range(self.layers):
            x = TransformerLayer(self.dim, self.heads, self.mlp_dim)(x, mask)
        return nn.LayerNorm()(x)


class ObservationEncoder(nn.Module):
    """Per-kind embeddings of [own, allies, enemies, *extra] tokens, then a masked transformer.

    ``extra`` are already embedded ``[..., K, n, dim]`` tokens (history, skills, return)
    with their masks. Returns ``[..., K, 1 + A + E + n, dim]`` output tokens.
    """

    dim: int
    heads: int
    layers: int
    mlp_dim: int

    @nn.compact
    def __call__(
        self,
        tokens: ObservationTokens,
        extra: tuple[jax.Array, ...] = (),
        extra_mask: tuple[jax.Array, ...] = (),
    ) -> jax.Array:
        own = EntityEmbedding(self.dim, name="own")(tokens.own)[..., None, :]
        allies = EntityEmbedding(self.dim, name="ally")(tokens.allies)
        enemies = EntityEmbedding(self.dim, name="enemy")(tokens.enemies)
        x = jnp.concatenate([own, allies, enemies, *extra], axis=-2)
        # the own token is always a key, so no agent's attention row is empty
        own_mask = jnp.ones((*tokens.own.shape[:-1], 1), jnp.bool_)
        mask = jnp.concatenate([own_mask, tokens.ally_mask, tokens.enemy_mask, *extra_mask], -1)
        return EntityTransformer(self.dim, self.heads, self.layers, self.mlp_dim)(x, mask)


class RecurrentEntityEncoder(nn.Module):
    """One step of a recurrent entity transformer (UPDeT-style): [own, allies, enemies,
    history, *extra] -> (output tokens ``[..., K, L, dim]``, next history ``[..., K, dim]``).

    The history token's output is the next step's history, so recurrence needs no RNN
    cell and works for any number of entities.
    """

    dim: int
    heads: int
    layers: int
    mlp_dim: int

    @nn.compact
    def __call__(
        self,
        tokens: ObservationTokens,
        history: jax.Array,
        extra: tuple[jax.Array, ...] = (),
        extra_mask: tuple[jax.Array, ...] = (),
    ) -> tuple[jax.Array, jax.Array]:
        ones = jnp.ones((*history.shape[:-1], 1), jnp.bool_)
        encoder = ObservationEncoder(self.dim, self.heads, self.layers, self.mlp_dim,
                                     name="encoder")  # fmt: skip
        out = encoder(tokens, (history[..., None, :], *extra), (ones, *extra_mask))
        history_index = 1 + tokens.allies.shape[-2] + tokens.enemies.shape[-2]
        return out, out[..., history_index, :]


class EntityActionHead(nn.Module):
    """Logits ``[..., K, 5 + E]`` from an :class:`ObservationEncoder`'s output tokens: the
    own token scores the non-attack actions, enemy token ``j`` the attack on enemy ``j``
    (so attack logits follow any permutation or number of enemies). An optional
    ``condition`` ``[..., K, C]`` is concatenated to every token first."""

    mlp_dim: int

    @nn.compact
    def __call__(
        self, out: jax.Array, num_allies: int, num_enemies: int, condition: jax.Array | None = None
    ) -> jax.Array:
        own = out[..., 0, :]
        enemies = out[..., 1 + num_allies : 1 + num_allies + num_enemies, :]
        if condition is not None:
            own = jnp.concatenate([own, condition], -1)
            per_enemy = jnp.broadcast_to(
                condition[..., None, :], enemies.shape[:-1] + condition.shape[-1:]
            )
            enemies = jnp.concatenate([enemies, per_enemy], -1)
        move = MLP((self.mlp_dim, NUM_NON_ATTACK_ACTIONS), name="move")(own)
        attack = MLP((self.mlp_dim, 1), name="attack")(enemies)[..., 0]
        return jnp.concatenate([move, attack], axis=-1)


def masked_mean(x: jax.Array, mask: jax.Array, axis: int = -2) -> jax.Array:
    """Mean of ``x`` over the entities ``axis`` where ``mask`` (zeros when none is real)."""
    m = jnp.expand_dims(mask, -1).astype(x.dtype)
    return (x * m).sum(axis) / jnp.maximum(m.sum(axis), 1.0)


class AttentionMixer(nn.Module):
    """``V_tot = sum_k |w_k(s)| v_k + b(s)`` over the living agents (monotonic in every v_k).

    The weights come from a transformer over the world-state tokens (ally units, then
    enemy units): ally unit k's output token gives agent k's weight, the pooled output
    the bias. Works for any number of agents and enemies.
    """

    dim: int = 64
    heads: int = 1
    mlp_dim: int = 128

    @nn.compact
    def __call__(
        self,
        agent_values: jax.Array,  # [..., K]
        ally_state: jax.Array,  # [..., K, F]
        enemy_state: jax.Array,  # [..., E, F]
        ally_alive: jax.Array,  # [..., K]
        enemy_alive: jax.Array,  # [..., E]
        agent_mask: jax.Array,  # [..., K] agents whose value counts
    ) -> jax.Array:
        allies = EntityEmbedding(self.dim, name="ally_state")(ally_state)
        enemies = EntityEmbedding(self.dim, name="enemy_state")(enemy_state)
        tokens = jnp.concatenate([allies, enemies], axis=-2)
        mask = jnp.concatenate([ally_alive | agent_mask, enemy_alive], axis=-1)
        out = EntityTransformer(self.dim, self.heads, 1, self.mlp_dim)(tokens, mask)
        k = agent_values.shape[-1]
        weights = jnp.abs(MLP((self.dim, 1), name="weight")(out[..., :k, :]))[..., 0]
        bias = MLP((self.dim, 1), name="bias")(masked_mean(out, mask))[..., 0]
        return (weights * agent_values * agent_mask).sum(-1) + bias
