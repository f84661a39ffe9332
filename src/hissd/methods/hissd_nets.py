"""HiSSD's networks on entity tokens (the SMAX method, :mod:`hissd.methods.hissd`, whose
module docstring describes them; docs/design.md section 5): the common skill encoder
``pi_h``, the two-stage forward predictor ``f_phi``, the value net ``V_tot``, the
task-specific skill encoder ``g_omega`` and the action decoder ``pi_l``; and the
transformer layer over the agents' skill tokens of the MaMuJoCo variant's predictor
(:mod:`hissd.methods.hissd_mujoco`), every agent a key."""

from __future__ import annotations

from typing import TYPE_CHECKING

import flax.linen as nn
import jax
import jax.numpy as jnp

from hissd.envs.maps import STATE_UNIT_FEATURES
from hissd.envs.tokens import ObservationTokens, StateTokens
from hissd.nets import (
    MLP,
    AttentionMixer,
    EntityActionHead,
    EntityTransformer,
    ObservationEncoder,
)

if TYPE_CHECKING:
    from hissd.methods.hissd import HissdConfig


def _encoder(config: HissdConfig) -> ObservationEncoder:
    return ObservationEncoder(config.dim, config.heads, config.layers, config.mlp_dim)


class CommonSkillEncoder(nn.Module):
    """``pi_h(o_t^k, h_{t-1}^k) -> (c_t^k, h_t^k)``: common skill tokens and new history."""

    config: HissdConfig

    @nn.compact
    def __call__(self, tokens: ObservationTokens, history: jax.Array):
        ones = jnp.ones((*history.shape[:-1], 1), jnp.bool_)
        out = _encoder(self.config)(tokens, (history[..., None, :],), (ones,))
        return out[..., :-1, :], out[..., -1, :]


class ForwardPredictor(nn.Module):
    """``f_phi(c_t^{1:K}) -> (s'_{t+1} ally units, s'_{t+1} enemy units, l_{t+1}^{1:K})``;
    a unit's prediction has ``state_features`` numbers, the width of the data's state
    tokens (SMAX's ``STATE_UNIT_FEATURES``, or a SMAC map's)."""

    config: HissdConfig

    @nn.compact
    def __call__(
        self, skill: jax.Array, tokens: ObservationTokens,
        state_features: int = STATE_UNIT_FEATURES,
    ):  # fmt: skip
        c = self.config
        allies = tokens.allies.shape[-2]
        own_skill = skill[..., 0, :]  # [..., K, D]
        enemy_skill = jnp.swapaxes(skill[..., 1 + allies :, :], -3, -2)  # [..., E, K, D]
        seen = jnp.swapaxes(tokens.enemy_mask, -2, -1) & tokens.agent_alive[..., None, :]
        # stage 1: what the agents know of each enemy, merged across agents
        merged = EntityTransformer(c.dim, c.heads, 1, c.mlp_dim, name="merge_enemies")(
            enemy_skill, seen | ~seen.any(-1, keepdims=True)
        )
        weight = seen[..., None].astype(merged.dtype)
        merged = (merged * weight).sum(-2) / jnp.maximum(weight.sum(-2), 1.0)  # [..., E, D]
        # stage 2: allies with the merged enemy tokens; dead agents are no keys (their tokens
        # change nobody's prediction), a row keeps one key so that its softmax is defined
        k = own_skill.shape[-2]
        enemy_exists = jnp.broadcast_to(tokens.enemy_exists, merged.shape[:-1])
        x = jnp.concatenate([own_skill, merged], axis=-2)
        mask = jnp.concatenate([tokens.agent_alive, enemy_exists], axis=-1)
        mask = mask | (~mask.any(-1, keepdims=True) & (jnp.arange(mask.shape[-1]) == 0))
        out = EntityTransformer(c.dim, c.heads, 1, c.mlp_dim, name="allies_enemies")(x, mask)
        next_allies = MLP((c.mlp_dim, state_features), name="ally_state")(out[..., :k, :])
        next_enemies = MLP((c.mlp_dim, state_features), name="enemy_state")(out[..., k:, :])
        next_local = MLP((c.mlp_dim, c.dim), name="local_information")(out[..., :k, :])
        return next_allies, next_enemies, next_local


