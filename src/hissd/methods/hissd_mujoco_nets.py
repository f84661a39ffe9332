"""The networks of HiSSD for continuous actions (:mod:`hissd.methods.hissd_mujoco`): per-agent
MLPs shared across agents and tasks, sized by the method's config (``hidden``, ``dim =
hidden[-1]``), and the forward predictor's one transformer layer across the ``K`` agents'
skill tokens (:class:`hissd.methods.hissd_nets.AgentTransformer`, the SMAX HiSSD's).

The planner's modules are :class:`CommonSkillEncoder`, :class:`ForwardPredictor` and
:class:`ValueNet`; the controller's :class:`TaskSkillEncoder` and :class:`ActionDecoder`.
The parameter trees are named by the modules' attributes, so checkpoints do not depend
on which file defines them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import flax.linen as nn
import jax
import jax.numpy as jnp

from hissd.methods.hissd_nets import AgentTransformer
from hissd.nets import MLP

if TYPE_CHECKING:
    from hissd.methods.hissd_mujoco import HissdMujocoConfig


class CommonSkillEncoder(nn.Module):
    """``pi_h(o_k) -> c_k``: one agent's features -> its common skill ``[..., dim]``."""

    config: HissdMujocoConfig

    @nn.compact
    def __call__(self, features: jax.Array) -> jax.Array:
        return MLP((*self.config.hidden, self.config.dim))(features)


class ForwardPredictor(nn.Module):
    """``f(c_{1:K}) -> (s'_{t+1} [T, S], l^{1:K}_{t+1} [T, K, dim])`` of skill tokens ``[T, K,
    dim]``: one transformer layer across the agents' tokens; the state from the mean of the
    output tokens, each agent's next local information from its own token."""

    config: HissdMujocoConfig
    state_size: int

    @nn.compact
    def __call__(self, skills: jax.Array) -> tuple[jax.Array, jax.Array]:
        c = self.config
        out = AgentTransformer(c.dim, c.heads, c.hidden[0], name="EntityTransformer_0")(skills)
        next_state = MLP((c.hidden[0], self.state_size), name="state")(out.mean(-2))
        next_local = MLP((c.hidden[0], c.dim), name="local_information")(out)
        return next_state, next_local


class ValueNet(nn.Module):
    """``e(o_k)``, per-agent values ``v(e)`` and ``V_tot = sum_k |w_k(s)| v_k + b(s)``."""

    config: HissdMujocoConfig
    num_agents: int

    def setup(self):
        c = self.config
        self.encoder = MLP((*c.hidden, c.dim))
        self.head = MLP((c.hidden[0], 1))
        self.mixer_weight = MLP((c.hidden[0], self.num_agents))
        self.mixer_bias = MLP((c.hidden[0], 1))

    def embed(self, features: jax.Array) -> jax.Array:
        """``e(o)``: ``[..., K, F] -> [..., K, dim]``."""
        return self.encoder(features)

    def total(self, embedding: jax.Array, state: jax.Array) -> jax.Array:
        """``V_tot`` of per-agent embeddings ``[..., K, dim]`` (``e(o)`` or a predicted ``l``)
        and the global state ``[..., S]``: ``[...]``, monotonic in every agent's value."""
        values = self.head(embedding)[..., 0]
        weights = jnp.abs(self.mixer_weight(state))
        return (weights * values).sum(-1) + self.mixer_bias(state)[..., 0]

    def __call__(self, features: jax.Array, state: jax.Array) -> jax.Array:
        return self.total(self.embed(features), state)


class TaskSkillEncoder(nn.Module):
    """``g(o_k) -> z_k [..., dim]`` and its contrastive projection head."""

    config: HissdMujocoConfig

    def setup(self):
        self.encoder = MLP((*self.config.hidden, self.config.dim))
        self.projection = MLP((self.config.dim, self.config.dim))

    def __call__(self, features: jax.Array) -> jax.Array:
        return self.encoder(features)

    def project(self, z: jax.Array) -> jax.Array:
        return self.projection(z)

    def encode_and_project(self, features: jax.Array) -> jax.Array:
        return self.project(self(features))


class ActionDecoder(nn.Module):
    """``pi_l(o_k, c_k, z_k) -> a_k`` in (-1, 1): ``h = MLP([features, c])``, then
    ``tanh(MLP([h, z]))``."""

    config: HissdMujocoConfig

    @nn.compact
    def __call__(self, features: jax.Array, skill: jax.Array, task_skill: jax.Array):
        c = self.config
        h = MLP((*c.hidden, c.dim), name="decoder")(jnp.concatenate([features, skill], -1))
        head = MLP((c.hidden[-1], c.action_dim), name="action")
        return jnp.tanh(head(jnp.concatenate([nn.relu(h), task_skill], -1)))
