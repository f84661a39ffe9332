"""The actor-critics the behaviour learner trains: MAPPO-size and MAT-style, on entity tokens.

Both read one time step of one environment: every agent's entity tokens ``[K, ...]``
(``hissd.envs.tokens``), the padded availability masks ``[K, A]`` and the world-state
tokens; the learner vmaps them over environments and time. Both are population-invariant
(per-kind embeddings, pooling or attention over entities, one attack logit per enemy
token), so a policy trained on one map starts a curriculum on another.

- :class:`MappoAgent`: MAPPO (Yu et al., 2022) with parameter sharing: a decentralised
  actor (each agent's action from its own tokens) and a centralised critic that also
  reads the world state (Deep-Sets encoders, as in :mod:`hissd.behavior.mappo_networks`).
- :class:`MatAgent`: a Multi-Agent Transformer (Wen et al., 2022, "Multi-Agent
  Reinforcement Learning is a Sequence Modeling Problem"). An encoder attends across the
  agents' observation summaries and gives each agent's value; a decoder picks the agents'
  actions one after another, agent ``i`` conditioned on the actions of agents ``< i``
  (causal attention over action embeddings). The joint policy is centralised: it is a
  data-generating expert, and a dataset made with it says so on its card.

Actions are embedded without a fixed action table: a non-attack action by its one-hot,
an attack by the acting agent's embedding of the attacked enemy, so the decoder also
works for any number of enemies. Nothing here steps an environment or learns.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import flax.linen as nn
import jax
import jax.numpy as jnp

from hissd.behavior.mappo_networks import DeepSetEncoder, masked_pool
from hissd.envs.maps import NUM_NON_ATTACK_ACTIONS, STOP_ACTION
from hissd.envs.tokens import ObservationTokens, StateTokens, TokenLayout
from hissd.policy import masked_logits, select_actions

Params = Any


def _log_prob_entropy(logits: jax.Array, avail: jax.Array, actions: jax.Array):
    """Per-agent log-probability of ``actions`` and entropy, over available actions only."""
    log_probs = jax.nn.log_softmax(masked_logits(logits, avail))
    log_prob = jnp.take_along_axis(log_probs, actions[..., None], -1)[..., 0]
    # zero the -inf of unavailable actions first: 0 * -inf would poison the gradient
    safe = jnp.where(jnp.isfinite(log_probs), log_probs, 0.0)
    entropy = -(jnp.exp(log_probs) * safe).sum(-1)
    return log_prob, entropy


def _choose(logits: jax.Array, avail: jax.Array, key: jax.Array, greedy: bool) -> jax.Array:
    logits = masked_logits(logits, avail)
    if greedy:
        return jnp.argmax(logits, -1).astype(jnp.int32)
    return jax.random.categorical(key, logits, -1).astype(jnp.int32)


class ActorCritic(Protocol):
    """What the learner needs of a network (one environment step, all ``K`` agents)."""

    name: str
    hidden: int
    centralised: bool  # the joint action depends on other agents' observations

    def init(self, key: jax.Array, tokens: ObservationTokens, states: StateTokens) -> Params: ...

    def sample(self, params, tokens, avail, states, key, greedy=False):
        """``(actions [K], log_prob [K], value [K])``."""
        ...

    def value(self, params, tokens, states) -> jax.Array: ...

    def evaluate(self, params, tokens, avail, states, actions):
        """``(log_prob [K], entropy [K], value [K])`` of given actions (teacher forcing)."""
        ...

    def policy(self) -> Any:
        """The acting policy (:class:`hissd.policy.Policy`) over :meth:`policy_params`."""
        ...

    def policy_params(self, params: Params) -> Params: ...


# ----------------------------------------------------------------------------------- MAPPO
class AttackHead(nn.Module):
    """One attack logit per enemy token: a query from the agent's summary dotted with a
    ``width``-d key of each enemy embedding. Linear in the enemy count, where an MLP over
    (summary, enemy) pairs cost 3x the rest of the actor; keys as narrow as the entity
    embeddings keep it cheap on maps with many enemies."""

    width: int

    @nn.compact
    def __call__(self, summary: jax.Array, enemies: jax.Array) -> jax.Array:
        query = nn.Dense(self.width, kernel_init=nn.initializers.orthogonal(0.01))(summary)
        keys = nn.Dense(self.width, use_bias=False)(enemies)
        return (query[..., None, :] * keys).sum(-1)


class EntityActor(nn.Module):
    """Logits ``[K, 5 + E]`` from each agent's own tokens (decentralised)."""

    hidden: int
    entity_width: int

    @nn.compact
    def __call__(self, tokens: ObservationTokens) -> jax.Array:
        summary, enemies = DeepSetEncoder(self.hidden, self.entity_width)(tokens)
        move = nn.Dense(NUM_NON_ATTACK_ACTIONS, kernel_init=nn.initializers.orthogonal(0.01))(
            summary
        )
        attack = AttackHead(self.entity_width)(summary, enemies)
        return jnp.concatenate([move, attack], axis=-1)


