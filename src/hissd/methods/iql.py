"""Multi-agent IQL on MaMuJoCo (Kostrikov, Nair & Levine, "Offline Reinforcement Learning
with Implicit Q-Learning", ICLR 2022), in the independent form of the paper's MAMuJoCo
baseline (as in OMIGA's comparisons): every agent ``k`` is an IQL learner on its own
``(o_k, a_k, r, o'_k)`` with the team reward ``r``, the networks shared across agents and
tasks.

Per update, in the authors' order (value, policy, Q, then the target Q)::

    value  (Eq. 5)  L(V)  = E[ L2_tau(min_j Q_target_j(o_k, a_k) - V(o_k)) ],
                    L2_tau(u) = |tau - 1(u < 0)| u^2
    policy (Eq. 7)  L(pi) = -E[ min(exp(beta (min_j Q_target_j(o_k, a_k) - V(o_k))), 100)
                               * log pi(a_k | o_k) ]
    Q      (Eq. 6)  L(Q)  = E[ sum_j (r + gamma (1 - terminated) V(o'_k) - Q_j(o_k, a_k))^2 ]

with the expectile ``tau`` (``expectile``), the inverse temperature ``beta``
(``temperature``), and the target Q an exponential moving average (rate ``target_rate``).
The policy is IQL's Gaussian for MuJoCo: a ``tanh`` mean and a state-independent log
standard deviation (clipped to [-5, 2]); it acts with its mean. Each expectation is the
mean over tasks of each task's mean (:func:`hissd.methods.mujoco_common.per_task_mean`).

The disabled agent: its critic and value terms stay (its applied action, 0, and the team
reward are real data), but it is left out of the policy loss; its log-likelihood would
only teach the policy that agent's forced 0.

Inputs: the shared pipeline's (:func:`hissd.methods.mujoco_common.input_normaliser`,
computed once from the whole source data and kept in the state, so in the checkpoint and
the policy parameters). By default:

- rewards times ``1000 / (max return - min return)`` over the datasets' episodes, IQL's
  normalisation of MuJoCo locomotion (Kostrikov et al. 2022, Appendix B; 0.319 on the
  HalfCheetah expert data, whose returns span 216 to 3,351). The weight ``exp(beta A)``
  depends on the scale of ``A``: on the raw rewards (about 3 a step) the critic loss of
  the two Q functions averaged 7.0 over updates 5,000-10,000 of the small preset (seed 0),
  an error of about 1.9 per Q, which ``beta = 3`` turns into factors of ``exp(5.6)``,
  beyond the clip at 100: the weights were mostly the critic's noise. Normalised, the
  same updates averaged 0.62 (0.56 per Q, ``exp(1.7)``);
- observations standardised (TD3-BC's state normalisation, Fujimoto & Gu 2021, Eq. 5),
  which IQL leaves open and the pipeline gives every method alike.

``normalise=false`` gives the raw version. Not done:
IQL's cosine schedule of the actor's learning rate; it is constant, as for the other
methods.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from hissd.mamujoco.sampler import DataStatistics, TransitionBatch
from hissd.methods.common import momentum_update
from hissd.methods.losses import (
    advantage_weight,
    gaussian_log_prob,
    iql_actor_error,
    iql_value_error,
    td_target,
    twin_critic_error,
)
from hissd.methods.mujoco_common import (
    BENCHMARK,
    Actor,
    ContinuousConfig,
    NormalisedPolicy,
    Normaliser,
    TwinCritic,
    Value,
    adam,
    check_action_dim,
    input_normaliser,
    per_task_mean,
)

LOG_STD_BOUNDS = (-5.0, 2.0)  # IQL's Gaussian policy


@dataclass(frozen=True)
class IqlConfig(ContinuousConfig):
    """IQL's hyper-parameters: its authors' MuJoCo locomotion setting (expectile 0.7,
    inverse temperature 3.0, weight clip 100; Kostrikov et al. 2022, Appendix B; 0.9 goes
    with temperature 10 on AntMaze) with the paper's MAMuJoCo gamma and target rate. The
    0.9 of the paper's table is HiSSD's own epsilon (Eq. 3), not IQL's."""

    gamma: float = 0.99
    target_rate: float = 0.005  # of the target Q's moving average
    expectile: float = 0.7  # tau of Eq. 5
    temperature: float = 3.0  # beta of exp(beta * advantage)
    max_weight: float = 100.0


@struct.dataclass
class IqlState:
    actor: Any  # {"mean": Actor parameters, "log_std": [A]}
    critic: Any
    target_critic: Any
    value: Any
    actor_opt: Any
    critic_opt: Any
    value_opt: Any
    normaliser: Normaliser  # of the training data, fixed
    step: jax.Array


