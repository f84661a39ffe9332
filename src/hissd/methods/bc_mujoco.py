"""BC on MaMuJoCo (the paper's MAMuJoCo behaviour-cloning baseline): a shared deterministic
policy regressed onto the dataset's actions.

One MLP with a ``tanh`` output acts for every agent of every task from that agent's
features (padded local observation + one-hot agent id). The loss is the mean squared error
to the applied actions on the action mask,

    ``L(pi) = sum_i E_{(o, a) ~ D_i} [ mean_{k, d : m_i[k, d] = 1} (pi(o_k)_d - a_{k, d})^2 ]``

averaged over the source tasks ``i`` (each task's expectation weighs the same), with
``m_i`` task ``i``'s action mask: the disabled agent's row is 0, so what the data hold for
it (always 0) and what the policy outputs for it (cut by the environment) never enter the
loss.

Its inputs are the shared pipeline's (:func:`hissd.methods.mujoco_common.input_normaliser`:
standardised features by default, ``normalise=false`` for raw ones); rewards are unused.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from hissd.mamujoco.sampler import DataStatistics, TransitionBatch
from hissd.methods.mujoco_common import (
    BENCHMARK,
    Actor,
    ContinuousConfig,
    NormalisedPolicy,
    Normaliser,
    adam,
    check_action_dim,
    input_normaliser,
    per_task_mean,
)


@dataclass(frozen=True)
class ContinuousBcConfig(ContinuousConfig):
    """Behaviour cloning on MaMuJoCo: the shared fields only (width, lr, action size, input
    pipeline)."""


@struct.dataclass
class ContinuousBcState:
    params: Any
    opt_state: Any
    normaliser: Normaliser  # of the training data, fixed
    step: jax.Array


class ContinuousBehaviourCloning:
    """BC with a deterministic ``tanh`` MLP behind the Method interface."""

    benchmark = BENCHMARK
    horizon_invariant = False  # transitions: no padded steps to cut
    uses_data_statistics = True  # the trainer passes init the data's statistics

    def __init__(self, config: ContinuousBcConfig | None = None):
        self.config = config or ContinuousBcConfig()
        self.name = "bc"
        self.actor = Actor(tuple(self.config.hidden), self.config.action_dim)
        self._policy = NormalisedPolicy(self.actor, self.config.action_dim)

    def init(
        self, key: jax.Array, batch: TransitionBatch, statistics: DataStatistics | None = None
    ) -> ContinuousBcState:
        """The initial state; the input pipeline of ``statistics`` (raw without them)."""
        check_action_dim(self.config, batch)
        params = self.actor.init(key, batch.obs[0, :1])
        return ContinuousBcState(
            params=params, opt_state=adam(self.config).init(params),
            normaliser=input_normaliser(self.config, batch, statistics),
            step=jnp.zeros((), jnp.int32),
        )  # fmt: skip

    def loss(self, params: Any, batch: TransitionBatch) -> tuple[jax.Array, dict]:
        """The masked squared error of the module docstring, and the mean absolute error, on
        a batch of the pipeline's inputs (:meth:`Normaliser.batch`: masked features 0)."""
        predicted = self.actor.apply(params, batch.obs)
        error = predicted - batch.actions
        mask = batch.action_mask[:, None]  # [N, 1, K, A]
        return per_task_mean(error**2, mask), {"action_error": per_task_mean(jnp.abs(error), mask)}

    def update(
        self, state: ContinuousBcState, batch: TransitionBatch, key: jax.Array
    ) -> tuple[ContinuousBcState, dict]:
        batch = state.normaliser.batch(batch)
        (loss, aux), grads = jax.value_and_grad(self.loss, has_aux=True)(state.params, batch)
        updates, opt_state = adam(self.config).update(grads, state.opt_state, state.params)
        new_state = state.replace(params=optax.apply_updates(state.params, updates),
                                  opt_state=opt_state, step=state.step + 1)  # fmt: skip
        return new_state, {"loss": loss, "bc_loss": loss, **aux}

    @property
    def policy(self) -> NormalisedPolicy:
        return self._policy

    def policy_params(self, state: ContinuousBcState) -> Any:
        return {"actor": state.params, "normaliser": state.normaliser}
