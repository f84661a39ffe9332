"""The one interface every offline method implements, so the trainer, the evaluator and
the reports never special-case a method.

A method is a small object holding its static config, with pure functions over explicit
state (PureJaxRL style):

- ``init(key, batches) -> state``: parameters, optimiser states, target networks;
- ``update(state, batches, key) -> (state, metrics)``: one jittable training step on a
  multi-task batch, one :class:`~hissd.data.sampler.Batch` per source task at that
  task's own sizes (:data:`~hissd.data.sampler.TaskBatches`); ``metrics["loss"]`` is
  the total objective the step minimised;
- ``policy`` and ``policy_params(state)``: a :class:`~hissd.policy.Policy` and the
  parameters it acts with, for the evaluator (decentralised execution).

Three class attributes say what the trainer (:mod:`hissd.training`) must know of it:

- ``benchmark``: the benchmark whose task sets it trains on (:mod:`hissd.benchmarks`):
  ``"smax"`` methods take one :class:`~hissd.data.sampler.Batch` per source task
  (:data:`~hissd.data.sampler.TaskBatches`, SMAC's data included) and act through a
  :class:`~hissd.policy.Policy`; ``"mamujoco"`` methods take one stacked
  :class:`~hissd.mamujoco.sampler.TransitionBatch` of every source task and act
  through a :class:`~hissd.mamujoco.policy.ContinuousPolicy`;
- ``horizon_invariant``: trailing padded steps never change the update, so batches may
  be cut to the sampler's smallest bucket that holds them (same numbers, less compute);
- ``uses_data_statistics``: ``init`` takes a third argument, the
  :class:`~hissd.mamujoco.sampler.DataStatistics` of the whole training data
  (IQL's and ODIS's normalisations), and keeps what it needs in the state, so that a
  checkpoint carries it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, TypeVar

import jax

from hissd.data.sampler import TaskBatches
from hissd.policy import Params, Policy

if TYPE_CHECKING:
    pass


@dataclass(frozen=True)
class MethodConfig:
    """The fields every method's config shares: the entity transformers' sizes and the
    optimiser (:func:`hissd.methods.common.clipped_adamw`). Defaults are the paper's SMAC
    values (its appendix table of hyper-parameters)."""

    dim: int = 64  # token width (HiSSD: the skill dimension per token)
    heads: int = 1
    layers: int = 1
    mlp_dim: int = 128
    lr: float = 1e-4
    weight_decay: float = 1e-4
    max_grad_norm: float = 10.0
    # Recompute the recurrent parts' per-step activations in the backward pass rather
    # than store them for every step (less memory; see benchmarks/hissd_update.py).
    remat: bool = True


State = Any
Metrics = dict[str, jax.Array]


BatchT = TypeVar("BatchT", contravariant=True)


class Method(Protocol[BatchT]):
    """An offline method over batches of type ``BatchT`` (:data:`SmaxMethod`,
    :data:`MujocoMethod`)."""

    name: str
    config: Any
    benchmark: ClassVar[str]
    horizon_invariant: ClassVar[bool]
    uses_data_statistics: ClassVar[bool]

    def init(self, key: jax.Array, batches: BatchT) -> State: ...

    def update(self, state: State, batches: BatchT, key: jax.Array) -> tuple[State, Metrics]: ...

    @property
    def policy(self) -> Policy: ...

    def policy_params(self, state: State) -> Params: ...


SmaxMethod = Method[TaskBatches]  # SMAX's and SMAC's methods
MujocoMethod = Method["TransitionBatch"]  # MaMuJoCo's
