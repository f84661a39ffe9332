"""ODIS: offline multi-task coordination skill discovery (Zhang et al., ICLR 2023),
docs/design.md section 6, on the shared entity transformer.

Two phases in one method (the phase is chosen by the update counter, inside jit):

1. Skill discovery (``pretrain_updates`` steps). A skill encoder reads each agent's
   observation, its action and the world state and picks one of ``skills`` discrete
   skills with a straight-through Gumbel-softmax. Two decoders make the skills
   meaningful: the skill-conditioned action decoder ``pi(a | o, h, z)`` (used at
   execution) reconstructs the agent's action, and a state model reconstructs the next
   world state from the current one and every agent's skill, so that skills carry the
   team's coordination. A small bonus on the entropy of the batch's average skill use
   keeps every skill in use.
2. Skill-level conservative Q-learning. The frozen encoder labels each agent-step with
   its skill; a recurrent skill-value network ``Q(o, h, z)`` mixed by the monotonic
   multi-task attention mixer is trained with double-Q TD targets and a CQL(H) penalty
   over skills. The action decoder is frozen too (no gradient reaches it; its
   reconstruction of the data's actions is still logged), as in the authors' learner.

Execution: each agent picks ``z = argmax_z Q(o, h, z)`` and acts with ``pi(a | o, h, z)``.

Defaults are the authors' reference settings (the ODIS repository, LAMDA-RL/ODIS,
``src/config/algs/odis.yaml``, SMAC runs): 3 skills (``skill_dim: 3``), CQL coefficient
5.0 (``coef_conservative: 5.0``), and a skill-discovery phase of 30% of all updates:
``pretrain_steps: 15000`` before ``t_max: 35000`` (``src/config/envs/sc2_offline.yaml``),
both counted in task batches and run one after the other (``src/mto.py``), so
15000 / 50000 of the training; here 9000 of the paper's 30000 updates (the presets scale
``pretrain_updates`` alike).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from hissd.data.sampler import TaskBatches
from hissd.envs.maps import NUM_NON_ATTACK_ACTIONS
from hissd.envs.tokens import ObservationTokens, StateTokens
from hissd.methods.base import MethodConfig
from hissd.methods.common import (
    Transitions,
    action_log_likelihood,
    agent_q_values,
    clipped_adamw,
    momentum_update,
    per_step_gumbel,
    recurrent_unroll,
    task_mean,
    transitions,
)
from hissd.methods.losses import (
    conservative_penalty,
    odis_discovery_loss,
    skill_usage_entropy,
    straight_through_gumbel_softmax,
    td_target,
    unit_state_error,
)
from hissd.nets import (
    MLP,
    AttentionMixer,
    EntityActionHead,
    EntityEmbedding,
    EntityTransformer,
    ObservationEncoder,
    RecurrentEntityEncoder,
)
from hissd.policy import select_actions


@dataclass(frozen=True)
class OdisConfig(MethodConfig):
    """ODIS hyper-parameters: skill discovery for ``pretrain_updates``, then conservative
    Q-learning over the discovered skills (Zhang et al., ICLR 2023)."""

    skills: int = 3
    pretrain_updates: int = 9_000  # 30% of the updates, as in the authors' config
    gumbel_temperature: float = 1.0
    skill_entropy_bonus: float = 0.01
    gamma: float = 0.99
    conservative: float = 5.0
    target_rate: float = 0.005
    reward_scale: float = 10.0
    # the authors freeze the action decoder after discovery; False trains it on in the
    # Q-learning phase with its reconstruction loss (this project's setting before it
    # adopted theirs, kept for the sensitivity runs of scripts/run_small_baseline_settings.sh)
    freeze_decoder: bool = True


def action_features(tokens: ObservationTokens, actions: jax.Array) -> jax.Array:
    """Population-invariant action description ``[..., K, 6 + enemy features]``: the
    non-attack action one-hot (index 5 = "attack") and the attacked enemy's token."""
    kind = jax.nn.one_hot(jnp.minimum(actions, NUM_NON_ATTACK_ACTIONS), NUM_NON_ATTACK_ACTIONS + 1)
    target = jnp.clip(actions - NUM_NON_ATTACK_ACTIONS, 0, tokens.enemies.shape[-2] - 1)
    enemy = jnp.take_along_axis(tokens.enemies, target[..., None, None], axis=-2)[..., 0, :]
    enemy = enemy * (actions >= NUM_NON_ATTACK_ACTIONS)[..., None]
    return jnp.concatenate([kind, enemy], -1)


