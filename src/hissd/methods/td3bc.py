"""Independent TD3-BC on MaMuJoCo (Fujimoto & Gu, "A Minimalist Approach to Offline
Reinforcement Learning", NeurIPS 2021; the paper's MAMuJoCo baseline): TD3 with a
behaviour-cloning term in the actor's objective, learnt per agent with the team reward.

Every agent ``k`` is its own TD3-BC learner on ``(o_k, a_k, r, o'_k)`` (``r`` the team
reward), with the networks shared across agents and tasks: a deterministic actor
``pi(o_k)`` and twin critics ``Q_1, Q_2(o_k, a_k)``, each with a target copy.

Critic (TD3, Fujimoto et al. 2018, Eqs. 14-15, "target policy smoothing" and "clipped
double Q-learning")::

    a~'_k = clip(pi_target(o'_k) + clip(N(0, sigma), -c, c), -1, 1)
    y     = r + gamma (1 - terminated) min_j Q_target_j(o'_k, a~'_k)
    L(Q)  = E[ sum_j (Q_j(o_k, a_k) - y)^2 ]

Actor (TD3-BC, Eq. 3), every ``policy_delay`` critic updates, with the target networks
moved towards the online ones (rate ``target_rate``) at the same steps::

    lambda = alpha / mean |Q_1(o_k, pi(o_k))|        (no gradient through lambda)
    L(pi)  = -lambda mean Q_1(o_k, pi(o_k)) + mean (pi(o_k) - a_k)^2

``lambda`` is computed from the batch as in the authors' code (the paper writes the mean
over the data's ``Q(s, a)``). Each expectation is the mean over tasks of each task's mean
(:func:`hissd.methods.mujoco_common.per_task_mean`).

The disabled agent: the environment applies 0 for it, so every action fed to a critic is
the applied one (data actions and policy actions times the action mask). Its critic
terms stay (its observation and the team reward are real data), but it is left out of
the actor's objective, both the Q term and the BC term, and out of ``lambda``.

Inputs: the shared pipeline's (:func:`hissd.methods.mujoco_common.input_normaliser`), by
default TD3-BC's own normalisation of the dataset's states (Eq. 5: mean and standard
deviation, epsilon 1e-3) applied to every agent's features, kept in the state and in the
policy's parameters so the evaluator acts on the same numbers; the rewards are scaled
too (the same switch), which TD3-BC's objective does not notice: ``lambda`` divides the
Q term by ``|Q|``'s scale, and Adam the critic's gradients by theirs.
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
from hissd.methods.losses import td3bc_actor_loss, td_target, twin_critic_error
from hissd.methods.mujoco_common import (
    BENCHMARK,
    Actor,
    ContinuousConfig,
    NormalisedPolicy,
    Normaliser,
    TwinCritic,
    adam,
    check_action_dim,
    input_normaliser,
    per_task_mean,
)


@dataclass(frozen=True)
class Td3BcConfig(ContinuousConfig):
    """TD3-BC's hyper-parameters: the authors' (alpha 2.5, noise 0.2 clipped at 0.5, actor
    every 2 critic updates) and the paper's MAMuJoCo gamma and target rate."""

    gamma: float = 0.99
    target_rate: float = 0.005  # of the target networks' moving averages
    alpha: float = 2.5  # weight of the normalised Q term against the BC term
    policy_noise: float = 0.2  # sigma of the target policy smoothing noise
    noise_clip: float = 0.5  # c
    policy_delay: int = 2  # critic updates per actor (and target) update


@struct.dataclass
class Td3BcState:
    actor: Any
    critic: Any
    target_actor: Any
    target_critic: Any
    actor_opt: Any
    critic_opt: Any
    actor_loss: jax.Array  # of the last actor update (its metrics between updates)
    bc_loss: jax.Array
    normaliser: Normaliser  # of the training data, fixed
    step: jax.Array


