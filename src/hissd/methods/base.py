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
"""

from __future__ import annotations

from typing import Any, Protocol

import jax

from hissd.data.sampler import TaskBatches
from hissd.policy import Params, Policy

State = Any
Metrics = dict[str, jax.Array]


class Method(Protocol):
    name: str
    config: Any

    def init(self, key: jax.Array, batches: TaskBatches) -> State: ...

    def update(
        self, state: State, batches: TaskBatches, key: jax.Array
    ) -> tuple[State, Metrics]: ...

    @property
    def policy(self) -> Policy: ...

    def policy_params(self, state: State) -> Params: ...