class SkillEncoder(nn.Module):
    """``q(z | o^k, a^k, s)``: skill logits ``[..., K, skills]``."""

    config: OdisConfig

    @nn.compact
    def __call__(self, tokens: ObservationTokens, actions: jax.Array, states: StateTokens):
        c = self.config
        k = tokens.own.shape[-2]
        action = EntityEmbedding(c.dim, name="action")(action_features(tokens, actions))
        units = jnp.concatenate([
            EntityEmbedding(c.dim, name="state_ally")(states.allies),
            EntityEmbedding(c.dim, name="state_enemy")(states.enemies),
        ], -2)  # fmt: skip
        units = jnp.broadcast_to(units[..., None, :, :], (*units.shape[:-2], k, *units.shape[-2:]))
        unit_mask = jnp.concatenate([states.ally_alive, states.enemy_alive], -1)
        unit_mask = jnp.broadcast_to(unit_mask[..., None, :], units.shape[:-1])
        ones = jnp.ones((*tokens.own.shape[:-1], 1), jnp.bool_)
        out = ObservationEncoder(c.dim, c.heads, c.layers, c.mlp_dim)(
            tokens, (action[..., None, :], units), (ones, unit_mask)
        )
        return MLP((c.mlp_dim, c.skills), name="logits")(out[..., 0, :])


class StateModel(nn.Module):
    """``f(s_t, z^{1:K}) -> s_{t+1}``: each unit's next features from the current world
    state, ally unit k carrying agent k's skill."""

    config: OdisConfig

    @nn.compact
    def __call__(self, states: StateTokens, skills: jax.Array, agent_mask: jax.Array):
        c = self.config
        allies = EntityEmbedding(c.dim, name="ally")(states.allies)
        allies = allies + nn.Dense(c.dim, name="skill")(skills) * agent_mask[..., None]
        enemies = EntityEmbedding(c.dim, name="enemy")(states.enemies)
        x = jnp.concatenate([allies, enemies], -2)
        mask = jnp.concatenate([states.ally_alive | agent_mask, states.enemy_alive], -1)
        out = EntityTransformer(c.dim, c.heads, 1, c.mlp_dim)(x, mask)
        # one number per feature of the data's state tokens (SMAX's or a SMAC map's)
        return MLP((c.mlp_dim, states.allies.shape[-1]), name="next")(out)


class SkillDecoder(nn.Module):
    """``pi(a | o, h, z) -> (logits [..., K, 5 + E], new history)``."""

    config: OdisConfig

    @nn.compact
    def __call__(self, tokens: ObservationTokens, history: jax.Array, skill: jax.Array):
        c = self.config
        skill_token = nn.Dense(c.dim, name="skill")(skill)[..., None, :]
        ones = jnp.ones((*history.shape[:-1], 1), jnp.bool_)
        out, history = RecurrentEntityEncoder(c.dim, c.heads, c.layers, c.mlp_dim)(
            tokens, history, (skill_token,), (ones,)
        )
        logits = EntityActionHead(c.mlp_dim, name="actions")(
            out, tokens.allies.shape[-2], tokens.enemies.shape[-2]
        )
        return logits, history


class SkillValue(nn.Module):
    """``Q(o, h, .) -> ([..., K, skills], new history)``."""

    config: OdisConfig

    @nn.compact
    def __call__(self, tokens: ObservationTokens, history: jax.Array):
        c = self.config
        out, history = RecurrentEntityEncoder(c.dim, c.heads, c.layers, c.mlp_dim)(tokens, history)
        return MLP((c.mlp_dim, c.skills), name="q")(out[..., 0, :]), history


@struct.dataclass
class OdisState:
    discovery: Any  # {"encoder", "decoder", "state_model"}
    values: Any  # {"q", "mixer"}
    target: Any  # EMA of values
    discovery_opt: Any
    values_opt: Any  # over values (and the decoder where freeze_decoder is off)
    step: jax.Array


