"""The task-balanced transition sampler of continuous-action (MaMuJoCo) datasets: the only
path from MaMuJoCo data into a trainer, the counterpart of :mod:`hissd.data.sampler`.

The paper's MAMuJoCo methods act on the current observation (no recurrence), so they learn
from single transitions ``(o_t, a_t, r_t, o_{t+1}, terminated_t)``, not from episodes. Every
source task's episodes are held as device arrays (one pytree argument, not constants in the
compiled program), flattened over (episode, step), with the flat positions of the filled
steps. One call draws ``B`` transitions from each task, uniformly among its filled steps,
whatever the task's number of episodes: each task's expectation is estimated from as many
samples as any other's, and losses average each task's mean (the paper's objectives are
sums over tasks of per-task expectations; :func:`hissd.methods.common.task_mean`).

Bootstrapping: ``terminated`` is the environment's termination only. HalfCheetah never
terminates; its episodes end by truncation at the step limit, so the last filled step of
an episode still bootstraps from ``o_{t+1}`` (stored: observations are valid for
``t = 0..len``, :mod:`hissd.mamujoco.data`).

Nothing here scales rewards or builds method targets; methods do. Actions are returned as
stored (the applied actions, 0 on the disabled agent); methods that must not depend on
the disabled agent's entries mask them with ``action_mask``
(:meth:`TransitionBatch.applied_actions`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from hissd.data.errors import InconsistentDataError, LayoutMismatchError, ShapeMismatchError
from hissd.layouts import MAMUJOCO_LAYOUT
from hissd.mamujoco.data import ContinuousEpisodeData
from hissd.mamujoco.env import policy_features

if TYPE_CHECKING:
    from hissd.mamujoco.env import MujocoTaskSpec


@struct.dataclass
class TransitionBatch:
    """``B`` transitions of each of ``N`` tasks, stacked ``[N, B, ...]`` (every task of a
    MaMuJoCo set has the same sizes: ``K`` agents, ``F`` policy features, ``A`` action
    dimensions, ``S`` state size).

    ``obs`` and ``next_obs`` are the policy's inputs (:func:`~hissd.mamujoco.env.
    policy_features`: padded observation, padding zeroed, one-hot agent id), the same
    features the evaluator feeds the policy.
    """

    obs: jax.Array  # [N, B, K, F] at t
    actions: jax.Array  # [N, B, K, A] the applied actions, as stored
    reward: jax.Array  # [N, B] the team reward, raw
    next_obs: jax.Array  # [N, B, K, F] at t + 1
    terminated: jax.Array  # [N, B] bool: the episode terminated after t (never truncation)
    state: jax.Array  # [N, B, S] the global state at t
    next_state: jax.Array  # [N, B, S] at t + 1
    feature_mask: jax.Array  # [N, K, F] 1 on real features (the task's feature_mask)
    action_mask: jax.Array  # [N, K, A] 1 on the action dimensions that reach a joint

    @property
    def num_tasks(self) -> int:
        return int(self.reward.shape[0])

    def acting(self) -> jax.Array:
        """``[N, 1, K]`` float: 1 for the agents whose actions reach a joint (0 for the
        disabled agent), broadcastable over the batch axis."""
        return self.action_mask.max(-1)[:, None].astype(jnp.float32)

    def applied_actions(self) -> jax.Array:
        """``[N, B, K, A]``: the actions times the action mask, what reached the joints
        whatever the disabled agent's entries hold."""
        return self.actions * self.action_mask[:, None]


def _task_arrays(spec: MujocoTaskSpec, data: ContinuousEpisodeData) -> dict[str, jax.Array]:
    """One task's episodes flattened over (episode, step), with the flat positions of its
    filled steps (``index``; ``index + 1`` is the next observation, in the same episode)."""
    n, t = data.num_episodes, data.max_len
    flat = lambda x: x.reshape(n * t, *x.shape[2:])
    index = np.flatnonzero(data.filled[..., 0].reshape(-1) > 0)
    return dict(
        obs=jnp.asarray(flat(data.obs), jnp.float32),
        state=jnp.asarray(flat(data.state), jnp.float32),
        actions=jnp.asarray(flat(data.actions), jnp.float32),
        reward=jnp.asarray(flat(data.reward)[:, 0], jnp.float32),
        terminated=jnp.asarray(flat(data.terminated)[:, 0] > 0),
        index=jnp.asarray(index, jnp.int32),
        feature_mask=jnp.asarray(spec.feature_mask(), jnp.float32),
        action_mask=jnp.asarray(data.action_mask, jnp.float32),
        # each episode's return, the sum of its filled steps' rewards (DataStatistics)
        episode_return=jnp.asarray((data.reward[..., 0] * (data.filled[..., 0] > 0)).sum(1),
                                   jnp.float32),
    )


@struct.dataclass
class DataStatistics:
    """Statistics of the source datasets, for the methods' normalisations
    (:class:`hissd.methods.mujoco_common.Normaliser`): the mean and standard deviation of the
    policy features and of the global state, and the range of the episodes' returns.

    Moments are task-balanced, the mean over tasks of each task's moments over its filled
    steps (the distribution the sampler draws from: every task equally often). Columns
    that are not observations (the padding, the one-hot agent id) get mean 0 and standard
    deviation 1: normalising would leave them as they are (padding) or erase them (the id,
    constant per agent row).
    """

    feature_mean: jax.Array  # [K, F]
    feature_std: jax.Array  # [K, F]
    observed: jax.Array  # [K, F] bool: the observation columns (not padding, not the id)
    state_mean: jax.Array  # [S]
    state_std: jax.Array  # [S]
    return_min: jax.Array  # [] the lowest episode return of any task
    return_max: jax.Array  # [] the highest


class TransitionSampler:
    """Draws ``batch_per_task`` transitions from every task, uniformly among its filled steps.

    Args:
        datasets: ``(task spec, episodes)`` per source task, in task order
            (:class:`~hissd.mamujoco.env.MujocoTaskSpec`,
            :class:`~hissd.mamujoco.data.ContinuousEpisodeData`), all of one size.
        batch_per_task: ``B``, transitions drawn from each task per call.

    ``data`` is the pytree of device arrays to pass to the jitted :meth:`sample_tasks`.

    Raises:
        LayoutMismatchError: a dataset of another layout than MaMuJoCo's.
        ShapeMismatchError: tasks whose agents, observations, actions or states differ in
            size (one network takes them all), or data that are not their task's sizes.
        InconsistentDataError: a task without a single transition.
    """

    def __init__(
        self, datasets: Sequence[tuple[MujocoTaskSpec, ContinuousEpisodeData]], batch_per_task: int
    ):
        if not datasets:
            raise ValueError("the sampler needs at least one dataset")
        self.specs = tuple(spec for spec, _ in datasets)
        first = self.specs[0]
        sizes = lambda s: (s.num_agents, s.obs_size, s.action_dim, s.state_size)
        for spec, data in datasets:
            where = f"<dataset of {spec.name}>"
            if getattr(spec, "data_layout", None) != MAMUJOCO_LAYOUT:
                raise LayoutMismatchError(
                    where, "layout", f"expected {MAMUJOCO_LAYOUT!r} like the dataset of "
                    f"{first.name} (one training run takes one observation layout), got "
                    f"{getattr(spec, 'data_layout', None)!r}",
                )  # fmt: skip
            if sizes(spec) != sizes(first):
                raise ShapeMismatchError(where, None, f"expected (agents, observation, action, "
                                         f"state) sizes {sizes(first)} like {first.name}, got "
                                         f"{sizes(spec)}")  # fmt: skip
            got = (data.num_agents, data.obs.shape[-1], data.action_dim, data.state.shape[-1])
            if got != sizes(spec):
                raise ShapeMismatchError(where, None, f"expected (agents, observation, action, "
                                         f"state) sizes {sizes(spec)} of task {spec.name!r}, "
                                         f"got {got}")  # fmt: skip
            if not np.any(data.filled):
                raise InconsistentDataError(where, "filled", "expected at least one transition")
        self.batch_per_task = int(batch_per_task)
        self.data = tuple(_task_arrays(spec, data) for spec, data in datasets)
        self.sizes = tuple(int(d["index"].shape[0]) for d in self.data)  # transitions per task

    @property
    def task_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.specs)

    @property
    def signature(self) -> tuple:
        """Everything the compiled sampling program depends on besides the data values."""
        return ("transitions", self.task_names, self.batch_per_task)

    def sample_tasks(
        self, data: tuple[dict[str, jax.Array], ...], key: jax.Array
    ) -> TransitionBatch:
        """``B`` transitions of every task, stacked ``[N, B, ...]``. Pure and jittable."""
        parts = []
        for spec, task, key_i in zip(self.specs, data, jax.random.split(key, len(data)),
                                     strict=True):  # fmt: skip
            # uniform over the task's filled steps, with replacement
            pick = jax.random.randint(key_i, (self.batch_per_task,), 0, task["index"].shape[0])
            now = task["index"][pick]
            nxt = now + 1
            parts.append(dict(
                obs=policy_features(spec, task["obs"][now]),
                actions=task["actions"][now],
                reward=task["reward"][now],
                next_obs=policy_features(spec, task["obs"][nxt]),
                terminated=task["terminated"][now],
                state=task["state"][now],
                next_state=task["state"][nxt],
                feature_mask=task["feature_mask"],
                action_mask=task["action_mask"],
            ))  # fmt: skip
        return TransitionBatch(**jax.tree.map(lambda *xs: jnp.stack(xs), *parts))

    def statistics(self, data: tuple[dict[str, jax.Array], ...]) -> DataStatistics:
        """:class:`DataStatistics` of every task's filled steps. Pure and jittable."""
        def moments(x: jax.Array) -> tuple[jax.Array, jax.Array]:
            return x.mean(0), (x**2).mean(0)

        feature_moments, state_moments = [], []
        for spec, task in zip(self.specs, data, strict=True):
            now = task["index"]
            feature_moments.append(moments(policy_features(spec, task["obs"][now])))
            state_moments.append(moments(task["state"][now]))

        def mean_std(per_task):
            first, second = (jnp.stack(m).mean(0) for m in zip(*per_task, strict=True))
            return first, jnp.sqrt(jnp.maximum(second - first**2, 0.0))

        feature_mean, feature_std = mean_std(feature_moments)
        # the observation columns (obs_mask is the same for every task of a set)
        observed = jnp.concatenate([jnp.asarray(self.specs[0].obs_mask(), jnp.bool_),
                                    jnp.zeros((feature_mean.shape[0],) * 2, jnp.bool_)], -1)
        state_mean, state_std = mean_std(state_moments)
        returns = jnp.concatenate([task["episode_return"] for task in data])
        return DataStatistics(
            feature_mean=jnp.where(observed, feature_mean, 0.0),
            feature_std=jnp.where(observed, feature_std, 1.0), observed=observed,
            state_mean=state_mean, state_std=state_std,
            return_min=returns.min(), return_max=returns.max(),
        )  # fmt: skip


def example_transition_batch(
    specs: Sequence[MujocoTaskSpec], batch_per_task: int = 1
) -> TransitionBatch:
    """Zero batches with the shapes of ``specs`` (to build parameter templates)."""
    datasets = []
    for spec in specs:
        n, t, k = 1, 2, spec.num_agents
        datasets.append((spec, ContinuousEpisodeData(
            obs=np.zeros((n, t, k, spec.obs_size), np.float32),
            state=np.zeros((n, t, spec.state_size), np.float32),
            actions=np.zeros((n, t, k, spec.action_dim), np.float32),
            reward=np.zeros((n, t, 1), np.float32), terminated=np.zeros((n, t, 1), np.uint8),
            filled=np.array([[[1], [0]]], np.int64), obs_mask=spec.obs_mask().astype(np.uint8),
            action_mask=spec.action_mask().astype(np.uint8),
            episode_return=np.zeros(n, np.float32), episode_length=np.ones(n, np.int32),
        )))  # fmt: skip
    sampler = TransitionSampler(datasets, batch_per_task)
    return sampler.sample_tasks(sampler.data, jax.random.PRNGKey(0))