class ValueNet(nn.Module):
    """``e(o)``, per-agent values ``v(e)`` and ``V_tot = mixer(v^{1:K}, s)``."""

    config: HissdConfig

    def setup(self):
        c = self.config
        self.encoder = _encoder(c)
        self.head = MLP((c.mlp_dim, 1))
        self.mixer = AttentionMixer(c.dim, c.heads, c.mlp_dim)

    def embed(self, tokens: ObservationTokens) -> jax.Array:
        return self.encoder(tokens)[..., 0, :]  # the own token's output, [..., K, D]

    def total(self, embedding: jax.Array, states: StateTokens, agent_mask: jax.Array):
        values = self.head(embedding)[..., 0]
        return self.mixer(
            values, states.allies, states.enemies, states.ally_alive, states.enemy_alive,
            agent_mask,
        )  # fmt: skip

    def __call__(self, tokens, states, agent_mask):
        return self.total(self.embed(tokens), states, agent_mask)


class TaskSkillEncoder(nn.Module):
    """``g_omega(o_t^k) -> z_t^k`` (no recurrence) and its contrastive projection head."""

    config: HissdConfig

    def setup(self):
        self.encoder = _encoder(self.config)
        self.projection = MLP((self.config.dim, self.config.dim))

    def __call__(self, tokens: ObservationTokens) -> jax.Array:
        return self.encoder(tokens)[..., 0, :]

    def project(self, z: jax.Array) -> jax.Array:
        return self.projection(z)

    def encode_and_project(self, tokens: ObservationTokens) -> jax.Array:
        return self.project(self(tokens))


class ActionDecoder(nn.Module):
    """``pi_l(a | o, c, z)``: logits ``[..., K, 5 + E]`` over tokens [own, allies, enemies,
    common skill tokens, history], each output token concatenated with ``z``.

    Ablations: without planning the common skill tokens are left out (the planner's
    encoder then only supplies the history); without task-specific skills ``z`` is."""

    config: HissdConfig

    @nn.compact
    def __call__(self, tokens, skill, history, task_skill):
        c = self.config
        ones = jnp.ones((*history.shape[:-1], 1), jnp.bool_)
        extra, masks = [history[..., None, :]], [ones]
        if c.planning:
            extra.insert(0, nn.Dense(c.dim, name="common_skill")(skill))
            masks.insert(0, jnp.concatenate([ones, tokens.ally_mask, tokens.enemy_mask], -1))
        out = _encoder(c)(tokens, tuple(extra), tuple(masks))
        return EntityActionHead(c.mlp_dim, name="actions")(
            out, tokens.allies.shape[-2], tokens.enemies.shape[-2],
            task_skill if c.task_specific else None,
        )  # fmt: skip


# ------------------------------------------------ the MaMuJoCo variant's predictor layer
def agent_attention(query: jax.Array, key: jax.Array, value: jax.Array) -> jax.Array:
    """Flax's dot-product attention with every key attended, on ``[..., K, heads, d]``
    queries, keys and values, as products of ``[K, d]`` blocks (one per leading index and
    head): flax's numbers with an all-true mask, without the mask's operations and with
    fewer layout copies on the CPU."""
    *lead, k, heads, d = query.shape
    blocks = lambda x: jnp.swapaxes(x, -3, -2).reshape(-1, k, d)
    query = query / jnp.sqrt(d).astype(query.dtype)
    weights = jax.nn.softmax(jnp.einsum("bid,bjd->bij", blocks(query), blocks(key)))
    out = jnp.einsum("bij,bjd->bid", weights, blocks(value))
    return jnp.swapaxes(out.reshape(*lead, heads, k, d), -3, -2)


class AgentTransformer(nn.Module):
    """:class:`hissd.nets.EntityTransformer` of one layer with every agent's token a key
    (its parameters, names included, and its outputs), attending by :func:`agent_attention`."""

    dim: int
    heads: int
    mlp_dim: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        return nn.LayerNorm()(_AgentLayer(self.dim, self.heads, self.mlp_dim,
                                          name="TransformerLayer_0")(x))  # fmt: skip


class _AgentLayer(nn.Module):
    """:class:`hissd.nets.TransformerLayer` without a key mask."""

    dim: int
    heads: int
    mlp_dim: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        x = x + nn.MultiHeadDotProductAttention(num_heads=self.heads, qkv_features=self.dim,
                                                attention_fn=agent_attention)(nn.LayerNorm()(x))
        return x + MLP((self.mlp_dim, self.dim))(nn.LayerNorm()(x))
