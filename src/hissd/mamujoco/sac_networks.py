"""The SAC behaviour learner's networks: the tanh-Gaussian actors (centralised, or one
shared per-agent MLP), the twin critics, the squashed sample, and the trained actor as a
policy (:class:`SACPolicy`) for the evaluator and the collector."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from hissd.errors import HissdError
from hissd.mamujoco.env import MujocoTaskSpec
from hissd.mamujoco.sac_config import ACTORS, LEGACY_ACTOR, SACConfig

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0  # the usual clamp (CleanRL, SB3)


# -------------------------------------------------------------------------------- networks
class Actor(nn.Module):
    """The centralised actor: joint features ``[B, K*F]`` -> mean and log-std of the
    pre-tanh Gaussian ``[B, K*A]``."""

    action_size: int
    hidden: int = 256

    @nn.compact
    def __call__(self, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        x = nn.relu(nn.Dense(self.hidden)(x))
        x = nn.relu(nn.Dense(self.hidden)(x))
        mean = nn.Dense(self.action_size)(x)
        log_std = jnp.clip(nn.Dense(self.action_size)(x), LOG_STD_MIN, LOG_STD_MAX)
        return mean, log_std


class AgentActor(nn.Module):
    """The decentralised actor, with :class:`Actor`'s signature: joint features
    ``[B, K*F]`` are split into the ``K`` agents' rows ``[B, K, F]``, one MLP (the same
    weights for every agent; the one-hot id in the row tells the joints apart) maps each
    row to that agent's mean and log-std ``[B, K, A]``, stacked back to ``[B, K*A]``. So
    agent k's action depends on agent k's features only."""

    num_agents: int
    action_dim: int = 1
    hidden: int = 256

    @nn.compact
    def __call__(self, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        batch = x.shape[:-1]
        x = x.reshape(*batch, self.num_agents, -1)  # Dense acts on the last axis: per agent
        x = nn.relu(nn.Dense(self.hidden)(x))
        x = nn.relu(nn.Dense(self.hidden)(x))
        mean = nn.Dense(self.action_dim)(x)
        log_std = jnp.clip(nn.Dense(self.action_dim)(x), LOG_STD_MIN, LOG_STD_MAX)
        return mean.reshape(*batch, -1), log_std.reshape(*batch, -1)


def actor_network(kind: str, num_agents: int, action_dim: int, hidden: int) -> nn.Module:
    """The actor of :attr:`SACConfig.actor` for ``num_agents`` agents of ``action_dim``
    (padded) action dimensions; both map ``[B, K*F]`` to ``[B, K*A]`` means and log-stds."""
    if kind == "decentralised":
        return AgentActor(num_agents, action_dim, hidden)
    if kind == "centralised":
        return Actor(num_agents * action_dim, hidden)
    raise HissdError(f"SAC actor {kind!r}: expected one of {', '.join(ACTORS)}")


def actor_for(config: SACConfig, spec: MujocoTaskSpec) -> nn.Module:
    return actor_network(config.actor, spec.num_agents, spec.action_dim, config.hidden)


class Critic(nn.Module):
    """``Q(features, applied action)`` -> ``[B]``."""

    hidden: int = 256

    @nn.compact
    def __call__(self, x: jax.Array, action: jax.Array) -> jax.Array:
        x = jnp.concatenate([x, action], axis=-1)
        x = nn.relu(nn.Dense(self.hidden)(x))
        x = nn.relu(nn.Dense(self.hidden)(x))
        return nn.Dense(1)(x)[..., 0]


class TwinCritic(nn.Module):
    """Two independent critics in one module (clipped double-Q): ``[2, B]``."""

    hidden: int = 256

    @nn.compact
    def __call__(self, x: jax.Array, action: jax.Array) -> jax.Array:
        twins = nn.vmap(Critic, variable_axes={"params": 0}, split_rngs={"params": True},
                        in_axes=None, out_axes=0, axis_size=2)  # fmt: skip
        return twins(self.hidden)(x, action)


def squashed_sample(
    mean: jax.Array, log_std: jax.Array, key: jax.Array, active: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """A tanh-squashed Gaussian sample and its log-density over the ``active`` dimensions
    (SAC's appendix C: ``log pi(a) = log N(u) - sum log(1 - tanh(u)^2)``)."""
    u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
    log_normal = -0.5 * (((u - mean) / jnp.exp(log_std)) ** 2 + 2 * log_std + jnp.log(2 * jnp.pi))
    # log(1 - tanh(u)^2), written stably: 2 (log 2 - u - softplus(-2u))
    log_jacobian = 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))
    return jnp.tanh(u), jnp.sum((log_normal - log_jacobian) * active, axis=-1)


# ---------------------------------------------------------------------------------- acting
@dataclass(frozen=True)
class SACPolicy:
    """The trained actor as a :class:`~hissd.mamujoco.policy.ContinuousPolicy`: all
    agents' features ``[N, K, F]`` in, the joint action ``[N, K, A]`` out (each agent's
    from its own row with the decentralised ``actor``); ``stochastic`` samples from the
    squashed Gaussian (the behaviour policy of the datasets), otherwise ``tanh(mean)``."""

    num_agents: int
    action_dim: int = 1
    hidden: int = 256
    stochastic: bool = True
    actor: str = LEGACY_ACTOR

    def act(self, params: Any, obs: jax.Array, mask: jax.Array, key: jax.Array) -> jax.Array:
        n = obs.shape[0]
        joint = (obs * mask).reshape(n, -1)
        network = actor_network(self.actor, self.num_agents, self.action_dim, self.hidden)
        mean, log_std = network.apply(params, joint)
        if self.stochastic:
            action, _ = squashed_sample(mean, log_std, key, jnp.ones_like(mean))
        else:
            action = jnp.tanh(mean)
        return action.reshape(n, self.num_agents, self.action_dim)


def policy_for(config: SACConfig, spec: MujocoTaskSpec, stochastic: bool = True) -> SACPolicy:
    return SACPolicy(spec.num_agents, spec.action_dim, config.hidden, stochastic, config.actor)