class Td3Bc:
    """Independent TD3-BC behind the Method interface."""

    benchmark = BENCHMARK
    horizon_invariant = False  # transitions: no padded steps to cut
    uses_data_statistics = True  # the trainer passes init the data's statistics

    def __init__(self, config: Td3BcConfig | None = None):
        self.config = config or Td3BcConfig()
        self.name = "td3-bc"
        hidden = tuple(self.config.hidden)
        self.actor = Actor(hidden, self.config.action_dim)
        self.critic = TwinCritic(hidden)
        self._policy = NormalisedPolicy(self.actor, self.config.action_dim)

    def init(
        self, key: jax.Array, batch: TransitionBatch, statistics: DataStatistics | None = None
    ) -> Td3BcState:
        """The initial state; the input pipeline of ``statistics`` (raw without them)."""
        check_action_dim(self.config, batch)
        actor_key, critic_key = jax.random.split(key)
        obs, actions = batch.obs[0, :1], batch.actions[0, :1]
        actor = self.actor.init(actor_key, obs)
        critic = self.critic.init(critic_key, obs, actions)
        optimiser = adam(self.config)
        zero = jnp.zeros((), jnp.float32)
        return Td3BcState(
            actor=actor, critic=critic, target_actor=actor, target_critic=critic,
            actor_opt=optimiser.init(actor), critic_opt=optimiser.init(critic),
            actor_loss=zero, bc_loss=zero,
            normaliser=input_normaliser(self.config, batch, statistics),
            step=jnp.zeros((), jnp.int32),
        )  # fmt: skip

    def critic_loss(
        self, params: Any, state: Td3BcState, batch: TransitionBatch, key: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        """TD3's clipped double-Q loss with target policy smoothing (module docstring),
        and the data's ``Q_1(o_k, a_k)`` (for the metrics)."""
        c = self.config
        mask = batch.action_mask[:, None]
        obs = batch.obs * batch.feature_mask[:, None]
        next_obs = batch.next_obs * batch.feature_mask[:, None]
        actions = batch.applied_actions()
        noise = jnp.clip(c.policy_noise * jax.random.normal(key, actions.shape),
                         -c.noise_clip, c.noise_clip)  # fmt: skip
        next_actions = jnp.clip(self.actor.apply(state.target_actor, next_obs) + noise, -1, 1)
        target_q = self.critic.apply(state.target_critic, next_obs, next_actions * mask).min(0)
        # terminated only: HalfCheetah's time limit is a truncation, so it bootstraps
        not_done = 1.0 - batch.terminated.astype(jnp.float32)
        target = td_target(batch.reward[..., None], not_done[..., None],
                           target_q, c.gamma)  # fmt: skip
        q = self.critic.apply(params, obs, actions)  # [2, N, B, K]
        errors = twin_critic_error(q, target)
        return per_task_mean(errors, jnp.ones_like(batch.acting())), q[0]

    def actor_loss(
        self, params: Any, critic: Any, batch: TransitionBatch
    ) -> tuple[jax.Array, tuple[jax.Array, jax.Array]]:
        """TD3-BC's actor objective (Eq. 3) over the acting agents; also its BC term and
        the mean ``Q_1(o_k, pi(o_k))``."""
        mask, acting = batch.action_mask[:, None], batch.acting()
        obs = batch.obs * batch.feature_mask[:, None]
        pi = self.actor.apply(params, obs) * mask  # what the joints would receive
        q = self.critic.apply(critic, obs, pi)[0]
        q_mean = per_task_mean(q, acting)
        bc = per_task_mean((pi - batch.applied_actions()) ** 2, mask)
        loss = td3bc_actor_loss(q_mean, per_task_mean(jnp.abs(q), acting), bc, self.config.alpha)
        return loss, (bc, q_mean)

    def update(
        self, state: Td3BcState, batch: TransitionBatch, key: jax.Array
    ) -> tuple[Td3BcState, dict]:
        c = self.config
        optimiser = adam(c)
        batch = state.normaliser.batch(batch)  # the pipeline's features, states and rewards
        (critic_loss, data_q), grads = jax.value_and_grad(self.critic_loss, has_aux=True)(
            state.critic, state, batch, key
        )
        updates, critic_opt = optimiser.update(grads, state.critic_opt, state.critic)
        critic = optax.apply_updates(state.critic, updates)
        state = state.replace(critic=critic, critic_opt=critic_opt, step=state.step + 1)

        def actor_step(state: Td3BcState) -> Td3BcState:
            (loss, (bc, _)), grads = jax.value_and_grad(self.actor_loss, has_aux=True)(
                state.actor, state.critic, batch
            )
            updates, actor_opt = optimiser.update(grads, state.actor_opt, state.actor)
            actor = optax.apply_updates(state.actor, updates)
            return state.replace(
                actor=actor, actor_opt=actor_opt, actor_loss=loss, bc_loss=bc,
                target_actor=momentum_update(actor, state.target_actor, c.target_rate),
                target_critic=momentum_update(state.critic, state.target_critic, c.target_rate),
            )  # fmt: skip

        # the delayed actor: only every policy_delay-th step computes it at all
        state = jax.lax.cond(state.step % c.policy_delay == 0, actor_step, lambda s: s, state)
        metrics = {
            "loss": critic_loss + state.actor_loss, "critic_loss": critic_loss,
            "actor_loss": state.actor_loss, "bc_loss": state.bc_loss,
            "q_data": per_task_mean(data_q, batch.acting()),
        }  # fmt: skip
        return state, metrics

    @property
    def policy(self) -> NormalisedPolicy:
        return self._policy

    def policy_params(self, state: Td3BcState) -> Any:
        return {"actor": state.actor, "normaliser": state.normaliser}
