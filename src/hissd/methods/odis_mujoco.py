"""ODIS on MaMuJoCo (Zhang et al., "Discovering Generalizable Multi-agent Coordination
Skills from Multi-task Offline Data", ICLR 2023; the paper's MAMuJoCo baseline): the
SMAX method of :mod:`hissd.methods.odis` with per-agent MLPs and a continuous
skill-conditioned action decoder.

Two phases in one method (chosen by the update counter, inside jit):

1. Skill discovery (``pretrain_updates`` steps). A skill encoder ``q(z | o_k, a_k, s)``
   reads one agent's features, its applied action and the global state and picks one of
   ``skills`` discrete skills with a straight-through Gumbel-softmax. Two decoders make
   the skills meaningful: the skill-conditioned action decoder ``pi(o_k, z_k)`` (a
   ``tanh`` MLP, used at execution) reconstructs the agent's action (squared error on the
   action mask), and a state model ``f(s_t, z^{1:K})`` reconstructs the next global state
   from the current one and every agent's skill, so that skills carry the team's
   coordination. A small bonus on the entropy of the batch's average skill use keeps
   every skill in use::

       L_discovery = E[ ||pi(o_k, z_k) - a_k||^2_mask ] + E[ ||f(s_t, z) - s_{t+1}||^2 ]
                     - skill_entropy_bonus * H(mean skill use)

2. Skill-level conservative Q-learning. The frozen encoder labels each agent-step with its
   skill ``z_k``; a skill-value network ``Q(o_k, .)`` (one value per skill) is mixed into
   ``Q_tot(s, z) = mix_s(Q_1(o_1, z_1), ..., Q_K(o_K, z_K))`` by a monotonic QMIX mixer
   conditioned on the global state (Rashid et al. 2018: hypernetwork weights made
   non-negative), trained with double-Q TD targets and a conservative penalty::

       y     = r + gamma (1 - terminated) Q_tot_target(s', argmax_z Q(o'_k, z))
       L_Q   = E[(Q_tot(s, z) - y)^2] + conservative * E[C]

   ``C`` (``conservative_form``) is, by default (``"mixed"``), the authors' term (their
   learner, ``odis_learner.py``: ``Q_tot`` at every agent's greedy skill minus ``Q_tot``
   at the data's skills, the greedy skills without gradient), CQL's penalty with a max
   in place of the log-sum-exp on the *mixed* value; or (``"logsumexp"``) CQL(H) per
   agent (Kumar et al. 2020, Eq. 4), ``logsumexp_z Q(o_k, z) - Q(o_k, z_k)``. Why the
   mixed form: the TD error reaches an agent's value through the mixer, whose gain
   ``dQ_tot / dQ_k`` is not 1, while the per-agent penalty does not; measured on the
   HalfCheetah expert data, 1000 updates after 1000 of discovery (seed 0, the small
   preset's sizes, one batch of 64 transitions a task), the per-agent form left the skill
   values' greedy skill equal to the data's on 52 % of the agent-steps (rewards scaled to
   a return range of 20), the mixed form on 63 % (range 20 or 1000 alike). The skills
   are close to bins of the agent's action (the encoder sees it): the decoder's squared
   error on the data's actions was 0.03 with the data's skills and 0.7 to 1.0 with the
   greedy ones, so this agreement is what the policy's returns hang on. Those data came
   from a centralised SAC actor, whose action depends on joints an agent does not see; on
   the decentralised actor's data (the committed ones), seed 0 of the small preset at
   10,000 updates (4,000 of Q-learning) picks the data's skill on 76 % of the agent-steps
   (the decoder's squared error 0.019 with the data's skills, 0.24 with the greedy ones;
   the middle skill, actions near -0.2, is chosen on 3 % of the agent-steps against the
   data's 14 %), and returns 1,884 on the complete task where the centralised data gave
   166 at the end of training.

   The action decoder is frozen (no gradient reaches it), as in the authors' learner.

Execution: each agent picks ``z = argmax_z Q(o_k, z)`` and acts with ``pi(o_k, z)``.

Each expectation is the mean over tasks of each task's mean
(:func:`hissd.methods.mujoco_common.per_task_mean`). The disabled agent (its ``action_mask``
row is 0): its skill choice changes nothing in the environment, so it is left out of
every skill and action term (the decoder's error, the mixer's inputs, the CQL penalty);
the encoder still sees its applied action (0) when labelling it, and the state model
its label.

Defaults are the authors' SMAC settings (the ODIS repository's ``odis.yaml``: 3 skills,
CQL 5.0, discovery for 30 % of the updates), with the paper's MAMuJoCo widths, gamma and
target rate. Choices of this port (ODIS itself has no MaMuJoCo version): per-agent MLPs
over the padded features instead of the entity transformer (every task has the same
agents), the global state (HalfCheetah's 17 numbers) instead of state tokens, and a
QMIX mixer instead of the multi-task attention mixer, which mixes over state tokens.

Inputs: the shared pipeline's (:func:`hissd.methods.mujoco_common.input_normaliser`, from
the whole source data, kept in the state, so in the checkpoint and the policy parameters);
by default (``normalise=true``) the features and the
global state are standardised (TD3-BC's state normalisation, Fujimoto & Gu 2021, Eq. 5),
and the rewards scaled by ``1000 / (max return - min return)`` of the datasets' episodes
(IQL's, Kostrikov et al. 2022, Appendix B; ODIS's SMAC rewards come normalised by SMAC,
HalfCheetah's do not). On raw HalfCheetah states the state model's error was 44 times the
decoder's at the end of discovery (1.64 against 0.037, the earlier small-preset run of
``results/small-halfcheetah-expert-centralised``), so the skills were fitted to the torso's
velocities (standard deviation 10.5) rather than to the actions; on standardised states
the two terms are within a factor 2 (0.064 and 0.031 after 1000 discovery updates,
seed 0), both logged (``state_error``, ``bc_loss``).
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
from hissd.methods.common import agent_q_values, momentum_update
from hissd.methods.losses import (
    conservative_penalty,
    odis_discovery_loss,
    skill_usage_entropy,
    straight_through_gumbel_softmax,
    td_target,
)
from hissd.methods.mujoco_common import (
    BENCHMARK,
    Actor,
    ContinuousConfig,
    Normaliser,
    adam,
    check_action_dim,
    input_normaliser,
    per_task_mean,
)
from hissd.nets import MLP


@dataclass(frozen=True)
class OdisContinuousConfig(ContinuousConfig):
    """ODIS hyper-parameters: skill discovery for ``pretrain_updates``, then conservative
    Q-learning over the discovered skills."""

    skills: int = 3
    pretrain_updates: int = 300_000  # 30 % of the paper preset's 1e6 updates
    gumbel_temperature: float = 1.0
    skill_entropy_bonus: float = 0.01
    gamma: float = 0.99
    conservative: float = 5.0
    target_rate: float = 0.005
    mixer_dim: int = 32  # QMIX's mixing width
    conservative_form: str = "mixed"  # or "logsumexp" (module docstring)


class SkillEncoder(nn.Module):
    """``q(z | o_k, a_k, s)``: skill logits ``[..., K, skills]``."""

    hidden: Sequence[int]
    skills: int

    @nn.compact
    def __call__(self, features: jax.Array, actions: jax.Array, state: jax.Array) -> jax.Array:
        state = jnp.broadcast_to(state[..., None, :], (*features.shape[:-1], state.shape[-1]))
        return MLP((*self.hidden, self.skills))(jnp.concatenate([features, actions, state], -1))


class StateModel(nn.Module):
    """``f(s_t, z^{1:K}) -> s_{t+1}``: the next global state from the current one and every
    agent's skill (one-hot, 0 for agents left out)."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, state: jax.Array, skills: jax.Array) -> jax.Array:
        x = jnp.concatenate([state, skills.reshape(*skills.shape[:-2], -1)], -1)
        return MLP((*self.hidden, state.shape[-1]))(x)