class StateCritic(nn.Module):
    """Team value from the world-state tokens (masked mean/max over living units),
    shared by all ``K`` agents: one critic pass per environment step, not per agent."""

    hidden: int
    entity_width: int

    @nn.compact
    def __call__(self, states: StateTokens, num_agents: int) -> jax.Array:
        allies = nn.relu(nn.Dense(self.entity_width, name="ally")(states.allies))
        enemies = nn.relu(nn.Dense(self.entity_width, name="enemy")(states.enemies))
        h = jnp.concatenate(
            [masked_pool(allies, states.ally_alive), masked_pool(enemies, states.enemy_alive)], -1
        )
        h = nn.relu(nn.Dense(self.hidden)(h))
        h = nn.relu(nn.Dense(self.hidden)(h))
        return jnp.broadcast_to(nn.Dense(1)(h)[..., 0:1], (*h.shape[:-1], num_agents))


class EntityPolicy:
    """:class:`EntityActor` behind :class:`hissd.policy.Policy` (decentralised, any map)."""

    centralised = False

    def __init__(self, hidden: int, entity_width: int):
        self.actor = EntityActor(hidden, entity_width)

    def initial_carry(self, layout: TokenLayout):
        return ()

    def act(self, params, carry, tokens, avail_actions, key, greedy):
        logits = self.actor.apply(params, tokens)
        return select_actions(logits, avail_actions, key, greedy), carry


class MappoAgent:
    """Shared decentralised actor + centralised critic (``params = {actor, critic}``)."""

    name = "mappo"
    centralised = False

    def __init__(self, hidden: int = 128, entity_width: int = 32):
        self.hidden, self.entity_width = hidden, entity_width
        self.actor = EntityActor(hidden, entity_width)
        self.critic = StateCritic(hidden, entity_width)

    def init(self, key, tokens, states):
        actor_key, critic_key = jax.random.split(key)
        return {
            "actor": self.actor.init(actor_key, tokens),
            "critic": self.critic.init(critic_key, states, tokens.own.shape[0]),
        }

    def sample(self, params, tokens, avail, states, key, greedy=False):
        logits = self.actor.apply(params["actor"], tokens)
        actions = _choose(logits, avail, key, greedy)
        log_prob, _ = _log_prob_entropy(logits, avail, actions)
        return actions, log_prob, self.value(params, tokens, states)

    def value(self, params, tokens, states):
        return self.critic.apply(params["critic"], states, tokens.own.shape[0])

    def evaluate(self, params, tokens, avail, states, actions):
        logits = self.actor.apply(params["actor"], tokens)
        log_prob, entropy = _log_prob_entropy(logits, avail, actions)
        return log_prob, entropy, self.value(params, tokens, states)

    def policy(self) -> EntityPolicy:
        return EntityPolicy(self.hidden, self.entity_width)

    def policy_params(self, params):
        return params["actor"]


# ------------------------------------------------------------------------------------- MAT
class _Block(nn.Module):
    """Pre-norm attention (queries ``x``, keys/values ``context``) + MLP, residual."""

    hidden: int
    heads: int

    @nn.compact
    def __call__(self, x, context, mask):
        attend = nn.MultiHeadDotProductAttention(num_heads=self.heads, qkv_features=self.hidden)
        x = x + attend(nn.LayerNorm()(x), nn.LayerNorm()(context), mask=mask)
        h = nn.gelu(nn.Dense(2 * self.hidden)(nn.LayerNorm()(x)))
        return x + nn.Dense(self.hidden)(h)


def _normal_apart(stddev: float) -> Callable:
    """``nn.initializers.normal(stddev)`` whose draw is kept apart from the scaling: in one
    compiled program XLA would fold the draw's own constant into ``stddev`` (one rounding
    fewer), so a state initialised in one program (``ppo_update.init_state``) would differ
    in the last bit from the op-by-op one every earlier policy started from."""

    def init(key: jax.Array, shape: tuple[int, ...], dtype: Any = jnp.float32) -> jax.Array:
        return jax.lax.optimization_barrier(jax.random.normal(key, shape, dtype)) * stddev

    return init