class Odis:
    """ODIS behind the Method interface."""

    name = "odis"
    # trailing padded steps change nothing: masked sums, and the skill-discovery Gumbel
    # noise of a step depends on the step alone (per_step_gumbel), so the trainer may cut
    # each batch to its length bucket (tests/data/test_sampler.py)
    benchmark = "smax"
    horizon_invariant = True
    uses_data_statistics = False

    def __init__(self, config: OdisConfig | None = None):
        self.config = config or OdisConfig()
        c = self.config
        self.encoder = SkillEncoder(c)
        self.state_model = StateModel(c)
        self.decoder = SkillDecoder(c)
        self.q = SkillValue(c)
        self.mixer = AttentionMixer(c.dim, c.heads, c.mlp_dim)
        self._policy = OdisPolicy(self)

    def _optimizer(self) -> optax.GradientTransformation:
        return clipped_adamw(self.config)

    def init(self, key: jax.Array, batches: TaskBatches) -> OdisState:
        c = self.config
        b = batches[0]
        tokens, states, mask, actions = jax.tree.map(
            lambda x: x[0, 0, 0], (b.tokens, b.states, b.agent_mask, b.actions)
        )
        keys = jax.random.split(key, 5)
        history = jnp.zeros((*tokens.own.shape[:-1], c.dim))
        skill = jnp.zeros((*tokens.own.shape[:-1], c.skills))
        discovery = {
            "encoder": self.encoder.init(keys[0], tokens, actions, states),
            "decoder": self.decoder.init(keys[1], tokens, history, skill),
            "state_model": self.state_model.init(keys[2], states, skill, mask),
        }
        values = {
            "q": self.q.init(keys[3], tokens, history),
            "mixer": self.mixer.init(keys[4], jnp.zeros(mask.shape), states.allies, states.enemies,
                                     states.ally_alive, states.enemy_alive, mask),
        }  # fmt: skip
        opt = self._optimizer()
        return OdisState(
            discovery=discovery, values=values, target=values,
            discovery_opt=opt.init(discovery),
            values_opt=opt.init(self._phase_two_params(values, discovery)),
            step=jnp.zeros((), jnp.int32),
        )  # fmt: skip

    # -- pieces ----------------------------------------------------------------------------
    def _phase_two_params(self, values, discovery):
        """What the Q-learning phase trains: the values, with the decoder unless frozen."""
        return values if self.config.freeze_decoder else (values, discovery["decoder"])

    def _split_phase_two(self, params, discovery):
        """``(values, decoder)`` of :meth:`_phase_two_params`'s tree."""
        return (params, discovery["decoder"]) if self.config.freeze_decoder else params

    def _decode(self, params, t: Transitions, skills):
        c = self.config
        return recurrent_unroll(self.decoder, params, t.now.tokens, c.dim, c.remat, skills)

    def _q(self, params, t: Transitions):
        c = self.config
        return recurrent_unroll(self.q, params, t.episodes.tokens, c.dim, c.remat)

    def _mix(self, params, chosen, states, mask):
        return self.mixer.apply(params, chosen, states.allies, states.enemies,
                                states.ally_alive, states.enemy_alive, mask)  # fmt: skip

    # -- phase 1 ---------------------------------------------------------------------------
    def _discovery_loss(self, discovery, tasks, key):
        c = self.config
        chosen, correct, state_err, usage = [], [], [], []
        for t, task_key in zip(tasks, jax.random.split(key, len(tasks)), strict=True):
            logits = self.encoder.apply(discovery["encoder"], t.now.tokens, t.now.actions,
                                        t.now.states)  # fmt: skip
            skill = straight_through_gumbel_softmax(
                logits, per_step_gumbel(task_key, logits.shape), c.gumbel_temperature)  # fmt: skip
            action_logits = self._decode(discovery["decoder"], t, skill)
            log_prob, hit = action_log_likelihood(action_logits, t.now.avail_actions,
                                                  t.now.actions)  # fmt: skip
            chosen.append(log_prob)
            correct.append(hit)
            nxt = self.state_model.apply(discovery["state_model"], t.now.states, skill, t.agent_now)
            target = jnp.concatenate([t.nxt.states.allies, t.nxt.states.enemies], -2)
            exists = jnp.concatenate([t.now.states.ally_alive, t.now.states.enemy_alive], -1)
            state_err.append(unit_state_error(nxt, target, exists))
            usage.append(jax.nn.softmax(logits))
        agent_masks = [t.agent_now for t in tasks]
        step_masks = [t.step_mask for t in tasks]
        reconstruction = -task_mean(chosen, agent_masks)
        prediction = task_mean(state_err, step_masks)
        # each task's average skill use, averaged over the tasks
        use = jnp.stack([task_mean([u[..., z] for u in usage], agent_masks)
                         for z in range(c.skills)])  # fmt: skip
        skill_entropy = skill_usage_entropy(use)
        loss = odis_discovery_loss(reconstruction, prediction, skill_entropy,
                                   c.skill_entropy_bonus)  # fmt: skip
        return loss, dict(bc_loss=reconstruction, state_error=prediction,
                          skill_entropy=skill_entropy,
                          action_accuracy=task_mean(correct, agent_masks))  # fmt: skip

    def _discover(self, state: OdisState, tasks, key):
        (loss, metrics), grads = jax.value_and_grad(self._discovery_loss, has_aux=True)(
            state.discovery, tasks, key
        )
        updates, opt = self._optimizer().update(grads, state.discovery_opt, state.discovery)
        discovery = optax.apply_updates(state.discovery, updates)
        metrics = dict(loss=loss, td_loss=jnp.zeros(()), cql=jnp.zeros(()), **metrics)
        return state.replace(discovery=discovery, discovery_opt=opt), metrics

    # -- phase 2 ---------------------------------------------------------------------------
    def _learn_values(self, state: OdisState, tasks, key):
        c = self.config
        encoder = state.discovery["encoder"]
        labels, targets = [], []
        for t in tasks:
            label = self.encoder.apply(encoder, t.episodes.tokens, t.episodes.actions,
                                       t.episodes.states).argmax(-1)  # fmt: skip
            labels.append(label)
            q_online_next = jax.lax.stop_gradient(self._q(state.values["q"], t))[:, 1:]
            q_target_next = self._q(state.target["q"], t)[:, 1:]
            best = agent_q_values(q_target_next, q_online_next.argmax(-1))
            total_next = self._mix(state.target["mixer"], best, t.nxt.states, t.agent_next)
            targets.append(jax.lax.stop_gradient(td_target(t.reward, t.not_done, total_next,
                                                           c.gamma)))  # fmt: skip
        agent_masks = [t.agent_now for t in tasks]
        step_masks = [t.step_mask for t in tasks]

        def loss(params):
            # frozen (the default): no gradient reaches the decoder in this phase
            values, decoder = self._split_phase_two(params, state.discovery)
            td, penalty, chosen, correct = [], [], [], []
            for t, label, y in zip(tasks, labels, targets, strict=True):
                label_now = label[:, :-1]
                q = self._q(values["q"], t)[:, :-1]
                total = self._mix(values["mixer"], agent_q_values(q, label_now), t.now.states,
                                  t.agent_now)  # fmt: skip
                td.append((total - y) ** 2)
                every_skill = jnp.ones(q.shape, jnp.bool_)
                penalty.append(conservative_penalty(q, every_skill, label_now))
                logits = self._decode(decoder, t, jax.nn.one_hot(label_now, c.skills))
                log_prob, hit = action_log_likelihood(logits, t.now.avail_actions, t.now.actions)
                chosen.append(log_prob)
                correct.append(hit)
            td_loss = task_mean(td, step_masks)
            cql = task_mean(penalty, agent_masks)
            bc = -task_mean(chosen, agent_masks)
            # a frozen decoder's reconstruction is only logged (no parameter to reach)
            total = td_loss + c.conservative * cql + (0.0 if c.freeze_decoder else bc)
            return total, dict(td_loss=td_loss, cql=cql, bc_loss=bc,
                               action_accuracy=task_mean(correct, agent_masks))  # fmt: skip

        params = self._phase_two_params(state.values, state.discovery)
        (total, metrics), grads = jax.value_and_grad(loss, has_aux=True)(params)
        updates, opt = self._optimizer().update(grads, state.values_opt, params)
        params = optax.apply_updates(params, updates)
        values, decoder = self._split_phase_two(params, state.discovery)
        discovery = {**state.discovery, "decoder": decoder}
        new_state = state.replace(
            values=values, values_opt=opt, discovery=discovery,
            target=momentum_update(values, state.target, c.target_rate),
        )  # fmt: skip
        metrics = dict(loss=total, state_error=jnp.zeros(()), skill_entropy=jnp.zeros(()),
                       **metrics)  # fmt: skip
        return new_state, metrics

    def update(self, state: OdisState, batches: TaskBatches, key: jax.Array):
        """Skill discovery for the first ``pretrain_updates`` steps, then skill-level
        conservative Q-learning (both branches are compiled; one runs)."""
        tasks = [transitions(b, self.config.reward_scale) for b in batches]
        new_state, metrics = jax.lax.cond(
            state.step < self.config.pretrain_updates,
            lambda s: self._discover(s, tasks, key),
            lambda s: self._learn_values(s, tasks, key),
            state,
        )
        return new_state.replace(step=state.step + 1), metrics

    @property
    def policy(self) -> OdisPolicy:
        return self._policy

    def policy_params(self, state: OdisState):
        return {"q": state.values["q"], "decoder": state.discovery["decoder"]}


class OdisPolicy:
    """Pick the skill with the highest Q, then act with the skill-conditioned decoder."""

    def __init__(self, method: Odis):
        self.method = method

    def initial_carry(self, layout):
        history = jnp.zeros((layout.max_agents, self.method.config.dim))
        return history, history

    def act(self, params, carry, tokens, avail_actions, key, greedy):
        m = self.method
        q_history, decoder_history = carry
        skill_key, action_key = jax.random.split(key)
        q, q_history = m.q.apply(params["q"], tokens, q_history)
        skill = select_actions(q, jnp.ones(q.shape, jnp.bool_), skill_key, greedy)
        logits, decoder_history = m.decoder.apply(
            params["decoder"], tokens, decoder_history, jax.nn.one_hot(skill, m.config.skills)
        )
        actions = select_actions(logits, avail_actions, action_key, greedy)
        return actions, (q_history, decoder_history)