class SkillDecoder(nn.Module):
    """``pi(o_k, z_k) -> a_k`` in (-1, 1): the skill-conditioned action decoder."""

    hidden: Sequence[int]
    action_dim: int

    @nn.compact
    def __call__(self, features: jax.Array, skill: jax.Array) -> jax.Array:
        return Actor(self.hidden, self.action_dim)(jnp.concatenate([features, skill], -1))


class SkillValue(nn.Module):
    """``Q(o_k, .)``: one value per skill, ``[..., K, skills]``."""

    hidden: Sequence[int]
    skills: int

    @nn.compact
    def __call__(self, features: jax.Array) -> jax.Array:
        return MLP((*self.hidden, self.skills))(features)


class MonotonicMixer(nn.Module):
    """QMIX's mixer (Rashid et al. 2018): ``Q_tot = mean_d w2(s)_d elu(q W1(s) + b1(s))_d
    + V(s)`` with ``W1, w2 >= 0`` (absolute values of hypernetwork outputs), so ``Q_tot``
    never decreases in any agent's value. ``q`` ``[..., K]``, ``state`` ``[..., S]``.

    A mean over the ``dim`` mixing units where QMIX sums them: summed, the randomly
    initialised mixer put out 20 to 500 on the standardised HalfCheetah states (median
    23 to 45 over a batch, before any Q update), against rewards of about 1 a step, and
    its EMA target fed that offset back for thousands of updates: the TD loss stayed at
    100-250 over the first 1000 Q updates after discovery (seed 0, the small preset's
    sizes). Averaged, it starts on the rewards' scale and the same updates' TD loss fell
    to 0.2-0.4. Monotonicity and the hypernetworks are QMIX's."""

    dim: int

    @nn.compact
    def __call__(self, q: jax.Array, state: jax.Array) -> jax.Array:
        k = q.shape[-1]
        w1 = jnp.abs(nn.Dense(k * self.dim, name="w1")(state)).reshape(*state.shape[:-1], k,
                                                                       self.dim)  # fmt: skip
        b1 = nn.Dense(self.dim, name="b1")(state)
        hidden = nn.elu(jnp.einsum("...k,...kd->...d", q, w1) + b1)
        w2 = jnp.abs(nn.Dense(self.dim, name="w2")(state))
        v = MLP((self.dim, 1), name="v")(state)[..., 0]
        return (hidden * w2).mean(-1) + v