class Iql:
    """Independent multi-agent IQL behind the Method interface."""

    benchmark = BENCHMARK
    horizon_invariant = False  # transitions: no padded steps to cut
    uses_data_statistics = True  # the trainer passes init the data's statistics

    def __init__(self, config: IqlConfig | None = None):
        self.config = config or IqlConfig()
        self.name = "iql"
        hidden = tuple(self.config.hidden)
        self.actor = Actor(hidden, self.config.action_dim)  # the Gaussian's mean
        self.critic = TwinCritic(hidden)
        self.value = Value(hidden)
        self._policy = NormalisedPolicy(self.actor, self.config.action_dim)

    def init(
        self, key: jax.Array, batch: TransitionBatch, statistics: DataStatistics | None = None
    ) -> IqlState:
        """The initial state; the input pipeline of ``statistics`` (raw without them)."""
        c = self.config
        check_action_dim(c, batch)
        normaliser = input_normaliser(c, batch, statistics)
        actor_key, critic_key, value_key = jax.random.split(key, 3)
        obs, actions = batch.obs[0, :1], batch.actions[0, :1]
        actor = {"mean": self.actor.init(actor_key, obs),
                 "log_std": jnp.zeros((self.config.action_dim,), jnp.float32)}  # fmt: skip
        critic = self.critic.init(critic_key, obs, actions)
        value = self.value.init(value_key, obs)
        optimiser = adam(self.config)
        return IqlState(
            actor=actor, critic=critic, target_critic=critic, value=value,
            actor_opt=optimiser.init(actor), critic_opt=optimiser.init(critic),
            value_opt=optimiser.init(value), normaliser=normaliser,
            step=jnp.zeros((), jnp.int32),
        )  # fmt: skip

    def value_loss(self, params: Any, target_q: jax.Array, batch: TransitionBatch) -> jax.Array:
        """Eq. 5: the expectile regression of ``V(o_k)`` onto the target ``min_j Q_j``."""
        v = self.value.apply(params, batch.obs * batch.feature_mask[:, None])
        return per_task_mean(iql_value_error(target_q, v, self.config.expectile),
                             jnp.ones_like(batch.acting()))  # fmt: skip

    def actor_loss(self, params: Any, weight: jax.Array, batch: TransitionBatch) -> jax.Array:
        """Eq. 7: advantage-weighted log-likelihood of the applied actions, over the acting
        agents (``weight`` ``[N, B, K]``, already clipped and without gradient)."""
        mean = self.actor.apply(params["mean"], batch.obs * batch.feature_mask[:, None])
        log_std = jnp.clip(params["log_std"], *LOG_STD_BOUNDS)
        mask = batch.action_mask[:, None]
        # the log-density of the agent's whole action: a sum over its real dimensions
        log_prob = (gaussian_log_prob(batch.applied_actions(), mean, log_std) * mask).sum(-1)
        return per_task_mean(iql_actor_error(log_prob, weight), batch.acting())

    def critic_loss(self, params: Any, target: jax.Array, batch: TransitionBatch) -> jax.Array:
        """Eq. 6: both Q functions regressed onto ``r + gamma (1 - terminated) V(o'_k)``."""
        q = self.critic.apply(params, batch.obs * batch.feature_mask[:, None],
                              batch.applied_actions())  # fmt: skip
        return per_task_mean(twin_critic_error(q, target), jnp.ones_like(batch.acting()))

    def update(
        self, state: IqlState, batch: TransitionBatch, key: jax.Array
    ) -> tuple[IqlState, dict]:
        c = self.config
        optimiser = adam(c)
        batch = state.normaliser.batch(batch)  # normalised features, scaled rewards
        obs = batch.obs * batch.feature_mask[:, None]
        next_obs = batch.next_obs * batch.feature_mask[:, None]

        def step(params, opt_state, loss_fn, *args):
            loss, grads = jax.value_and_grad(loss_fn)(params, *args)
            updates, opt_state = optimiser.update(grads, opt_state, params)
            return optax.apply_updates(params, updates), opt_state, loss

        target_q = self.critic.apply(state.target_critic, obs, batch.applied_actions()).min(0)
        value, value_opt, value_loss = step(state.value, state.value_opt, self.value_loss,
                                            target_q, batch)  # fmt: skip
        advantage = target_q - self.value.apply(value, obs)
        weight = advantage_weight(advantage, c.temperature, c.max_weight)
        actor, actor_opt, actor_loss = step(state.actor, state.actor_opt, self.actor_loss,
                                            weight, batch)  # fmt: skip
        # terminated only: HalfCheetah's time limit is a truncation, so it bootstraps
        not_done = 1.0 - batch.terminated.astype(jnp.float32)
        target = td_target(batch.reward[..., None], not_done[..., None],
                           self.value.apply(value, next_obs), c.gamma)  # fmt: skip
        critic, critic_opt, critic_loss = step(state.critic, state.critic_opt, self.critic_loss,
                                               target, batch)  # fmt: skip
        new_state = IqlState(
            actor=actor, critic=critic, value=value,
            target_critic=momentum_update(critic, state.target_critic, c.target_rate),
            actor_opt=actor_opt, critic_opt=critic_opt, value_opt=value_opt,
            normaliser=state.normaliser, step=state.step + 1,
        )  # fmt: skip
        acting = batch.acting()
        metrics = {
            "loss": value_loss + actor_loss + critic_loss, "value_loss": value_loss,
            "actor_loss": actor_loss, "critic_loss": critic_loss,
            "advantage": per_task_mean(advantage, acting),
            "weight": per_task_mean(weight, acting),
            "log_std": jnp.clip(actor["log_std"], *LOG_STD_BOUNDS).mean(),
            "q_data": per_task_mean(target_q, jnp.ones_like(acting)),
            "reward_scale": state.normaliser.reward_scale,
        }  # fmt: skip
        return new_state, metrics

    @property
    def policy(self) -> NormalisedPolicy:
        return self._policy

    def policy_params(self, state: IqlState) -> Any:
        return {"actor": state.actor["mean"], "normaliser": state.normaliser}
