"""The one definition of the entity-token layout (docs/design.md section 4).

SMAX observations are flat vectors; population-invariant models need one token per
entity instead. This module turns a task's per-agent observations, the previous joint
action and the agent ids into padded tokens with masks, and its world state into
per-unit state tokens. The offline data path and the live environment both call these
functions, so a policy sees identical inputs in training and in evaluation.

Layout of one agent's tokens (``F_*`` are fixed across maps, so one set of embeddings
serves every task of a task set):

=========  =================================================================  ===========
token      features                                                           width
=========  =================================================================  ===========
own        SMAX own features (health, x, y, cooldown, 6 type bits),           10 + 5 + b
           one-hot of the previous non-attack action (4 moves, stop),
           agent id in ``b`` binary digits
ally       SMAX unit features (health, rel x, rel y, move x, move y,          13
           last target, cooldown, 6 type bits)
enemy      SMAX unit features, plus 1 if this agent attacked it last step      14
=========  =================================================================  ===========

State tokens: one per unit and team, ``[health, x / width, y / height, cooldown,
6 type bits]``.

Masks are ``True`` where a token is real: ``agent_mask`` marks agent slots that exist
(padding is ``False``), ``agent_alive`` the living agents, ``ally_mask`` / ``enemy_mask``
the units an agent currently sees alive, ``ally_exists`` / ``enemy_exists`` the slots that
are not padding. The functions are pure and jittable; vmap them over time and batch.
Nothing here knows about networks or datasets.
"""

from __future__ import annotations

from dataclasses import dataclass

import chex
import jax
import jax.numpy as jnp
from flax import struct

from hissd.envs.maps import (
    NUM_NON_ATTACK_ACTIONS,
    NUM_UNIT_TYPES,
    OWN_FEATURES,
    STATE_UNIT_FEATURES,
    UNIT_FEATURES,
    MapSpec,
)

DEFAULT_ID_BITS = 6  # agent ids up to 63
SMAX_MAP_SIZE = 32.0  # jaxmarl SMAX default map width and height


def check_padding(layout) -> None:
    """Refuse a token layout (SMAX's or SMAC's) padded below its task or with too few id bits."""
    if layout.max_agents < layout.num_agents or layout.max_enemies < layout.num_enemies:
        raise ValueError(
            f"padding ({layout.max_agents} agents, {layout.max_enemies} enemies) is smaller "
            f"than the task ({layout.num_agents} agents, {layout.num_enemies} enemies)"
        )
    if layout.max_agents > 2**layout.id_bits:
        raise ValueError(f"{layout.max_agents} agents do not fit in {layout.id_bits} id bits")


@dataclass(frozen=True)
class TokenLayout:
    """Static shapes of the tokens of one task, padded to a task set's sizes.

    Attributes:
        num_agents: controlled agents in the task (K).
        num_enemies: enemies in the task (M).
        max_agents: padded agent count (>= K); ally tokens are padded to ``max_agents - 1``.
        max_enemies: padded enemy count (>= M).
        unit_types: SMAX unit type of every unit, allies first (to rebuild the world state).
        id_bits: binary digits of the agent id on the own token.
        map_width, map_height: SMAX map size, to normalise positions in the state.
    """

    num_agents: int
    num_enemies: int
    max_agents: int
    max_enemies: int
    unit_types: tuple[int, ...]
    id_bits: int = DEFAULT_ID_BITS
    map_width: float = SMAX_MAP_SIZE
    map_height: float = SMAX_MAP_SIZE

    def __post_init__(self) -> None:
        check_padding(self)

    @classmethod
    def for_map(
        cls,
        spec: MapSpec,
        max_agents: int | None = None,
        max_enemies: int | None = None,
        id_bits: int = DEFAULT_ID_BITS,
    ) -> TokenLayout:
        """Layout of ``spec`` padded to ``max_agents`` / ``max_enemies`` (default: unpadded)."""
        return cls(
            num_agents=spec.num_allies,
            num_enemies=spec.num_enemies,
            max_agents=max_agents or spec.num_allies,
            max_enemies=max_enemies or spec.num_enemies,
            unit_types=spec.unit_types,
            id_bits=id_bits,
        )

    @property
    def max_allies(self) -> int:
        """Ally tokens per agent (other agents, padded)."""
        return max(self.max_agents - 1, 1)

    @property
    def obs_size(self) -> int:
        return UNIT_FEATURES * (self.num_agents - 1 + self.num_enemies) + OWN_FEATURES

    @property
    def state_size(self) -> int:
        return (STATE_UNIT_FEATURES + 2) * (self.num_agents + self.num_enemies)

    @property
    def num_actions(self) -> int:
        """Padded action count: non-attack actions, then one attack per enemy slot."""
        return NUM_NON_ATTACK_ACTIONS + self.max_enemies

    @property
    def own_features(self) -> int:
        return OWN_FEATURES + NUM_NON_ATTACK_ACTIONS + self.id_bits

    ally_features = UNIT_FEATURES
    enemy_features = UNIT_FEATURES + 1
    state_features = STATE_UNIT_FEATURES