@struct.dataclass
class OdisContinuousState:
    discovery: Any  # {"encoder", "decoder", "state_model"}
    values: Any  # {"q", "mixer"}
    target: Any  # EMA of values
    discovery_opt: Any
    values_opt: Any  # over values (the decoder is frozen after discovery)
    normaliser: Normaliser  # of the training data, fixed
    step: jax.Array


class OdisContinuous:
    """ODIS with a continuous skill-conditioned decoder behind the Method interface."""

    benchmark = BENCHMARK
    horizon_invariant = False  # transitions: no padded steps to cut
    uses_data_statistics = True  # the trainer passes init the data's statistics

    def __init__(self, config: OdisContinuousConfig | None = None):
        self.config = config or OdisContinuousConfig()
        c = self.config
        hidden = tuple(c.hidden)
        self.name = "odis-mujoco"
        self.encoder = SkillEncoder(hidden, c.skills)
        self.state_model = StateModel(hidden)
        self.decoder = SkillDecoder(hidden, c.action_dim)
        self.q = SkillValue(hidden, c.skills)
        self.mixer = MonotonicMixer(c.mixer_dim)
        self._policy = OdisContinuousPolicy(self)
        if c.conservative_form not in ("mixed", "logsumexp"):
            raise ConfigError(f"field 'conservative_form' is {c.conservative_form!r}, "
                              "expected 'mixed' or 'logsumexp'")  # fmt: skip

    def init(
        self, key: jax.Array, batch: TransitionBatch, statistics: DataStatistics | None = None
    ) -> OdisContinuousState:
        """The initial state; the normalisation of ``statistics`` (none without them)."""
        check_action_dim(self.config, batch)
        c = self.config
        normaliser = input_normaliser(c, batch, statistics)
        obs, actions, state = batch.obs[0, :1], batch.actions[0, :1], batch.state[0, :1]
        skill = jnp.zeros((*obs.shape[:-1], c.skills))
        keys = jax.random.split(key, 5)
        discovery = {
            "encoder": self.encoder.init(keys[0], obs, actions, state),
            "decoder": self.decoder.init(keys[1], obs, skill),
            "state_model": self.state_model.init(keys[2], state, skill),
        }
        values = {"q": self.q.init(keys[3], obs),
                  "mixer": self.mixer.init(keys[4], jnp.zeros(obs.shape[:-1]), state)}  # fmt: skip
        optimiser = adam(c)
        return OdisContinuousState(
            discovery=discovery, values=values, target=values,
            discovery_opt=optimiser.init(discovery), values_opt=optimiser.init(values),
            normaliser=normaliser, step=jnp.zeros((), jnp.int32),
        )  # fmt: skip

    def labels(self, encoder: Any, batch: TransitionBatch) -> jax.Array:
        """The encoder's skill of every agent-step, ``[N, B, K]`` (phase 2's actions)."""
        obs = batch.obs * batch.feature_mask[:, None]
        return self.encoder.apply(encoder, obs, batch.applied_actions(), batch.state).argmax(-1)

    # -- phase 1 ---------------------------------------------------------------------------
    def discovery_loss(
        self, discovery: Any, batch: TransitionBatch, key: jax.Array
    ) -> tuple[jax.Array, dict]:
        """``L_discovery`` of the module docstring, and its terms."""
        c = self.config
        obs = batch.obs * batch.feature_mask[:, None]
        actions, mask, acting = batch.applied_actions(), batch.action_mask[:, None], batch.acting()
        logits = self.encoder.apply(discovery["encoder"], obs, actions, batch.state)
        skill = straight_through_gumbel_softmax(logits, jax.random.gumbel(key, logits.shape),
                                                c.gumbel_temperature)  # fmt: skip
        decoded = self.decoder.apply(discovery["decoder"], obs, skill)
        reconstruction = per_task_mean((decoded - actions) ** 2, mask)
        predicted = self.state_model.apply(discovery["state_model"], batch.state,
                                           skill * acting[..., None])  # fmt: skip
        prediction = per_task_mean(((predicted - batch.next_state) ** 2).mean(-1),
                                   jnp.ones(batch.reward.shape))  # fmt: skip
        # each task's average skill use over its acting agents, averaged over the tasks
        use = jnp.stack([per_task_mean(p, acting) for p in jnp.moveaxis(jax.nn.softmax(logits),
                                                                       -1, 0)])  # fmt: skip
        skill_entropy = skill_usage_entropy(use)
        loss = odis_discovery_loss(reconstruction, prediction, skill_entropy,
                                   c.skill_entropy_bonus)  # fmt: skip
        return loss, dict(bc_loss=reconstruction, state_error=prediction,
                          skill_entropy=skill_entropy)  # fmt: skip

    def _discover(self, state: OdisContinuousState, batch: TransitionBatch, key: jax.Array):
        (loss, metrics), grads = jax.value_and_grad(self.discovery_loss, has_aux=True)(
            state.discovery, batch, key
        )
        updates, opt = adam(self.config).update(grads, state.discovery_opt, state.discovery)
        discovery = optax.apply_updates(state.discovery, updates)
        zero = jnp.zeros(())
        return state.replace(discovery=discovery, discovery_opt=opt), dict(
            loss=loss, td_loss=zero, cql=zero, q_total=zero, **metrics
        )

    # -- phase 2 ---------------------------------------------------------------------------
    def value_loss(
        self, values: Any, target_values: Any, discovery: Any, batch: TransitionBatch
    ) -> tuple[jax.Array, dict]:
        """``L_Q`` of the module docstring (double-Q TD of the mixed skill values plus the
        CQL penalty over skills), and its terms."""
        c = self.config
        acting = batch.acting()
        obs = batch.obs * batch.feature_mask[:, None]
        next_obs = batch.next_obs * batch.feature_mask[:, None]
        label = self.labels(discovery["encoder"], batch)
        # double Q: the online network picks the next skills, the target values them
        best_next = jax.lax.stop_gradient(self.q.apply(values["q"], next_obs)).argmax(-1)
        q_next = agent_q_values(self.q.apply(target_values["q"], next_obs), best_next) * acting
        total_next = self.mixer.apply(target_values["mixer"], q_next, batch.next_state)
        not_done = 1.0 - batch.terminated.astype(jnp.float32)
        target = jax.lax.stop_gradient(td_target(batch.reward, not_done, total_next, c.gamma))
        q = self.q.apply(values["q"], obs)
        total = self.mixer.apply(values["mixer"], agent_q_values(q, label) * acting, batch.state)
        td = per_task_mean((total - target) ** 2, jnp.ones(batch.reward.shape))
        if c.conservative_form == "mixed":
            greedy = agent_q_values(q, jax.lax.stop_gradient(q).argmax(-1)) * acting
            greedy_total = self.mixer.apply(values["mixer"], greedy, batch.state)
            cql = per_task_mean(greedy_total - total, jnp.ones(batch.reward.shape))
        else:
            every_skill = jnp.ones(q.shape, jnp.bool_)
            cql = per_task_mean(conservative_penalty(q, every_skill, label), acting)
        q_total = per_task_mean(total, jnp.ones(batch.reward.shape))
        return td + c.conservative * cql, dict(td_loss=td, cql=cql, q_total=q_total)

    def _learn_values(self, state: OdisContinuousState, batch: TransitionBatch, key: jax.Array):
        c = self.config
        (loss, metrics), grads = jax.value_and_grad(self.value_loss, has_aux=True)(
            state.values, state.target, state.discovery, batch
        )
        updates, opt = adam(c).update(grads, state.values_opt, state.values)
        values = optax.apply_updates(state.values, updates)
        # the frozen decoder's reconstruction of the data's actions, logged
        obs = batch.obs * batch.feature_mask[:, None]
        skill = jax.nn.one_hot(self.labels(state.discovery["encoder"], batch), c.skills)
        decoded = self.decoder.apply(state.discovery["decoder"], obs, skill)
        bc = per_task_mean((decoded - batch.applied_actions()) ** 2, batch.action_mask[:, None])
        new_state = state.replace(values=values, values_opt=opt,
                                  target=momentum_update(values, state.target, c.target_rate))
        zero = jnp.zeros(())
        return new_state, dict(loss=loss, bc_loss=bc, state_error=zero, skill_entropy=zero,
                               **metrics)  # fmt: skip

    def update(
        self, state: OdisContinuousState, batch: TransitionBatch, key: jax.Array
    ) -> tuple[OdisContinuousState, dict]:
        """Skill discovery for the first ``pretrain_updates`` steps, then skill-level
        conservative Q-learning (both branches are compiled; one runs), both on the
        normalised batch (features, states and rewards)."""
        batch = state.normaliser.batch(batch)
        new_state, metrics = jax.lax.cond(
            state.step < self.config.pretrain_updates,
            lambda s: self._discover(s, batch, key),
            lambda s: self._learn_values(s, batch, key),
            state,
        )
        return new_state.replace(step=state.step + 1), metrics

    @property
    def policy(self) -> OdisContinuousPolicy:
        return self._policy

    def policy_params(self, state: OdisContinuousState) -> Any:
        return {"q": state.values["q"], "decoder": state.discovery["decoder"],
                "normaliser": state.normaliser}


@dataclass(frozen=True)
class OdisContinuousPolicy:
    """A :class:`~hissd.mamujoco.policy.ContinuousPolicy`: each agent picks the skill with
    the highest Q and acts with the skill-conditioned decoder (greedy; the key is unused)."""

    method: OdisContinuous

    @property
    def action_dim(self) -> int:
        return self.method.config.action_dim

    def act(self, params: Any, obs: jax.Array, mask: jax.Array, key: jax.Array) -> jax.Array:
        m = self.method
        features = params["normaliser"].features(obs, mask)
        skill = m.q.apply(params["q"], features).argmax(-1)
        return m.decoder.apply(params["decoder"], features, jax.nn.one_hot(skill, m.config.skills))
