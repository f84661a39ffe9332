"""Pieces the continuous-action (MaMuJoCo) methods share: their config fields, the one input
pipeline every method learns and acts through (:class:`Normaliser`, :func:`input_normaliser`),
the per-agent MLP networks, the deterministic policy the evaluator plays, and the
task-balanced masked mean over stacked transition batches.

The paper's MAMuJoCo baselines (BC, independent TD3-BC, multi-agent IQL) are per-agent
learners with shared parameters: one network takes one agent's features (padded local
observation + one-hot agent id, :func:`hissd.mamujoco.env.policy_features`) and, for a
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
from flax import struct

from hissd.config import ConfigError
from hissd.mamujoco.sampler import DataStatistics, TransitionBatch
from hissd.methods.common import flat, task_mean
from hissd.nets import MLP

BENCHMARK = "mamujoco"  # the benchmark these methods train on (hissd.benchmarks)


@dataclass(frozen=True)
class ContinuousConfig:
    """The fields every continuous method's config shares. Defaults are the paper's
    MAMuJoCo values (its appendix table: hidden 256, lr 5e-4)."""

    hidden: tuple[int, ...] = (256, 256)
    lr: float = 5e-4
    # per-agent action size: 1 on HalfCheetah 6x1 (the output width of the policy; checked
    # against the data at init)
    action_dim: int = 1
    # The one switch of the input pipeline, the same for every method so that no method
    # learns from inputs another lacks: observations and states standardised with the
    # source data's statistics (TD3-BC's Eq. 5) and rewards scaled to a return range of
    # ``return_range`` (IQL's Appendix B). False: raw features, states and rewards.
    normalise: bool = True
    return_range: float = 1000.0  # R of R / (max return - min return)
    reward_scale: float = 1.0  # a further factor on the rewards, either way


def adam(config: ContinuousConfig) -> optax.GradientTransformation:
    """Adam at ``config.lr``, the optimiser of TD3-BC and IQL (no weight decay, no clipping,
    as in their papers), over one flat vector (:func:`hissd.methods.common.flat`)."""
    return flat(optax.adam(config.lr))


def check_action_dim(config: ContinuousConfig, batch: Any) -> None:
    """Refuse batches whose actions do not have the config's ``action_dim``."""
    got = int(batch.actions.shape[-1])
    if got != config.action_dim:
        raise ConfigError(f"field 'action_dim' is {config.action_dim}, but the data's actions "
                          f"have {got} dimensions per agent")  # fmt: skip


def per_task_mean(values: jax.Array, mask: jax.Array) -> jax.Array:
    """The mean over tasks of each task's masked mean, for stacked ``[N, ...]`` values and a
    mask broadcastable to them (:func:`hissd.methods.common.task_mean`, the one helper)."""
    mask = jnp.broadcast_to(mask, values.shape)
    return task_mean(list(values), list(mask))


# --------------------------------------------------------------------------- normalisation
STD_EPS = 1e-3  # TD3-BC's epsilon added to the standard deviation (its Eq. 5 and code)


