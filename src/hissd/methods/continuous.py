"""Pieces the continuous-action (MaMuJoCo) methods share: their config fields, the per-agent
MLP networks, the deterministic policy the evaluator plays, and the task-balanced masked
mean over stacked transition batches.

The paper's MAMuJoCo baselines (BC, independent TD3-BC, multi-agent IQL) are per-agent
learners with shared parameters: one network takes one agent's features (padded local
observation + one-hot agent id, :func:`hissd.envs.mamujoco.policy_features`) and, for a
critic, that agent's own action. Every task of the set has the same agents, so these are
plain MLPs, not the SMAX methods' entity transformers (:mod:`hissd.nets`).

The disabled agent of a task (its ``action_mask`` row is 0) still observes and is still
fed to the critics with the action its joint received (0), but it never enters an action
loss: the environment cuts whatever the policy outputs for it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from hissd.methods.common import flat, task_mean
from hissd.nets import MLP

TASK_KIND = "mamujoco"  # the task-set kind these methods train on (TaskSet.kind)


@dataclass(frozen=True)
class ContinuousConfig:
    """The fields every continuous method's config shares. Defaults are the paper's
    MAMuJoCo values (its appendix table: hidden 256, lr 5e-4)."""

    hidden: tuple[int, ...] = (256, 256)
    lr: float = 5e-4
    # per-agent action size: 1 on HalfCheetah 6x1 (the output width of the policy; checked
    # against the data at init)
    action_dim: int = 1


def adam(config: ContinuousConfig) -> optax.GradientTransformation:
    """Adam at ``config.lr``, the optimiser of TD3-BC and IQL (no weight decay, no clipping,
    as in their papers), over one flat vector (:func:`hissd.methods.common.flat`)."""
    return flat(optax.adam(config.lr))


def check_action_dim(config: ContinuousConfig, batch: Any) -> None:
    """Refuse batches whose actions do not have the config's ``action_dim``."""
    from hissd.config import ConfigError

    got = int(batch.actions.shape[-1])
    if got != config.action_dim:
        raise ConfigError(f"field 'action_dim' is {config.action_dim}, but the data's actions "
                          f"have {got} dimensions per agent")  # fmt: skip


def per_task_mean(values: jax.Array, mask: jax.Array) -> jax.Array:
    """The mean over tasks of each task's masked mean, for stacked ``[N, ...]`` values and a
    mask broadcastable to them (:func:`hissd.methods.common.task_mean`, the one helper)."""
    mask = jnp.broadcast_to(mask, values.shape)
    return task_mean(list(values), list(mask))


# -------------------------------------------------------------------------------- networks
class Actor(nn.Module):
    """``features [..., F] -> action [..., A]`` in (-1, 1): an MLP with a ``tanh`` output (the
    deterministic policy of BC and TD3-BC, the Gaussian mean of IQL)."""

    hidden: Sequence[int]
    action_dim: int

    @nn.compact
    def __call__(self, features: jax.Array) -> jax.Array:
        return jnp.tanh(MLP((*self.hidden, self.action_dim))(features))


class Critic(nn.Module):
    """``Q(o_k, a_k)``: one agent's features and its own action -> a value ``[...]``."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, features: jax.Array, action: jax.Array) -> jax.Array:
        return MLP((*self.hidden, 1))(jnp.concatenate([features, action], -1))[..., 0]


class TwinCritic(nn.Module):
    """Two independently initialised critics in one batched program: ``[2, ...]`` (TD3's
    clipped double Q, IQL's minimum of two Q functions)."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, features: jax.Array, action: jax.Array) -> jax.Array:
        twins = nn.vmap(Critic, variable_axes={"params": 0}, split_rngs={"params": True},
                        in_axes=None, out_axes=0, axis_size=2)  # fmt: skip
        return twins(self.hidden)(features, action)


class Value(nn.Module):
    """``V(o_k)``: one agent's features -> a value ``[...]``."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, features: jax.Array) -> jax.Array:
        return MLP((*self.hidden, 1))(features)[..., 0]


# ---------------------------------------------------------------------------------- policy
@dataclass(frozen=True)
class DeterministicPolicy:
    """A :class:`~hissd.continuous_policy.ContinuousPolicy` of an :class:`Actor`:
    ``act(params, obs [N, K, F], mask [K, F], key) -> actions [N, K, A]``, greedy (the key
    is unused). Masked features are zeroed before the first layer."""

    actor: Actor
    action_dim: int = 1

    def act(self, params: Any, obs: jax.Array, mask: jax.Array, key: jax.Array) -> jax.Array:
        return self.actor.apply(params, obs * mask)