@struct.dataclass
class ObservationTokens:
    """Entity tokens of all agents of one time step (leading batch axes allowed)."""

    own: jax.Array  # [K, F_own]
    allies: jax.Array  # [K, A, F_ally]
    enemies: jax.Array  # [K, E, F_enemy]
    agent_mask: jax.Array  # [K] slot holds an agent (not padding)
    agent_alive: jax.Array  # [K]
    ally_mask: jax.Array  # [K, A] ally seen alive by this agent
    enemy_mask: jax.Array  # [K, E] enemy seen alive by this agent
    ally_exists: jax.Array  # [A] ally slot is not padding
    enemy_exists: jax.Array  # [E] enemy slot is not padding


@struct.dataclass
class StateTokens:
    """World-state tokens of one time step: one per ally unit and one per enemy unit."""

    allies: jax.Array  # [K, F_state]
    enemies: jax.Array  # [E, F_state]
    ally_alive: jax.Array  # [K]
    enemy_alive: jax.Array  # [E]


def pad_axis(x: jax.Array, axis: int, size: int) -> jax.Array:
    """``x`` zero-padded at the end of ``axis`` to ``size``."""
    pad = [(0, 0)] * x.ndim
    pad[axis] = (0, size - x.shape[axis])
    return jnp.pad(x, pad)


def agent_id_bits(layout: TokenLayout) -> jax.Array:
    """``[max_agents, id_bits]`` binary agent ids, least significant digit first."""
    ids = jnp.arange(layout.max_agents)[:, None]
    return ((ids >> jnp.arange(layout.id_bits)[None, :]) & 1).astype(jnp.float32)


def encode_last_actions(last_actions: jax.Array, num_enemies: int) -> tuple[jax.Array, jax.Array]:
    """``[K]`` previous actions as ``([K, 5]`` one-hot of a non-attack action, ``[K, M]``
    one-hot of the enemy attacked): ``-1`` (no previous action) is zeros in both."""
    last_actions = last_actions.astype(jnp.int32)
    move_code = jax.nn.one_hot(last_actions, NUM_NON_ATTACK_ACTIONS)  # -1 and attacks -> 0
    attacked = jax.nn.one_hot(last_actions - NUM_NON_ATTACK_ACTIONS, num_enemies)  # moves -> 0
    return move_code, attacked


def decode_last_actions(move_code: jax.Array, attacked: jax.Array) -> jax.Array:
    """Inverse of :func:`encode_last_actions`: ``[K]`` actions, ``-1`` where both are zero."""
    return jnp.where(
        attacked.any(-1),
        NUM_NON_ATTACK_ACTIONS + attacked.argmax(-1),
        jnp.where(move_code.any(-1), move_code.argmax(-1), -1),
    )


def observation_tokens(
    layout: TokenLayout, obs: jax.Array, last_actions: jax.Array
) -> ObservationTokens:
    """Split SMAX observations into padded entity tokens.

    Args:
        layout: the task's static token layout.
        obs: ``[K, obs_size]`` per-agent SMAX observations (``unit_list`` type).
        last_actions: ``[K]`` previous action of every agent, ``-1`` before the first step.

    Returns:
        Tokens padded to ``layout.max_agents`` agents and ``layout.max_enemies`` enemies.
    """
    k, m = layout.num_agents, layout.num_enemies
    chex.assert_shape(obs, (k, layout.obs_size))
    chex.assert_shape(last_actions, (k,))
    obs = obs.astype(jnp.float32)
    n_ally_feats = UNIT_FEATURES * (k - 1)
    allies = obs[:, :n_ally_feats].reshape(k, k - 1, UNIT_FEATURES)
    enemies = obs[:, n_ally_feats : n_ally_feats + UNIT_FEATURES * m].reshape(
        k, m, UNIT_FEATURES
    )
    own = obs[:, n_ally_feats + UNIT_FEATURES * m :]

    move_code, attacked = encode_last_actions(last_actions, m)
    enemies = jnp.concatenate([enemies, attacked[..., None]], axis=-1)
    own = jnp.concatenate([own, move_code, agent_id_bits(layout)[:k]], axis=-1)

    own = pad_axis(own, 0, layout.max_agents)
    allies = pad_axis(pad_axis(allies, 1, layout.max_allies), 0, layout.max_agents)
    enemies = pad_axis(pad_axis(enemies, 1, layout.max_enemies), 0, layout.max_agents)

    agent_mask = jnp.arange(layout.max_agents) < k
    ally_exists = jnp.arange(layout.max_allies) < k - 1
    enemy_exists = jnp.arange(layout.max_enemies) < m
    # SMAX zeroes dead and out-of-sight units, and every living unit has health > 0.
    return ObservationTokens(
        own=own,
        allies=allies,
        enemies=enemies,
        agent_mask=agent_mask,
        agent_alive=agent_mask & (own[:, 0] > 0),
        ally_mask=ally_exists[None, :] & (allies[..., 0] > 0),
        enemy_mask=enemy_exists[None, :] & (enemies[..., 0] > 0),
        ally_exists=ally_exists,
        enemy_exists=enemy_exists,
    )


