"""ODIS on MaMuJoCo (Zhang et al., "Discovering Generalizable Multi-agent Coordination
Skills from Multi-task Offline Data", ICLR 2023; the paper's MAMuJoCo baseline) as its
authors wrote it (their repository, LAMDA-RL/ODIS: ``src/learners/multi_task/
odis_learner.py``, ``src/modules/agents/multi_task/odis_agent.py``,
``src/controllers/multi_task/mt_odis_controller.py``, ``src/config/algs/odis.yaml``,
``src/config/default.yaml``), with per-agent MLPs and a continuous skill-conditioned
action decoder in place of their entity transformers and discrete action head.

Two phases in one method (chosen by the update counter, inside jit):

1. Skill discovery (``pretrain_updates`` steps; the authors' ``train_vae``). A state-based
   skill encoder ``q(z | o_k, a_k, s)`` (an MLP trunk and a linear head, the authors'
   ``state_encoder`` and ``encoder``) gives logits over ``skills`` discrete skills; a
   Gumbel-softmax sample ``y`` of them (soft, temperature 1: ``F.gumbel_softmax``'s
   defaults, ``hard=False``) conditions the action decoder ``pi(o_k, y)`` (a ``tanh`` MLP,
   used at execution), which reconstructs the agent's action::

       L_discovery = E[ ||pi(o_k, y_k) - a_k||^2_mask ]
                     + beta E[ mean_z y_kz (log y_kz - log(1 / skills)) ]

   the second term the authors' KL of the sample to the uniform skill prior, its mean
   over the skill axis included (``kl_seq_skill.mean()``), ``beta = 0.001``. Their action
   term is the discrete action's cross-entropy; here the continuous action's squared
   error (a fixed-variance Gaussian's negative log-likelihood up to a constant). Nothing
   else: no next-state model, no bonus on the skills' use.

2. Skill-level conservative Q-learning (the authors' ``train_policy``). The frozen encoder
   labels each agent-step with its skill ``z_k = argmax q(z | o_k, a_k, s)``. An
   observation trunk ``h(o_k)`` (their ``obs_encoder``) feeds two linear heads: the skill
   values ``Q(o_k, .) = W_Q h(o_k)`` (their ``Qnet``) and the observation-based skill head,
   which is the encoder's own head applied to ``h(o_k)`` (their ``encoder`` module is one
   ``nn.Linear``, called on the state encoder's output in discovery and on the observation
   encoder's here, and frozen in this phase). A monotonic QMIX mixer conditioned on the
   global state mixes ``Q_tot(s, z) = mix_s(Q_1(o_1, z_1), ..., Q_K(o_K, z_K))``::

       y    = r + gamma (1 - terminated) Q_tot_target(s', argmax_z Q(o'_k, z))
       L_Q  = E[(Q_tot(s, z) - y)^2] + alpha E[C] + coef_dist E[CE(head(h(o_k)), z_k)]

   with ``alpha = 5.0`` (``coef_conservative``) and ``coef_dist = 5.0``: the skill head's
   cross-entropy to the encoder's labels trains the observation trunk that the skill
   values share, so their features are those that predict the data's skills. ``C``
   (``conservative_form``) is, by default (``"mixed"``), the authors' term: ``Q_tot`` at
   every agent's greedy skill (without gradient through the argmax) minus ``Q_tot`` at
   the data's skills; or (``"logsumexp"``) CQL(H) per agent (Kumar et al. 2020, Eq. 4),
   ``logsumexp_z Q(o_k, z) - Q(o_k, z_k)``. Why the mixed form: the TD error reaches an
   agent's value through the mixer, whose gain ``dQ_tot / dQ_k`` is not 1, while the
   per-agent penalty does not; measured with the earlier version of this port on the
   centralised SAC actor's HalfCheetah expert data (1000 updates after 1000 of discovery,
   seed 0, the small preset's sizes), the per-agent form left the greedy skill equal to
   the data's on 52 % of the agent-steps, the mixed form on 63 %.

   The target network (skill values, trunk and mixer) is a hard copy of the online one,
   made after every ``target_update_interval`` (80) Q-learning updates, and the initial
   (untrained) network until the first copy, as in the authors' learner (``_update_
   targets``, ``target_update_interval: 80``). The encoder, its head and the action decoder
   get no gradient in this phase (the authors set ``requires_grad_(False)`` on them).

Execution (the authors' ``ODISAgent.forward`` without a given skill): each agent picks
``z = argmax_z Q(o_k, z)`` with the skill values, not the skill head, and acts with
``pi(o_k, one_hot(z))``.

Each expectation is the mean over tasks of each task's mean
(:func:`hissd.methods.mujoco_common.per_task_mean`). The disabled agent (its ``action_mask``
row is 0): its skill choice changes nothing in the environment, so it is left out of
every skill and action term (the decoder's error, the KL, the skill head's
cross-entropy, the mixer's inputs, the CQL penalty); the encoder still sees its applied
action (0) when labelling the other agents.

Settings from the authors' config (``odis.yaml`` over ``default.yaml``): 3 skills
(``skill_dim``), skills of one step (``c_step: 1``), ``beta: 0.001``, ``coef_dist: 5.0``,
``coef_conservative: 5.0``, ``gamma: 0.99``, double Q, Adam at lr 5e-4 without weight
decay (``optim_type: Adam``, ``lr``, ``critic_lr``), gradients clipped at a global norm of 10
(``grad_norm_clip``), one optimiser per phase (``_reset_optimizer``), QMIX mixing width 32
(``mixing_embed_dim``) with two-layer hypernetworks of width 64 (``hypernet_layers: 2``,
``hypernet_embed: 64``), a target copy every 80 (``target_update_interval``), and
discovery for 30 % of the training (``pretrain_steps: 15000`` before the SMAC ``t_max:
35000``). The authors count both of the last two in task batches (their loop, ``src/
mto.py``, adds 1 per task and steps the optimiser once per round of tasks), so their copy
comes every 80 / (number of tasks) optimiser steps (16 with HalfCheetah's 5 source
tasks); here it is every 80 updates of all tasks at once.

Choices of this port (ODIS itself has no MaMuJoCo version, and its networks are built on
SMAC's entities): per-agent MLPs over the padded features instead of the entity
transformers (every task has the same agents); the encoder reads the agent's features,
its own applied action and the global state (HalfCheetah's 17 numbers) where the authors'
attends over the state's unit tokens, each with its agent's action; a QMIX mixer over the
global state instead of the multi-task attention mixer over state tokens, its hidden
units averaged rather than summed (:class:`MonotonicMixer`); the continuous decoder's
squared error for the discrete action's cross-entropy; each loss the mean over tasks
where the authors sum the tasks' gradients (Adam does not see the factor; the clipping
norm does).

Inputs: the shared pipeline's (:func:`hissd.methods.mujoco_common.input_normaliser`, from
the whole source data, kept in the state, so in the checkpoint and the policy parameters);
by default (``normalise=true``) the features and the
global state are standardised (TD3-BC's state normalisation, Fujimoto & Gu 2021, Eq. 5),
and the rewards scaled by ``1000 / (max return - min return)`` of the datasets' episodes
(IQL's, Kostrikov et al. 2022, Appendix B; ODIS's SMAC rewards come normalised by SMAC,
HalfCheetah's do not).

Measured (docs/mamujoco.md, "ODIS"; seed 0, the ``small`` preset, the HalfCheetah expert
data, each run on one core of a 2-core x86 CPU beside another job; the 5 source tasks'
mean return, 32 episodes each, after every 1,000 of the 14,000 Q-learning updates):
this version 500 on average (sd 487 across the 14), with ``straight_through`` 887 (593),
the earlier port (a next-state model, a skill-use entropy bonus in place of the KL, no
skill head, EMA targets) 1,378 (502). Every version swings from one checkpoint to the
next (the earlier port's "late collapse", 1,572 at 15,000 updates to 528 at 20,000, is
one swing): the decoder is frozen, so the policy changes only in the argmax over the
skill values, and the authors' conservative term, 0 once the data's skill is the
argmax, leaves the best and second skill within 0.07-1.4 % of the value, so 7-61 % of
the agent-steps change skill every 1,000 updates. CQL(H) per agent
(``conservative_form="logsumexp"``) keeps gaps of 4-35 %, swings a third as much and
scores lower (-135 on average; 678, sd 214, with ``straight_through`` too). One seed per
version.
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
from hissd.methods.common import agent_q_values, flat
from hissd.methods.losses import (
    conservative_penalty,
    gumbel_softmax_log_sample,
    skill_label_cross_entropy,
    straight_through_gumbel_softmax,
    td_target,
    uniform_prior_kl,
)
from hissd.methods.mujoco_common import (
    BENCHMARK,
    Actor,
    ContinuousConfig,
    Normaliser,
    check_action_dim,
    input_normaliser,
    per_task_mean,
)
from hissd.nets import MLP


@dataclass(frozen=True)
class OdisContinuousConfig(ContinuousConfig):
    """ODIS hyper-parameters (the authors' ``odis.yaml`` and ``default.yaml``, module
    docstring): skill discovery for ``pretrain_updates``, then conservative Q-learning over
    the discovered skills."""

    skills: int = 3  # skill_dim
    pretrain_updates: int = 300_000  # 30 % of the paper preset's 1e6 updates
    gumbel_temperature: float = 1.0  # F.gumbel_softmax's default tau, soft samples
    # the decoder's skill in discovery: the soft sample (False, the authors') or its
    # one-hot argmax with the soft sample's gradient (True, the earlier port's; measured
    # better on HalfCheetah, module docstring)
    straight_through: bool = False
    prior_kl: float = 0.001  # beta: the KL of the skill sample to the uniform prior
    skill_head: float = 5.0  # coef_dist: the observation skill head's cross-entropy
    gamma: float = 0.99
    conservative: float = 5.0  # coef_conservative
    conservative_form: str = "mixed"  # the authors'; or "logsumexp" (module docstring)
    # hard copy of the online network after every this many Q-learning updates (the
    # authors' 80 is in task batches, module docstring)
    target_update_interval: int = 80
    mixer_dim: int = 32  # QMIX's mixing width (mixing_embed_dim)
    hypernet_dim: int = 64  # the hypernetworks' hidden width (hypernet_embed, 2 layers)
    max_grad_norm: float = 10.0  # grad_norm_clip: global-norm clipping before Adam


def optimiser(config: OdisContinuousConfig) -> optax.GradientTransformation:
    """The authors' optimiser: gradients clipped to a global norm of ``max_grad_norm``, then
    Adam at ``lr`` without weight decay, over one flat vector
    (:func:`hissd.methods.common.flat`)."""
    return flat(optax.chain(optax.clip_by_global_norm(config.max_grad_norm),
                            optax.adam(config.lr)))  # fmt: skip


class SkillEncoder(nn.Module):
    """``q(z | o_k, a_k, s)``: skill logits ``[..., K, skills]``, an MLP trunk (the authors'
    ``state_encoder``) and a linear head (their ``encoder``, shared with the observation
    skill head: :meth:`OdisContinuous.skill_head_logits`)."""

    hidden: Sequence[int]
    skills: int

    @nn.compact
    def __call__(self, features: jax.Array, actions: jax.Array, state: jax.Array) -> jax.Array:
        state = jnp.broadcast_to(state[..., None, :], (*features.shape[:-1], state.shape[-1]))
        trunk = nn.relu(MLP(tuple(self.hidden), name="trunk")(
            jnp.concatenate([features, actions, state], -1)))  # fmt: skip
        return nn.Dense(self.skills, name="head")(trunk)


class SkillDecoder(nn.Module):
    """``pi(o_k, z_k) -> a_k`` in (-1, 1): the skill-conditioned action decoder, ``z_k`` a
    (soft or one-hot) skill vector."""

    hidden: Sequence[int]
    action_dim: int

    @nn.compact
    def __call__(self, features: jax.Array, skill: jax.Array) -> jax.Array:
        return Actor(self.hidden, self.action_dim)(jnp.concatenate([features, skill], -1))


class SkillValue(nn.Module):
    """The observation trunk ``h(o_k)`` (the authors' ``obs_encoder``) and the skill values
    ``Q(o_k, .) = W_Q h(o_k)`` (their ``Qnet``): ``(q [..., K, skills], h [..., K, H])``."""

    hidden: Sequence[int]
    skills: int

    @nn.compact
    def __call__(self, features: jax.Array) -> tuple[jax.Array, jax.Array]:
        h = nn.relu(MLP(tuple(self.hidden), name="trunk")(features))
        return nn.Dense(self.skills, name="q")(h), h


class MonotonicMixer(nn.Module):
    """QMIX's mixer (Rashid et al. 2018) with the authors' two-layer hypernetworks:
    ``Q_tot = mean_d w2(s)_d elu(q W1(s) + b1(s))_d + V(s)`` with ``W1, w2 >= 0`` (absolute
    values of hypernetwork outputs), so ``Q_tot`` never decreases in any agent's value.
    ``q`` ``[..., K]``, ``state`` ``[..., S]``.

    A mean over the ``dim`` mixing units where QMIX sums them: summed, the randomly
    initialised mixer put out 20 to 500 on the standardised HalfCheetah states (median
    23 to 45 over a batch, before any Q update), against rewards of about 1 a step, and
    an EMA target fed that offset back for thousands of updates: the TD loss stayed at
    100-250 over the first 1000 Q updates after discovery (seed 0, the small preset's
    sizes). Averaged, it starts on the rewards' scale and the same updates' TD loss fell
    to 0.2-0.4. Monotonicity and the hypernetworks are QMIX's."""

    dim: int
    hypernet_dim: int

    @nn.compact
    def __call__(self, q: jax.Array, state: jax.Array) -> jax.Array:
        k = q.shape[-1]
        hyper = lambda width, name: MLP((self.hypernet_dim, width), name=name)(state)
        w1 = jnp.abs(hyper(k * self.dim, "w1")).reshape(*state.shape[:-1], k, self.dim)
        b1 = nn.Dense(self.dim, name="b1")(state)
        hidden = nn.elu(jnp.einsum("...k,...kd->...d", q, w1) + b1)
        w2 = jnp.abs(hyper(self.dim, "w2"))
        v = MLP((self.dim, 1), name="v")(state)[..., 0]
        return (hidden * w2).mean(-1) + v


@struct.dataclass
class OdisContinuousState:
    discovery: Any  # {"encoder", "decoder"}
    values: Any  # {"q" (trunk and skill values), "mixer"}
    target: Any  # a copy of values, every target_update_interval Q-learning updates
    discovery_opt: Any
    values_opt: Any  # over values (encoder and decoder are frozen after discovery)
    normaliser: Normaliser  # of the training data, fixed
    step: jax.Array


# every metric of an update, in both phases (0 where a phase has no such term)
METRICS = ("loss", "bc_loss", "prior_kl", "td_loss", "cql", "skill_ce", "q_total",
           "greedy_agreement", "head_agreement", "bc_greedy")  # fmt: skip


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
        self.decoder = SkillDecoder(hidden, c.action_dim)
        self.q = SkillValue(hidden, c.skills)
        self.mixer = MonotonicMixer(c.mixer_dim, c.hypernet_dim)
        self._policy = OdisContinuousPolicy(self)
        if c.conservative_form not in ("mixed", "logsumexp"):
            raise ConfigError(f"field 'conservative_form' is {c.conservative_form!r}, "
                              "expected 'mixed' or 'logsumexp'")  # fmt: skip
        if c.target_update_interval < 1:
            raise ConfigError(f"field 'target_update_interval' is {c.target_update_interval},"
                              " expected at least 1")  # fmt: skip

    def init(
        self, key: jax.Array, batch: TransitionBatch, statistics: DataStatistics | None = None
    ) -> OdisContinuousState:
        """The initial state; the normalisation of ``statistics`` (none without them)."""
        check_action_dim(self.config, batch)
        c = self.config
        normaliser = input_normaliser(c, batch, statistics)
        obs, actions, state = batch.obs[0, :1], batch.actions[0, :1], batch.state[0, :1]
        skill = jnp.zeros((*obs.shape[:-1], c.skills))
        keys = jax.random.split(key, 4)
        discovery = {"encoder": self.encoder.init(keys[0], obs, actions, state),
                     "decoder": self.decoder.init(keys[1], obs, skill)}  # fmt: skip
        values = {"q": self.q.init(keys[2], obs),
                  "mixer": self.mixer.init(keys[3], jnp.zeros(obs.shape[:-1]), state)}  # fmt: skip
        return OdisContinuousState(
            discovery=discovery, values=values, target=values,
            discovery_opt=optimiser(c).init(discovery), values_opt=optimiser(c).init(values),
            normaliser=normaliser, step=jnp.zeros((), jnp.int32),
        )  # fmt: skip

    def labels(self, encoder: Any, batch: TransitionBatch) -> jax.Array:
        """The encoder's skill of every agent-step, ``[N, B, K]`` (phase 2's actions)."""
        obs = batch.obs * batch.feature_mask[:, None]
        return self.encoder.apply(encoder, obs, batch.applied_actions(), batch.state).argmax(-1)

    def skill_head_logits(self, encoder: Any, h: jax.Array) -> jax.Array:
        """The observation-based skill head: the encoder's linear head on the observation
        trunk's features ``h`` (the authors' ``forward_both``), ``[..., K, skills]``."""
        head = {"params": encoder["params"]["head"]}
        return nn.Dense(self.config.skills).apply(head, h)

    def skill_values(self, values: Any, features: jax.Array) -> jax.Array:
        """``Q(o_k, .)`` ``[..., K, skills]``: what each agent's skill is chosen by."""
        return self.q.apply(values["q"], features)[0]

    # -- phase 1 ---------------------------------------------------------------------------
    def discovery_loss(
        self, discovery: Any, batch: TransitionBatch, key: jax.Array
    ) -> tuple[jax.Array, dict]:
        """``L_discovery`` of the module docstring, and its terms."""
        c = self.config
        obs = batch.obs * batch.feature_mask[:, None]
        actions, mask, acting = batch.applied_actions(), batch.action_mask[:, None], batch.acting()
        logits = self.encoder.apply(discovery["encoder"], obs, actions, batch.state)
        noise = jax.random.gumbel(key, logits.shape)
        log_skill = gumbel_softmax_log_sample(logits, noise, c.gumbel_temperature)
        skill = (straight_through_gumbel_softmax(logits, noise, c.gumbel_temperature)
                 if c.straight_through else jnp.exp(log_skill))  # fmt: skip
        decoded = self.decoder.apply(discovery["decoder"], obs, skill)
        reconstruction = per_task_mean((decoded - actions) ** 2, mask)
        kl = per_task_mean(uniform_prior_kl(log_skill), acting)
        return reconstruction + c.prior_kl * kl, dict(bc_loss=reconstruction, prior_kl=kl)

    def _discover(self, state: OdisContinuousState, batch: TransitionBatch, key: jax.Array):
        (loss, metrics), grads = jax.value_and_grad(self.discovery_loss, has_aux=True)(
            state.discovery, batch, key
        )
        updates, opt = optimiser(self.config).update(grads, state.discovery_opt,
                                                     state.discovery)  # fmt: skip
        discovery = optax.apply_updates(state.discovery, updates)
        return state.replace(discovery=discovery, discovery_opt=opt), _all_metrics(
            loss=loss, **metrics
        )

    # -- phase 2 ---------------------------------------------------------------------------
    def value_loss(
        self, values: Any, target_values: Any, discovery: Any, batch: TransitionBatch
    ) -> tuple[jax.Array, dict]:
        """``L_Q`` of the module docstring (double-Q TD of the mixed skill values, the CQL
        penalty over skills and the skill head's cross-entropy to the encoder's labels),
        and its terms. ``discovery`` (encoder and decoder) is held fixed."""
        c = self.config
        discovery = jax.lax.stop_gradient(discovery)
        acting = batch.acting()
        obs = batch.obs * batch.feature_mask[:, None]
        next_obs = batch.next_obs * batch.feature_mask[:, None]
        every = jnp.ones(batch.reward.shape)
        label = self.labels(discovery["encoder"], batch)
        # double Q: the online network picks the next skills, the target values them
        best_next = jax.lax.stop_gradient(self.skill_values(values, next_obs)).argmax(-1)
        q_next = agent_q_values(self.skill_values(target_values, next_obs), best_next) * acting
        total_next = self.mixer.apply(target_values["mixer"], q_next, batch.next_state)
        not_done = 1.0 - batch.terminated.astype(jnp.float32)
        target = jax.lax.stop_gradient(td_target(batch.reward, not_done, total_next, c.gamma))
        q, h = self.q.apply(values["q"], obs)
        total = self.mixer.apply(values["mixer"], agent_q_values(q, label) * acting, batch.state)
        td = per_task_mean((total - target) ** 2, every)
        greedy_skill = jax.lax.stop_gradient(q).argmax(-1)
        if c.conservative_form == "mixed":
            greedy = agent_q_values(q, greedy_skill) * acting
            cql = per_task_mean(self.mixer.apply(values["mixer"], greedy, batch.state) - total,
                                every)  # fmt: skip
        else:
            every_skill = jnp.ones(q.shape, jnp.bool_)
            cql = per_task_mean(conservative_penalty(q, every_skill, label), acting)
        head = self.skill_head_logits(discovery["encoder"], h)
        ce = per_task_mean(skill_label_cross_entropy(head, label), acting)
        loss = td + c.conservative * cql + c.skill_head * ce
        # diagnostics, without gradient: how often the greedy skill (what the policy plays)
        # and the skill head pick the data's skill
        agree = lambda z: per_task_mean((z == label).astype(jnp.float32), acting)
        return loss, dict(td_loss=td, cql=cql, skill_ce=ce,
                          q_total=per_task_mean(total, every),
                          greedy_agreement=agree(greedy_skill),
                          head_agreement=agree(jax.lax.stop_gradient(head).argmax(-1)))  # fmt: skip

    def _learn_values(self, state: OdisContinuousState, batch: TransitionBatch, key: jax.Array):
        c = self.config
        (loss, metrics), grads = jax.value_and_grad(self.value_loss, has_aux=True)(
            state.values, state.target, state.discovery, batch
        )
        updates, opt = optimiser(c).update(grads, state.values_opt, state.values)
        values = optax.apply_updates(state.values, updates)
        # the authors' hard target copy, after every target_update_interval Q updates
        copy = (state.step - c.pretrain_updates + 1) % c.target_update_interval == 0
        target = jax.tree.map(lambda o, t: jnp.where(copy, o, t), values, state.target)
        # the frozen decoder's reconstruction of the data's actions with the data's skills
        # and with the greedy ones (what the policy plays), logged
        obs = batch.obs * batch.feature_mask[:, None]
        error = lambda z: per_task_mean(
            (self.decoder.apply(state.discovery["decoder"], obs, jax.nn.one_hot(z, c.skills))
             - batch.applied_actions()) ** 2, batch.action_mask[:, None])  # fmt: skip
        greedy = self.skill_values(state.values, obs).argmax(-1)
        new_state = state.replace(values=values, values_opt=opt, target=target)
        return new_state, _all_metrics(
            loss=loss, bc_loss=error(self.labels(state.discovery["encoder"], batch)),
            bc_greedy=error(greedy), **metrics,
        )  # fmt: skip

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


def _all_metrics(**terms: jax.Array) -> dict[str, jax.Array]:
    """``terms`` with every other name of :data:`METRICS` at 0 (both branches of the update's
    ``lax.cond`` return the same tree)."""
    return {name: terms.get(name, jnp.zeros(())) for name in METRICS}


@dataclass(frozen=True)
class OdisContinuousPolicy:
    """A :class:`~hissd.mamujoco.policy.ContinuousPolicy`: each agent picks the skill with
    the highest Q (the skill values, as the authors' agent) and acts with the
    skill-conditioned decoder (greedy; the key is unused)."""

    method: OdisContinuous

    @property
    def action_dim(self) -> int:
        return self.method.config.action_dim

    def act(self, params: Any, obs: jax.Array, mask: jax.Array, key: jax.Array) -> jax.Array:
        m = self.method
        features = params["normaliser"].features(obs, mask)
        skill = m.skill_values(params, features).argmax(-1)
        return m.decoder.apply(params["decoder"], features, jax.nn.one_hot(skill, m.config.skills))
