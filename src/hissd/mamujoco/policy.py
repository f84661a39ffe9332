"""The policy interface for continuous-action (MaMuJoCo) tasks, and reference policies.

A continuous policy is one pure, jittable function

    ``act(params, obs, mask, key) -> actions``

with ``obs`` ``[N, K, F]`` (N episodes, K agents, F = padded observation + one-hot agent id,
:func:`hissd.mamujoco.env.policy_features`), ``mask`` ``[K, F]`` (1 on real features,
the task's :meth:`~hissd.mamujoco.env.MujocoTaskSpec.feature_mask`) and actions
``[N, K, A]`` in [-1, 1]. One set of parameters acts for every agent and every task: the
policy never learns which agent a task disables (that agent's action is cut by the
environment, :class:`~hissd.mamujoco.env.MaMuJoCoEnv`). Policies are stateless here
(no recurrence): the paper's MAMuJoCo methods act on the current observation.

The SMAX interface (:mod:`hissd.policy`) is separate: its actions are discrete and its
inputs entity tokens. Learned continuous methods (phase 2 of issue 15) provide ``init``
and ``act`` with this signature, so the evaluator (:mod:`hissd.mamujoco.evaluation`) and
the collector take them unchanged.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import flax.linen as nn
import jax
import jax.numpy as jnp

from hissd.errors import HissdError
from hissd.mamujoco.env import MujocoTaskSpec

Params = Any


@runtime_checkable
class ContinuousPolicy(Protocol):
    """``act(params, obs [N, K, F], mask [K, F], key) -> actions [N, K, A]``, jittable."""

    action_dim: int

    def act(self, params: Params, obs: jax.Array, mask: jax.Array, key: jax.Array) -> jax.Array:
        ...


@dataclass(frozen=True)
class ZeroPolicy:
    """Every joint at rest: actions 0 (the floor of a return: HalfCheetah only drifts)."""

    action_dim: int = 1

    def act(self, params: Params, obs: jax.Array, mask: jax.Array, key: jax.Array) -> jax.Array:
        return jnp.zeros((*obs.shape[:-1], self.action_dim), obs.dtype)


@dataclass(frozen=True)
class UniformRandomPolicy:
    """Actions uniform in [-1, 1], independent per episode, agent and step (D4RL's
    "random" quality)."""

    action_dim: int = 1

    def act(self, params: Params, obs: jax.Array, mask: jax.Array, key: jax.Array) -> jax.Array:
        shape = (*obs.shape[:-1], self.action_dim)
        return jax.random.uniform(key, shape, obs.dtype, -1.0, 1.0)


@dataclass(frozen=True)
class MLPPolicy:
    """A shared deterministic MLP, ``tanh`` output: the smallest learned-policy stand-in
    (the evaluator benchmark, tests), and the shape phase 2's decoders take. Masked
    features are zeroed before the first layer, so padding never reaches the weights."""

    hidden: Sequence[int] = (64, 64)
    action_dim: int = 1
    _module: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        hidden, action_dim = tuple(self.hidden), self.action_dim

        class _MLP(nn.Module):
            @nn.compact
            def __call__(self, x: jax.Array) -> jax.Array:
                for width in hidden:
                    x = nn.relu(nn.Dense(width)(x))
                return jnp.tanh(nn.Dense(action_dim)(x))

        object.__setattr__(self, "_module", _MLP())

    def init(self, key: jax.Array, spec: MujocoTaskSpec) -> Params:
        """Parameters for ``spec``'s feature size (the same for every task of a set)."""
        return self._module.init(key, jnp.zeros((1, spec.num_agents, spec.feature_size)))

    def act(self, params: Params, obs: jax.Array, mask: jax.Array, key: jax.Array) -> jax.Array:
        return self._module.apply(params, obs * mask)


def reference_policy(name: str, spec: MujocoTaskSpec) -> ContinuousPolicy:
    """``zero`` or ``random`` (:class:`ZeroPolicy`, :class:`UniformRandomPolicy`)."""
    if name == "zero":
        return ZeroPolicy(spec.action_dim)
    if name == "random":
        return UniformRandomPolicy(spec.action_dim)
    raise HissdError(f"unknown continuous policy {name!r}: expected zero or random")