def tokens_to_observation(
    layout: TokenLayout, tokens: ObservationTokens
) -> tuple[jax.Array, jax.Array]:
    """Inverse of :func:`observation_tokens`: ``([K, obs_size] obs, [K] last actions)``."""
    k, m = layout.num_agents, layout.num_enemies
    allies = tokens.allies[:k, : k - 1].reshape(k, -1)
    enemies = tokens.enemies[:k, :m, :UNIT_FEATURES].reshape(k, -1)
    own = tokens.own[:k, :OWN_FEATURES]
    obs = jnp.concatenate([allies, enemies, own], axis=-1)

    move_code = tokens.own[:k, OWN_FEATURES : OWN_FEATURES + NUM_NON_ATTACK_ACTIONS]
    attacked = tokens.enemies[:k, :m, UNIT_FEATURES]
    return obs, decode_last_actions(move_code, attacked)


def state_tokens(layout: TokenLayout, world_state: jax.Array) -> StateTokens:
    """Split a SMAX world state ``[state_size]`` into per-unit tokens with normalised positions."""
    k, m = layout.num_agents, layout.num_enemies
    chex.assert_shape(world_state, (layout.state_size,))
    units = world_state[: STATE_UNIT_FEATURES * (k + m)].reshape(k + m, STATE_UNIT_FEATURES)
    units = units.astype(jnp.float32)
    units = units.at[:, 1:3].divide(jnp.array([layout.map_width, layout.map_height]))
    allies = pad_axis(units[:k], 0, layout.max_agents)
    enemies = pad_axis(units[k:], 0, layout.max_enemies)
    return StateTokens(
        allies=allies,
        enemies=enemies,
        ally_alive=allies[:, 0] > 0,
        enemy_alive=enemies[:, 0] > 0,
    )


def tokens_to_state(layout: TokenLayout, tokens: StateTokens) -> jax.Array:
    """Inverse of :func:`state_tokens`: the flat SMAX world state."""
    k, m = layout.num_agents, layout.num_enemies
    units = jnp.concatenate([tokens.allies[:k], tokens.enemies[:m]], axis=0)
    units = units.at[:, 1:3].multiply(jnp.array([layout.map_width, layout.map_height]))
    teams = jnp.concatenate([jnp.zeros(k), jnp.ones(m)])
    types = jnp.asarray(layout.unit_types, dtype=jnp.float32)
    return jnp.concatenate([units.reshape(-1), teams, types])


def pad_avail_actions(layout: TokenLayout, avail: jax.Array) -> jax.Array:
    """Pad ``[K, 5 + M]`` availability masks to ``[max_agents, 5 + max_enemies]``.

    Padded enemy slots are never available; padded agents may only stop.
    """
    k = layout.num_agents
    chex.assert_shape(avail, (k, NUM_NON_ATTACK_ACTIONS + layout.num_enemies))
    avail = pad_axis(avail.astype(jnp.bool_), 1, layout.num_actions)
    padded_agents = jnp.zeros((layout.max_agents - k, layout.num_actions), jnp.bool_)
    padded_agents = padded_agents.at[:, NUM_NON_ATTACK_ACTIONS - 1].set(True)
    return jnp.concatenate([avail, padded_agents], axis=0)


def parallel_step_tokens(
    layout: TokenLayout, obs: jax.Array, last_actions: jax.Array, avail_actions: jax.Array
) -> tuple[ObservationTokens, jax.Array]:
    """Tokens and padded availability of one step of ``B`` parallel episodes (``[B, K, ...]``)."""
    tokens = jax.vmap(observation_tokens, in_axes=(None, 0, 0))(layout, obs, last_actions)
    avail = jax.vmap(pad_avail_actions, in_axes=(None, 0))(layout, avail_actions)
    return tokens, avail


def previous_actions(actions: jax.Array) -> jax.Array:
    """``[B, T, K]`` actions shifted one step later, ``-1`` at ``t = 0`` (no previous action)."""
    return jnp.concatenate([jnp.full_like(actions[:, :1], -1), actions[:, :-1]], axis=1)


def episode_tokens(
    layout: TokenLayout,
    obs: jax.Array,
    world_state: jax.Array,
    actions: jax.Array,
    avail_actions: jax.Array,
) -> tuple[ObservationTokens, StateTokens, jax.Array]:
    """Tokens, state tokens and padded availability of every step of ``[B, T]`` episodes."""

    def per_step(f):
        return jax.vmap(jax.vmap(f))

    tokens = per_step(lambda o, a: observation_tokens(layout, o, a))(obs, previous_actions(actions))
    states = per_step(lambda s: state_tokens(layout, s))(world_state)
    avail = per_step(lambda a: pad_avail_actions(layout, a))(avail_actions)
    return tokens, states, avail


__all__ = [
    "NUM_UNIT_TYPES",
    "ObservationTokens",
    "StateTokens",
    "TokenLayout",
    "agent_id_bits",
    "decode_last_actions",
    "encode_last_actions",
    "episode_tokens",
    "observation_tokens",
    "pad_avail_actions",
    "pad_axis",
    "parallel_step_tokens",
    "previous_actions",
    "state_tokens",
    "tokens_to_observation",
    "tokens_to_state",
]