@struct.dataclass
class Normaliser:
    """The dataset normalisation a method learns under and acts with, kept in the method's
    state (so in its checkpoint) and in its policy parameters: evaluation, a resumed run
    and training all see one set of numbers.

    - Observations (and the global state): ``(x - mean) / (std + eps)`` with the source
      datasets' task-balanced statistics (:class:`~hissd.mamujoco.sampler.
      DataStatistics`), TD3-BC's state normalisation (Fujimoto & Gu 2021, Eq. 5, eps
      1e-3). HalfCheetah's features differ in scale by 100x (joint angles' standard
      deviation 0.11, the torso's forward velocity 10.5, on the expert data), which the
      first layer would otherwise have to undo. The one-hot agent id and the padding are
      left as they are (mean 0, standard deviation 1 in the statistics).
    - Rewards: times ``reward_scale``, which is ``R / (max return - min return)`` over
      the datasets' episodes, for a method's target range ``R`` (its config's
      ``return_range``), times the config's ``reward_scale``: IQL's normalisation of
      MuJoCo locomotion with ``R = 1000`` (Kostrikov et al. 2022, Appendix B). The range
      is over every source task's episodes together, since one critic serves them all.
    """

    feature_mean: jax.Array  # [K, F]
    feature_std: jax.Array  # [K, F], eps included
    state_mean: jax.Array  # [S]
    state_std: jax.Array  # [S], eps included
    reward_scale: jax.Array  # []

    @staticmethod
    def identity(batch: TransitionBatch, reward_scale: float = 1.0) -> Normaliser:
        """No normalisation (raw features and states), rewards times ``reward_scale``: the
        pipeline switched off, or a method initialised without statistics (tests,
        parameter templates)."""
        k, f, s = batch.obs.shape[-2], batch.obs.shape[-1], batch.state.shape[-1]
        return Normaliser(jnp.zeros((k, f)), jnp.ones((k, f)), jnp.zeros((s,)), jnp.ones((s,)),
                          jnp.asarray(reward_scale, jnp.float32))  # fmt: skip

    @staticmethod
    def from_statistics(
        statistics: DataStatistics, return_range: float, reward_scale: float = 1.0
    ) -> Normaliser:
        """The normalisation of ``statistics``: observations and states standardised;
        rewards times ``return_range / (max return - min return)`` when ``return_range``
        is not 0 (the datasets' range floored at 1e-6 against equal returns), times
        ``reward_scale``."""
        scale = jnp.asarray(reward_scale, jnp.float32)
        if return_range:
            spread = jnp.maximum(statistics.return_max - statistics.return_min, 1e-6)
            scale = scale * return_range / spread
        return Normaliser(
            feature_mean=statistics.feature_mean,
            # the id and padding columns stay as they are
            feature_std=jnp.where(statistics.observed, statistics.feature_std + STD_EPS, 1.0),
            state_mean=statistics.state_mean, state_std=statistics.state_std + STD_EPS,
            reward_scale=scale,
        )  # fmt: skip

    def features(self, obs: jax.Array, mask: jax.Array) -> jax.Array:
        """Policy features ``[..., K, F]`` normalised, masked features 0 (``mask`` ``[K, F]``
        or broadcastable): the one function training and acting both call."""
        return (obs - self.feature_mean) / self.feature_std * mask

    def states(self, state: jax.Array) -> jax.Array:
        return (state - self.state_mean) / self.state_std

    def batch(self, batch: TransitionBatch) -> TransitionBatch:
        """``batch`` with normalised features (masked features 0) and states, and scaled
        rewards: what the losses see."""
        mask = batch.feature_mask[:, None]
        return batch.replace(
            obs=self.features(batch.obs, mask), next_obs=self.features(batch.next_obs, mask),
            state=self.states(batch.state), next_state=self.states(batch.next_state),
            reward=batch.reward * self.reward_scale,
        )  # fmt: skip


def input_normaliser(
    config: ContinuousConfig, batch: TransitionBatch, statistics: DataStatistics | None
) -> Normaliser:
    """The :class:`Normaliser` of ``config``'s input pipeline, the one every MaMuJoCo method
    calls in ``init``: the source data's ``statistics`` (observations, states and the
    returns' range) when ``config.normalise``; otherwise, or without statistics (parameter
    templates, tests), raw inputs with rewards times ``config.reward_scale``."""
    if statistics is None or not config.normalise:
        return Normaliser.identity(batch, config.reward_scale)
    return Normaliser.from_statistics(statistics, config.return_range, config.reward_scale)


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
class NormalisedPolicy:
    """A :class:`~hissd.mamujoco.policy.ContinuousPolicy` of an :class:`Actor`:
    ``act(params, obs [N, K, F], mask [K, F], key) -> actions [N, K, A]``, greedy (the key
    is unused), on the features the actor learnt from: ``params`` is ``{"actor": ...,
    "normaliser": Normaliser}`` (:meth:`Normaliser.features`, the same function as in
    training; masked features are 0)."""

    actor: Actor
    action_dim: int = 1

    def act(self, params: Any, obs: jax.Array, mask: jax.Array, key: jax.Array) -> jax.Array:
        return self.actor.apply(params["actor"], params["normaliser"].features(obs, mask))