class MatNetwork(nn.Module):
    """MAT over entity tokens: ``encode`` (values) and ``decode`` (logits given actions)."""

    hidden: int = 64
    entity_width: int = 32
    heads: int = 1
    blocks: int = 1

    def setup(self):
        self.observation = DeepSetEncoder(self.hidden, self.entity_width)
        self.encoder = [_Block(self.hidden, self.heads) for _ in range(self.blocks)]
        self.value_head = nn.Sequential([nn.LayerNorm(), nn.Dense(self.hidden), nn.relu,
                                         nn.Dense(1)])  # fmt: skip
        self.start = self.param("start", _normal_apart(0.02), (self.hidden,))
        self.action_kind = nn.Dense(self.hidden)
        self.action_target = nn.Dense(self.hidden, use_bias=False)
        self.self_attention = [_Block(self.hidden, self.heads) for _ in range(self.blocks)]
        self.cross_attention = [_Block(self.hidden, self.heads) for _ in range(self.blocks)]
        small = nn.initializers.orthogonal(0.01)
        self.move_head = nn.Dense(NUM_NON_ATTACK_ACTIONS, kernel_init=small)
        self.attack_head = AttackHead(self.hidden)

    def encode(self, tokens: ObservationTokens):
        """``(representation [K, H], enemy embeddings [K, E, H], value [K])``."""
        summary, enemies = self.observation(tokens)
        keys = tokens.agent_alive[None, :] | ~tokens.agent_alive.any()  # never an empty row
        mask = jnp.broadcast_to(keys, (summary.shape[0], summary.shape[0]))[None]
        rep = summary
        for block in self.encoder:
            rep = block(rep, rep, mask)
        return rep, enemies, self.value_head(rep)[..., 0]

    def embed_actions(self, actions: jax.Array, enemies: jax.Array) -> jax.Array:
        """``[K, H]`` embeddings of the agents' actions (attacks by the target's embedding)."""
        kind = jax.nn.one_hot(jnp.minimum(actions, NUM_NON_ATTACK_ACTIONS),
                              NUM_NON_ATTACK_ACTIONS + 1)  # fmt: skip
        target = jnp.take_along_axis(
            enemies, jnp.clip(actions - NUM_NON_ATTACK_ACTIONS, 0)[:, None, None], axis=1
        )[:, 0]
        target = jnp.where((actions >= NUM_NON_ATTACK_ACTIONS)[:, None], target, 0.0)
        return self.action_kind(kind) + self.action_target(target)

    def decode(self, rep: jax.Array, enemies: jax.Array, actions: jax.Array) -> jax.Array:
        """Logits ``[K, 5 + E]``; row ``i`` depends on ``actions[:i]`` only."""
        k = rep.shape[0]
        embedded = self.embed_actions(actions, enemies)
        shifted = jnp.concatenate([self.start[None], embedded[:-1]], axis=0)
        causal = nn.make_causal_mask(jnp.ones((k,)))[0]  # [1, K, K]
        x = shifted
        for block in self.self_attention:
            x = block(x, x, causal)
        h = rep
        for block in self.cross_attention:
            h = block(h, x, causal)
        return jnp.concatenate([self.move_head(h), self.attack_head(h, enemies)], -1)

    def __call__(self, tokens: ObservationTokens, actions: jax.Array):
        rep, enemies, value = self.encode(tokens)
        return self.decode(rep, enemies, actions), value


class MatAgent:
    """MAT actor-critic; ``sample`` decodes the agents in order (``K`` decoder passes)."""

    name = "mat"
    centralised = True

    def __init__(self, hidden: int = 64, entity_width: int = 32, heads: int = 1, blocks: int = 1):
        self.hidden, self.entity_width = hidden, entity_width
        self.network = MatNetwork(hidden, entity_width, heads, blocks)

    def init(self, key, tokens, states):
        actions = jnp.full(tokens.agent_mask.shape, STOP_ACTION, jnp.int32)
        return self.network.init(key, tokens, actions)

    def sample(self, params, tokens, avail, states, key, greedy=False):
        net = self.network
        rep, enemies, value = net.apply(params, tokens, method=MatNetwork.encode)
        k = rep.shape[0]
        keys = jax.random.split(key, k)

        def decide(i, carry):
            actions, log_prob = carry
            logits = net.apply(params, rep, enemies, actions, method=MatNetwork.decode)[i]
            action = _choose(logits, avail[i], keys[i], greedy)
            action = jnp.where(tokens.agent_alive[i], action, STOP_ACTION)
            lp, _ = _log_prob_entropy(logits, avail[i], action)
            return actions.at[i].set(action), log_prob.at[i].set(lp)

        start = (jnp.full((k,), STOP_ACTION, jnp.int32), jnp.zeros((k,), jnp.float32))
        actions, log_prob = jax.lax.fori_loop(0, k, decide, start)
        return actions, log_prob, value

    def value(self, params, tokens, states):
        return self.network.apply(params, tokens, method=MatNetwork.encode)[2]

    def evaluate(self, params, tokens, avail, states, actions):
        logits, value = self.network.apply(params, tokens, actions)
        log_prob, entropy = _log_prob_entropy(logits, avail, actions)
        return log_prob, entropy, value

    def policy(self) -> MatPolicy:
        return MatPolicy(self)

    def policy_params(self, params):
        return params


class MatPolicy:
    """A MAT agent behind :class:`hissd.policy.Policy` (it sees every agent's tokens)."""

    centralised = True

    def __init__(self, agent: MatAgent):
        self.agent = agent

    def initial_carry(self, layout: TokenLayout):
        return ()

    def act(self, params, carry, tokens, avail_actions, key, greedy):
        actions, _, _ = self.agent.sample(params, tokens, avail_actions, None, key, greedy)
        return actions, carry


AGENTS = ("mappo", "mat")


def make_agent(
    name: str, hidden: int, entity_width: int = 32, heads: int = 1, blocks: int = 1
) -> ActorCritic:
    """An actor-critic by name (``mappo`` or ``mat``)."""
    if name == "mappo":
        return MappoAgent(hidden, entity_width)
    if name == "mat":
        return MatAgent(hidden, entity_width, heads, blocks)
    raise ValueError(f"unknown behaviour agent {name!r}: expected one of {AGENTS}")
