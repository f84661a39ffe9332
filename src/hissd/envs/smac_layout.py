"""SMAC (StarCraft II) observations split into the project's entity tokens.

The authors' datasets (ODIS, PyMARL episode batches) hold SMAC's flat vectors, not SMAX's.
This module is their counterpart of :mod:`hissd.envs.tokens`: it reads SMAC's layout,
derived from a map's unit counts, races and unit-type bits exactly as
``smac.env.StarCraft2Env`` builds it (``get_obs_agent``, ``get_state``,
``get_obs_size``, ``get_state_size``; defaults of PyMARL's ``sc2.yaml``: every unit's
health observed, no last actions in the observations, last actions in the state), and
returns the same :class:`~hissd.envs.tokens.ObservationTokens` and
:class:`~hissd.envs.tokens.StateTokens`, so every method trains on it unchanged.

SMAC's per-agent observation, with ``b`` unit-type bits and ``s`` shield bits (1 for a
Protoss team, else 0)::

    move (4: can move north, south, east, west)
    per enemy: available to attack, distance, rel x, rel y, health, [shield], [b type bits]
    per ally:  visible, distance, rel x, rel y, health, [shield], [b type bits]
    own:       health, [shield], [b type bits]

Everything of an enemy or ally is zero unless it is alive and in sight range, and a dead
agent's observation is all zeros. The state::

    per ally:  health, weapon cooldown, x, y, [shield], [b type bits]   (x, y from the centre)
    per enemy: health, x, y, [shield], [b type bits]
    last actions: one-hot of every agent's previous SMAC action (zeros at t = 0)

3m: obs 30 = 4 + 3 x 5 + 2 x 5 + 1 and state 48 = 3 x 4 + 3 x 3 + 3 x 9.

Tokens (``F`` fixed across the maps of one map type, so one set of embeddings serves a
task set):

=========  ==============================================================  ==============
token      features                                                        width
=========  ==============================================================  ==============
own        SMAC move and own features, one-hot of the previous non-attack  4 + 1 + s + b
           action (4 moves, stop), agent id in ``id_bits`` binary digits   + 5 + id_bits
ally       SMAC ally features                                              5 + s + b
enemy      SMAC enemy features, plus 1 if this agent attacked it last      5 + s + b + 1
state      health, cooldown (0 for enemies), x, y, shield, type bits       4 + s + b
=========  ==============================================================  ==============

Actions. SMAC numbers them no-op (dead agents only), stop, north, south, east, west,
attack enemy ``k`` at ``6 + k``; the project's policies use SMAX's numbering, 4 moves,
stop at 4, attack ``k`` at ``5 + k``. :func:`common_actions` and :func:`common_avail`
translate the data (no-op becomes stop: dead agents are masked out of every loss), and
:func:`smac_actions` translates a policy's choice back for StarCraft II.

Masks: ``agent_alive`` is own health > 0, ``ally_mask`` SMAC's "visible" bit,
``enemy_mask`` enemy health > 0 (SMAC zeroes enemies out of sight or dead), the state's
``ally_alive`` / ``enemy_alive`` health > 0. Pure, jittable functions; nothing here needs
StarCraft II or the ``smac`` package (:mod:`hissd.sc2` runs the game).

SMAC's maps (:func:`~hissd.envs.smac_maps.get_smac_map`) and the static shapes of a map's
vectors and tokens (:class:`~hissd.envs.smac_maps.SmacTokenLayout`) are in
:mod:`hissd.envs.smac_maps`.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from hissd.envs.maps import NUM_NON_ATTACK_ACTIONS, STOP_ACTION, MapSpec
from hissd.envs.smac_maps import SMAC_NUM_NON_ATTACK, SmacMapSpec, SmacTokenLayout
from hissd.envs.tokens import (
    ObservationTokens,
    StateTokens,
    TokenLayout,
    agent_id_bits,
    decode_last_actions,
    encode_last_actions,
    pad_avail_actions,
    pad_axis,
    previous_actions,
)

SMAC_NOOP, SMAC_STOP, SMAC_FIRST_MOVE = 0, 1, 2


Layout = TokenLayout | SmacTokenLayout
Spec = MapSpec | SmacMapSpec


def token_layout(
    spec: Spec, max_agents: int | None = None, max_enemies: int | None = None
) -> Layout:
    """The token layout of a SMAX or a SMAC map, padded to ``max_agents`` / ``max_enemies``."""
    if isinstance(spec, SmacMapSpec):
        return SmacTokenLayout.for_map(spec, max_agents, max_enemies)
    return TokenLayout.for_map(spec, max_agents, max_enemies)


def token_widths(layout: Layout) -> tuple[int, int, int, int]:
    """``(own, ally, enemy, state)`` token widths: one network takes one set of them."""
    return (layout.own_features, layout.ally_features, layout.enemy_features,
            layout.state_features)  # fmt: skip


# ------------------------------------------------------------------------------- actions
def common_actions(actions: jax.Array) -> jax.Array:
    """SMAC action numbers to the policies' (moves 0-3, stop 4, attack ``k`` at 5 + k).

    No-op, which SMAC allows only a dead agent, becomes stop (dead agents are masked).
    """
    actions = jnp.asarray(actions)
    return jnp.where(actions >= SMAC_NUM_NON_ATTACK, actions - 1,
                     jnp.where(actions >= SMAC_FIRST_MOVE, actions - SMAC_FIRST_MOVE,
                               STOP_ACTION))  # fmt: skip


def common_avail(avail: jax.Array) -> jax.Array:
    """``[..., 6 + M]`` SMAC availability to ``[..., 5 + M]`` in the policies' numbering
    (stop is available where SMAC allows stop or no-op)."""
    avail = jnp.asarray(avail).astype(jnp.bool_)
    stop = avail[..., SMAC_NOOP : SMAC_STOP + 1].any(-1, keepdims=True)
    moves = avail[..., SMAC_FIRST_MOVE:SMAC_NUM_NON_ATTACK]
    return jnp.concatenate([moves, stop, avail[..., SMAC_NUM_NON_ATTACK:]], axis=-1)


def smac_actions(actions: jax.Array, smac_avail: jax.Array) -> jax.Array:
    """Inverse of :func:`common_actions` for acting in StarCraft II: stop is SMAC's stop
    where it is available, else no-op (a dead agent)."""
    actions = jnp.asarray(actions)
    stop = jnp.where(jnp.asarray(smac_avail)[..., SMAC_STOP] > 0, SMAC_STOP, SMAC_NOOP)
    return jnp.where(actions > STOP_ACTION, actions + 1,
                     jnp.where(actions < STOP_ACTION, actions + SMAC_FIRST_MOVE, stop))  # fmt: skip


# -------------------------------------------------------------------------------- tokens
def _split_obs(layout: SmacTokenLayout, obs: jax.Array):
    k, m = layout.num_agents, layout.num_enemies
    move_end = layout.move_features
    enemy_end = move_end + m * layout.enemy_obs_features
    ally_end = enemy_end + (k - 1) * layout.ally_obs_features
    move = obs[:, :move_end]
    enemies = obs[:, move_end:enemy_end].reshape(k, m, layout.enemy_obs_features)
    allies = obs[:, enemy_end:ally_end].reshape(k, k - 1, layout.ally_obs_features)
    return move, enemies, allies, obs[:, ally_end:]


def smac_observation_tokens(
    layout: SmacTokenLayout, obs: jax.Array, last_actions: jax.Array
) -> ObservationTokens:
    """Split SMAC observations into padded entity tokens (see the module docstring).

    Args:
        layout: the task's static token layout.
        obs: ``[K, obs_size]`` per-agent SMAC observations.
        last_actions: ``[K]`` previous actions in the policies' numbering
            (:func:`common_actions`), ``-1`` before the first step.
    """
    k, m = layout.num_agents, layout.num_enemies
    chex.assert_shape(obs, (k, layout.obs_size))
    chex.assert_shape(last_actions, (k,))
    move, enemies, allies, own = _split_obs(layout, obs.astype(jnp.float32))
    move_code, attacked = encode_last_actions(last_actions, m)
    enemies = jnp.concatenate([enemies, attacked[..., None]], axis=-1)
    own = jnp.concatenate([move, own, move_code, agent_id_bits(layout)[:k]], axis=-1)

    own = pad_axis(own, 0, layout.max_agents)
    allies = pad_axis(pad_axis(allies, 1, layout.max_allies), 0, layout.max_agents)
    enemies = pad_axis(pad_axis(enemies, 1, layout.max_enemies), 0, layout.max_agents)
    agent_mask = jnp.arange(layout.max_agents) < k
    ally_exists = jnp.arange(layout.max_allies) < k - 1
    enemy_exists = jnp.arange(layout.max_enemies) < m
    health = 4  # of an ally or enemy: after available/visible, distance, rel x, rel y
    return ObservationTokens(
        own=own,
        allies=allies,
        enemies=enemies,
        agent_mask=agent_mask,
        agent_alive=agent_mask & (own[:, layout.move_features] > 0),
        ally_mask=ally_exists[None, :] & (allies[..., 0] > 0),  # SMAC's "visible"
        enemy_mask=enemy_exists[None, :] & (enemies[..., health] > 0),
        ally_exists=ally_exists,
        enemy_exists=enemy_exists,
    )


def smac_tokens_to_observation(
    layout: SmacTokenLayout, tokens: ObservationTokens
) -> tuple[jax.Array, jax.Array]:
    """Inverse of :func:`smac_observation_tokens`: ``([K, obs_size] obs, [K] last actions)``."""
    k, m = layout.num_agents, layout.num_enemies
    move_end = layout.move_features
    own_end = move_end + layout.own_obs_features
    obs = jnp.concatenate([
        tokens.own[:k, :move_end],
        tokens.enemies[:k, :m, : layout.enemy_obs_features].reshape(k, -1),
        tokens.allies[:k, : k - 1].reshape(k, -1),
        tokens.own[:k, move_end:own_end],
    ], axis=-1)  # fmt: skip
    move_code = tokens.own[:k, own_end : own_end + NUM_NON_ATTACK_ACTIONS]
    attacked = tokens.enemies[:k, :m, layout.enemy_obs_features]
    return obs, decode_last_actions(move_code, attacked)


def smac_state_tokens(layout: SmacTokenLayout, world_state: jax.Array) -> StateTokens:
    """Split a SMAC state ``[state_size]`` into one token per unit; enemies get a zero
    cooldown and a team without shields a zero shield, so both teams' tokens line up. The
    last-action block is left out, as SMAX's state tokens leave out team and type: the
    observation tokens carry the previous action."""
    k, m = layout.num_agents, layout.num_enemies
    chex.assert_shape(world_state, (layout.state_size,))
    world_state = world_state.astype(jnp.float32)
    ally_end = k * layout.ally_state_features
    allies = world_state[:ally_end].reshape(k, layout.ally_state_features)
    enemies = world_state[ally_end : ally_end + m * layout.enemy_state_features]
    enemies = enemies.reshape(m, layout.enemy_state_features)
    shields = layout.shield_features
    allies = jnp.concatenate([
        allies[:, :4], jnp.zeros((k, shields - layout.shield_bits_ally)), allies[:, 4:],
    ], axis=-1)  # fmt: skip
    enemies = jnp.concatenate([
        enemies[:, :1], jnp.zeros((m, 1)), enemies[:, 1:3],
        jnp.zeros((m, shields - layout.shield_bits_enemy)), enemies[:, 3:],
    ], axis=-1)  # fmt: skip
    allies = pad_axis(allies, 0, layout.max_agents)
    enemies = pad_axis(enemies, 0, layout.max_enemies)
    return StateTokens(
        allies=allies,
        enemies=enemies,
        ally_alive=allies[:, 0] > 0,
        enemy_alive=enemies[:, 0] > 0,
    )


def smac_tokens_to_state(
    layout: SmacTokenLayout, tokens: StateTokens, last_actions: jax.Array
) -> jax.Array:
    """Inverse of :func:`smac_state_tokens`; the last-action block is rebuilt from
    ``[K]`` previous actions in SMAC's numbering (``-1`` at ``t = 0``: zeros), as
    ``StarCraft2Env`` records ``last_action``."""
    k, m = layout.num_agents, layout.num_enemies
    shields = layout.shield_features
    drop_ally = shields - layout.shield_bits_ally
    allies = jnp.concatenate([
        tokens.allies[:k, :4], tokens.allies[:k, 4 + drop_ally :]], axis=-1)  # fmt: skip
    drop_enemy = shields - layout.shield_bits_enemy
    enemies = jnp.concatenate([
        tokens.enemies[:m, :1], tokens.enemies[:m, 2:4], tokens.enemies[:m, 4 + drop_enemy :],
    ], axis=-1)  # fmt: skip
    parts = [allies.reshape(-1), enemies.reshape(-1)]
    if layout.state_last_action:
        parts.append(jax.nn.one_hot(last_actions, layout.smac_num_actions).reshape(-1))
    return jnp.concatenate(parts)


def smac_episode_tokens(
    layout: SmacTokenLayout,
    obs: jax.Array,
    world_state: jax.Array,
    actions: jax.Array,
    avail_actions: jax.Array,
) -> tuple[ObservationTokens, StateTokens, jax.Array]:
    """:func:`hissd.envs.tokens.episode_tokens` for SMAC: ``[B, T]`` episodes whose actions
    and availability are already in the policies' numbering (:func:`common_actions`)."""

    def per_step(f):
        return jax.vmap(jax.vmap(f))

    tokens = per_step(lambda o, a: smac_observation_tokens(layout, o, a))(
        obs, previous_actions(actions)
    )
    states = per_step(lambda s: smac_state_tokens(layout, s))(world_state)
    avail = per_step(lambda a: pad_avail_actions(layout, a))(avail_actions)
    return tokens, states, avail


__all__ = [
    "common_actions",
    "common_avail",
    "smac_actions",
    "smac_episode_tokens",
    "smac_observation_tokens",
    "smac_state_tokens",
    "smac_tokens_to_observation",
    "smac_tokens_to_state",
    "token_layout",
    "token_widths",
]
