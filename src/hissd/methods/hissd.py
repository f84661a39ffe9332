"""HiSSD: hierarchical and separate skill discovery (Liu et al., ICLR 2025), SPEC sections 4-5.

Reads top to bottom: config, networks, the three losses (small pure functions, each
citing its equation), the update step, the policy.

High-level planner: a recurrent *common skill encoder* ``pi_h`` turns each agent's tokens
and history into common skill tokens ``c_t^k`` (we keep the whole set of output tokens:
own, allies, enemies); a *forward predictor* ``f_phi`` merges the agents' skills (stage 1:
each enemy's tokens across agents; stage 2: the agents' own skills with the merged enemy
tokens) and predicts the next state tokens and each agent's next local information
``l_{t+1}^k``, an embedding of ``o_{t+1}`` by the value net's encoder ``e``. The value
net ``V_tot`` mixes per-agent values with an attention mixer with non-negative weights.

Low-level controller: a *task-specific skill encoder* ``g_omega`` (no recurrence) with a
projection head and a momentum copy, trained with InfoNCE against observations of the
other source tasks; an *action decoder* ``pi_l`` over [own, allies, enemies, common
skill tokens, history] whose own output token gives the non-attack logits and each enemy
output token the logit of attacking it.

The update optimises the three losses in the paper's order: IQL value (Eq. 3), the
advantage-weighted prediction loss of the planner (Eq. 6), then behaviour cloning plus
InfoNCE (Eq. 9); the behaviour-cloning gradient also reaches the planner (end to end).
Where the authors' code differs from the paper (SPEC section 8) the paper is followed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from hissd.data.sampler import Batch
from hissd.envs.maps import NUM_NON_ATTACK_ACTIONS, STATE_UNIT_FEATURES
from hissd.envs.tokens import ObservationTokens, StateTokens
from hissd.nets import MLP, AttentionMixer, EntityEmbedding, EntityTransformer
from hissd.policy import masked_logits, select_actions


# ---------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class HissdConfig:
    """HiSSD hyper-parameters; defaults are the paper's SMAC values (SPEC section 5).

    SMAX rewards are about a tenth of SMAC's, so rewards are multiplied by
    ``reward_scale`` (10) before the losses: ``alpha = 10`` and ``w_max`` then keep the
    meaning they have at SMAC's reward scale.
    """

    dim: int = 64  # token width, skill dim per token
    heads: int = 1
    layers: int = 1
    mlp_dim: int = 128
    gamma: float = 0.99
    expectile: float = 0.9  # eps of Eq. 3
    alpha: float = 10.0  # temperature of the planner weight, Eq. 6
    w_max: float = 100.0
    beta: float = 0.05  # weight of InfoNCE in Eq. 9
    temperature: float = 0.1  # sigma of the cosine similarities in Eq. 8
    contrastive_samples: int = 64  # queries per task per step
    target_rate: float = 0.005  # EMA of the value net
    momentum_rate: float = 0.01  # eta: omega_bar <- eta omega + (1 - eta) omega_bar
    reward_scale: float = 10.0
    lr: float = 1e-4
    weight_decay: float = 1e-4
    max_grad_norm: float = 10.0


# -------------------------------------------------------------------------------- networks
class ObservationEncoder(nn.Module):
    """Per-kind embeddings of [own, allies, enemies, *extra] tokens, then a masked transformer.

    Returns ``[..., K, 1 + A + E + extra, dim]`` output tokens.
    """

    dim: int
    heads: int
    layers: int
    mlp_dim: int

    @nn.compact
    def __call__(
        self,
        tokens: ObservationTokens,
        extra: tuple[jax.Array, ...] = (),
        extra_mask: tuple[jax.Array, ...] = (),
    ) -> jax.Array:
        own = EntityEmbedding(self.dim, name="own")(tokens.own)[..., None, :]
        allies = EntityEmbedding(self.dim, name="ally")(tokens.allies)
        enemies = EntityEmbedding(self.dim, name="enemy")(tokens.enemies)
        x = jnp.concatenate([own, allies, enemies, *extra], axis=-2)
        # the own token is always a key, so no agent's attention row is empty
        own_mask = jnp.ones((*tokens.own.shape[:-1], 1), jnp.bool_)
        mask = jnp.concatenate([own_mask, tokens.ally_mask, tokens.enemy_mask, *extra_mask], -1)
        return EntityTransformer(self.dim, self.heads, self.layers, self.mlp_dim)(x, mask)


def _encoder(config: HissdConfig) -> ObservationEncoder:
    return ObservationEncoder(config.dim, config.heads, config.layers, config.mlp_dim)


class CommonSkillEncoder(nn.Module):
    """``pi_h(o_t^k, h_{t-1}^k) -> (c_t^k, h_t^k)``: common skill tokens and new history."""

    config: HissdConfig

    @nn.compact
    def __call__(self, tokens: ObservationTokens, history: jax.Array):
        ones = jnp.ones((*history.shape[:-1], 1), jnp.bool_)
        out = _encoder(self.config)(tokens, (history[..., None, :],), (ones,))
        return out[..., :-1, :], out[..., -1, :]


class ForwardPredictor(nn.Module):
    """``f_phi(c_t^{1:K}) -> (s'_{t+1} ally units, s'_{t+1} enemy units, l_{t+1}^{1:K})``."""

    config: HissdConfig

    @nn.compact
    def __call__(self, skill: jax.Array, tokens: ObservationTokens):
        c = self.config
        allies = tokens.allies.shape[-2]
        own_skill = skill[..., 0, :]  # [..., K, D]
        enemy_skill = jnp.swapaxes(skill[..., 1 + allies :, :], -3, -2)  # [..., E, K, D]
        seen = jnp.swapaxes(tokens.enemy_mask, -2, -1) & tokens.agent_alive[..., None, :]
        # stage 1: what the agents know of each enemy, merged across agents
        merged = EntityTransformer(c.dim, c.heads, 1, c.mlp_dim, name="merge_enemies")(
            enemy_skill, seen | ~seen.any(-1, keepdims=True)
        )
        weight = seen[..., None].astype(merged.dtype)
        merged = (merged * weight).sum(-2) / jnp.maximum(weight.sum(-2), 1.0)  # [..., E, D]
        # stage 2: allies with the merged enemy tokens
        k = own_skill.shape[-2]
        enemy_exists = jnp.broadcast_to(tokens.enemy_exists, merged.shape[:-1])
        x = jnp.concatenate([own_skill, merged], axis=-2)
        mask = jnp.concatenate([tokens.agent_mask, enemy_exists], axis=-1)
        out = EntityTransformer(c.dim, c.heads, 1, c.mlp_dim, name="allies_enemies")(x, mask)
        next_allies = MLP((c.mlp_dim, STATE_UNIT_FEATURES), name="ally_state")(out[..., :k, :])
        next_enemies = MLP((c.mlp_dim, STATE_UNIT_FEATURES), name="enemy_state")(out[..., k:, :])
        next_local = MLP((c.mlp_dim, c.dim), name="local_information")(out[..., :k, :])
        return next_allies, next_enemies, next_local


class ValueNet(nn.Module):
    """``e(o)``, per-agent values ``v(e)`` and ``V_tot = mixer(v^{1:K}, s)``."""

    config: HissdConfig

    def setup(self):
        c = self.config
        self.encoder = _encoder(c)
        self.head = MLP((c.mlp_dim, 1))
        self.mixer = AttentionMixer(c.dim, c.heads, c.mlp_dim)

    def embed(self, tokens: ObservationTokens) -> jax.Array:
        return self.encoder(tokens)[..., 0, :]  # the own token's output, [..., K, D]

    def total(self, embedding: jax.Array, states: StateTokens, agent_mask: jax.Array):
        values = self.head(embedding)[..., 0]
        return self.mixer(
            values, states.allies, states.enemies, states.ally_alive, states.enemy_alive,
            agent_mask,
        )  # fmt: skip

    def __call__(self, tokens, states, agent_mask):
        return self.total(self.embed(tokens), states, agent_mask)


class TaskSkillEncoder(nn.Module):
    """``g_omega(o_t^k) -> z_t^k`` (no recurrence) and its contrastive projection head."""

    config: HissdConfig

    def setup(self):
        self.encoder = _encoder(self.config)
        self.projection = MLP((self.config.dim, self.config.dim))

    def __call__(self, tokens: ObservationTokens) -> jax.Array:
        return self.encoder(tokens)[..., 0, :]

    def project(self, z: jax.Array) -> jax.Array:
        return self.projection(z)

    def encode_and_project(self, tokens: ObservationTokens) -> jax.Array:
        return self.project(self(tokens))


class ActionDecoder(nn.Module):
    """``pi_l(a | o, c, z)``: logits ``[..., K, 5 + E]`` over tokens [own, allies, enemies,
    common skill tokens, history], each output token concatenated with ``z``."""

    config: HissdConfig

    @nn.compact
    def __call__(self, tokens, skill, history, task_skill):
        c = self.config
        skill_tokens = nn.Dense(c.dim, name="common_skill")(skill)
        ones = jnp.ones((*history.shape[:-1], 1), jnp.bool_)
        skill_mask = jnp.concatenate([ones, tokens.ally_mask, tokens.enemy_mask], -1)
        out = _encoder(c)(tokens, (skill_tokens, history[..., None, :]), (skill_mask, ones))
        allies, enemies = tokens.allies.shape[-2], tokens.enemies.shape[-2]
        own = out[..., 0, :]
        enemy_out = out[..., 1 + allies : 1 + allies + enemies, :]
        z = task_skill
        move = MLP((c.mlp_dim, NUM_NON_ATTACK_ACTIONS), name="move")(jnp.concatenate([own, z], -1))
        z_e = jnp.broadcast_to(z[..., None, :], enemy_out.shape[:-1] + z.shape[-1:])
        attack = MLP((c.mlp_dim, 1), name="attack")(jnp.concatenate([enemy_out, z_e], -1))
        return jnp.concatenate([move, attack[..., 0]], axis=-1)


# ---------------------------------------------------------------------------------- losses
def masked_average(x: jax.Array, mask: jax.Array) -> jax.Array:
    mask = mask.astype(x.dtype)
    return (x * mask).sum() / jnp.maximum(mask.sum(), 1.0)


def expectile_loss(u: jax.Array, mask: jax.Array, expectile: float) -> jax.Array:
    """IQL value loss, HiSSD Eq. 3 (Kostrikov et al., 2022, Eq. 5):
    ``mean(|eps - 1(u < 0)| * u^2)`` over the masked samples, ``u = target - V``.

    With ``eps = 0.9``, samples whose target lies above V weigh 0.9 and those below 0.1,
    so V approaches an upper expectile of the in-data returns (per sample, not averaged
    to one scalar per batch as in the authors' code).
    """
    weight = jnp.abs(expectile - (u < 0).astype(u.dtype))
    return masked_average(weight * u**2, mask)


def planner_weight(advantage: jax.Array, alpha: float, w_max: float) -> jax.Array:
    """HiSSD Eq. 6 weight ``min(exp(A / alpha), w_max)``, per sample, without gradient."""
    return jax.lax.stop_gradient(jnp.minimum(jnp.exp(advantage / alpha), w_max))


def weighted_prediction_loss(
    weight: jax.Array, prediction_error: jax.Array, mask: jax.Array
) -> jax.Array:
    """HiSSD Eq. 6: ``mean(w * (||s' - s||^2 + ||l - sg(e_bar(o'))||^2))`` over the masked
    transitions; ``prediction_error`` already holds the bracket per transition."""
    return masked_average(weight * prediction_error, mask)


def cosine_similarity(a: jax.Array, b: jax.Array) -> jax.Array:
    a = a / jnp.maximum(jnp.linalg.norm(a, axis=-1, keepdims=True), 1e-8)
    b = b / jnp.maximum(jnp.linalg.norm(b, axis=-1, keepdims=True), 1e-8)
    return (a * b).sum(-1)


def info_nce(
    query: jax.Array,  # [Q, D]
    positive: jax.Array,  # [Q, D]
    negatives: jax.Array,  # [M, D]
    temperature: float,
) -> jax.Array:
    """InfoNCE, HiSSD Eq. 8 (van den Oord et al., 2018):
    ``-mean log exp(sim(q, k+) / s) / (exp(sim(q, k+) / s) + sum_k- exp(sim(q, k-) / s))``
    with cosine similarities; every query shares the same negatives."""
    positive_logit = cosine_similarity(query, positive) / temperature  # [Q]
    negative_logits = cosine_similarity(query[:, None, :], negatives[None, :, :]) / temperature
    logits = jnp.concatenate([positive_logit[:, None], negative_logits], axis=1)
    return -(positive_logit - jax.nn.logsumexp(logits, axis=1)).mean()


def momentum_update(online: Any, target: Any, rate: float) -> Any:
    """``target <- rate * online + (1 - rate) * target`` (EMA target / momentum encoder)."""
    return jax.tree.map(lambda o, t: rate * o + (1.0 - rate) * t, online, target)


def behaviour_cloning_loss(
    logits: jax.Array, avail: jax.Array, actions: jax.Array, mask: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """``-mean log pi(a_t | ...)`` over the masked agent-steps, and the action accuracy."""
    log_probs = jax.nn.log_softmax(masked_logits(logits, avail))
    chosen = jnp.take_along_axis(log_probs, actions[..., None], -1)[..., 0]
    accuracy = masked_average((log_probs.argmax(-1) == actions).astype(jnp.float32), mask)
    return -masked_average(chosen, mask), accuracy


# ----------------------------------------------------------------------------------- state
@struct.dataclass
class HissdState:
    value: Any  # value net parameters
    value_target: Any  # EMA copy (Vbar, e_bar)
    planner: Any  # {"skill_encoder", "predictor"}
    controller: Any  # {"task_encoder", "decoder"}
    task_target: Any  # momentum copy of the task encoder (g_omega_bar)
    value_opt: Any
    planner_opt: Any
    controller_opt: Any
    step: jax.Array


def _flatten_episodes(batch: Batch) -> Batch:
    """``[N, B, ...]`` -> ``[N * B, ...]`` (tasks stay contiguous)."""
    return jax.tree.map(lambda x: x.reshape((-1, *x.shape[2:])), batch)


def _time(x: Any, start: int, stop: int | None) -> Any:
    """Steps ``start:stop`` of every per-step field (``[E, H, ...]``; ``task_id`` has no H)."""
    return jax.tree.map(lambda a: a[:, start:stop] if a.ndim >= 2 else a, x)


class Hissd:
    """HiSSD behind the :class:`hissd.methods.base.Method` interface."""

    name = "hissd"

    def __init__(self, config: HissdConfig | None = None):
        self.config = config or HissdConfig()
        c = self.config
        self.value_net = ValueNet(c)
        self.skill_encoder = CommonSkillEncoder(c)
        self.predictor = ForwardPredictor(c)
        self.task_encoder = TaskSkillEncoder(c)
        self.decoder = ActionDecoder(c)
        self._policy = HissdPolicy(self)

    def _optimizer(self) -> optax.GradientTransformation:
        c = self.config
        return optax.chain(
            optax.clip_by_global_norm(c.max_grad_norm),
            optax.adamw(c.lr, weight_decay=c.weight_decay),
        )

    # -- init ------------------------------------------------------------------------------
    def init(self, key: jax.Array, batch: Batch) -> HissdState:
        c = self.config
        # one step of one episode, [K, ...]: parameter shapes do not depend on sizes
        tokens, states, agent_mask = jax.tree.map(
            lambda x: x[0, 0, 0], (batch.tokens, batch.states, batch.agent_mask)
        )
        k_value, k_skill, k_pred, k_task, k_dec = jax.random.split(key, 5)
        history = jnp.zeros((*tokens.own.shape[:-1], c.dim))
        value = self.value_net.init(k_value, tokens, states, agent_mask)
        skill_params = self.skill_encoder.init(k_skill, tokens, history)
        skill, _ = self.skill_encoder.apply(skill_params, tokens, history)
        planner = {
            "skill_encoder": skill_params,
            "predictor": self.predictor.init(k_pred, skill, tokens),
        }
        task_params = self.task_encoder.init(
            k_task, tokens, method=TaskSkillEncoder.encode_and_project
        )
        z = self.task_encoder.apply(task_params, tokens)
        controller = {
            "task_encoder": task_params,
            "decoder": self.decoder.init(k_dec, tokens, skill, history, z),
        }
        opt = self._optimizer()
        return HissdState(
            value=value, value_target=value, planner=planner, controller=controller,
            task_target=task_params, value_opt=opt.init(value), planner_opt=opt.init(planner),
            controller_opt=opt.init((planner, controller)), step=jnp.zeros((), jnp.int32),
        )  # fmt: skip

    # -- pieces ----------------------------------------------------------------------------
    def common_skills(self, skill_params, tokens: ObservationTokens):
        """Run the recurrent planner over time: ``(skills [E,H,K,L,D], history_in [E,H,K,D])``."""
        time_major = jax.tree.map(lambda x: jnp.moveaxis(x, 1, 0), tokens)
        k = tokens.own.shape[-2]
        history0 = jnp.zeros((tokens.own.shape[0], k, self.config.dim))

        def step(history, tokens_t):
            skill, new_history = self.skill_encoder.apply(skill_params, tokens_t, history)
            return new_history, (skill, history)

        _, (skills, histories) = jax.lax.scan(step, history0, time_major)
        return jnp.moveaxis(skills, 0, 1), jnp.moveaxis(histories, 0, 1)

    def _value_total(self, params, tokens, states, agent_mask):
        return self.value_net.apply(params, tokens, states, agent_mask)

    # -- update ----------------------------------------------------------------------------
    def update(self, state: HissdState, batch: Batch, key: jax.Array):
        """One step: value loss (Eq. 3), planner loss (Eq. 6), controller loss (Eq. 9)."""
        c = self.config
        num_tasks = batch.num_tasks
        b = _flatten_episodes(batch)
        now, nxt = _time(b, 0, -1), _time(b, 1, None)
        reward = now.reward * c.reward_scale
        not_done = 1.0 - now.terminated.astype(jnp.float32)
        step_mask = now.filled  # real transitions [E, H-1]
        agent_now = now.agent_mask  # alive agents at t (and t real)
        agent_next = nxt.tokens.agent_alive & now.filled[..., None]
        opt = self._optimizer()

        # 1. IQL expectile value loss (Eq. 3), Vbar is the EMA target.
        target_next = self._value_total(state.value_target, nxt.tokens, nxt.states, agent_next)
        td_target = jax.lax.stop_gradient(reward + c.gamma * not_done * target_next)

        def value_loss(params):
            v = self._value_total(params, now.tokens, now.states, agent_now)
            return expectile_loss(td_target - v, step_mask, c.expectile), v

        (v_loss, _), grads = jax.value_and_grad(value_loss, has_aux=True)(state.value)
        updates, value_opt = opt.update(grads, state.value_opt, state.value)
        value = optax.apply_updates(state.value, updates)

        # 2. Planner: advantage-weighted prediction of next state and local information.
        v_now = self._value_total(value, now.tokens, now.states, agent_now)
        local_target = jax.lax.stop_gradient(
            self.value_net.apply(state.value_target, nxt.tokens, method=ValueNet.embed)
        )

        def planner_loss(planner):
            skills, _ = self.common_skills(planner["skill_encoder"], b.tokens)
            ally_pred, enemy_pred, local_pred = self.predictor.apply(
                planner["predictor"], skills[:, :-1], now.tokens
            )
            v_local = self.value_net.apply(
                state.value_target, local_pred, nxt.states, agent_next, method=ValueNet.total
            )
            advantage = reward + c.gamma * not_done * v_local - v_now
            weight = planner_weight(advantage, c.alpha, c.w_max)
            ally_exists = now.tokens.agent_mask
            enemy_exists = now.tokens.enemy_exists
            ally_err = ((ally_pred - nxt.states.allies) ** 2).sum(-1)
            enemy_err = ((enemy_pred - nxt.states.enemies) ** 2).sum(-1)
            units = ally_exists.sum(-1) + enemy_exists.sum(-1)
            state_err = ((ally_err * ally_exists).sum(-1) + (enemy_err * enemy_exists).sum(-1))
            state_err = state_err / jnp.maximum(units, 1)
            local_err = ((local_pred - local_target) ** 2).sum(-1)
            local_err = (local_err * agent_now).sum(-1) / jnp.maximum(agent_now.sum(-1), 1)
            loss = weighted_prediction_loss(weight, state_err + local_err, step_mask)
            return loss, dict(planner_weight=masked_average(weight, step_mask),
                              state_error=masked_average(state_err, step_mask),
                              local_error=masked_average(local_err, step_mask))  # fmt: skip

        (p_loss, p_metrics), grads = jax.value_and_grad(planner_loss, has_aux=True)(state.planner)
        updates, planner_opt = opt.update(grads, state.planner_opt, state.planner)
        planner = optax.apply_updates(state.planner, updates)

        # 3. Controller: behaviour cloning + beta * InfoNCE, end to end through the planner.
        task_target_proj = jax.lax.stop_gradient(
            self.task_encoder.apply(
                state.task_target, now.tokens, method=TaskSkillEncoder.encode_and_project
            )
        )
        sample_key, positive_key = jax.random.split(key)

        def controller_loss(params):
            planner_params, controller = params
            skills, histories = self.common_skills(planner_params["skill_encoder"], now.tokens)
            z = self.task_encoder.apply(controller["task_encoder"], now.tokens)
            logits = self.decoder.apply(controller["decoder"], now.tokens, skills, histories, z)
            bc, accuracy = behaviour_cloning_loss(
                logits, now.avail_actions, now.actions, agent_now
            )
            query = self.task_encoder.apply(
                controller["task_encoder"], z, method=TaskSkillEncoder.project
            )
            contrastive = self._contrastive(
                query, task_target_proj, agent_now, num_tasks, sample_key, positive_key
            )
            return bc + c.beta * contrastive, dict(bc_loss=bc, infonce=contrastive,
                                                   action_accuracy=accuracy)  # fmt: skip

        (c_loss, c_metrics), grads = jax.value_and_grad(controller_loss, has_aux=True)(
            (planner, state.controller)
        )
        params = (planner, state.controller)
        updates, controller_opt = opt.update(grads, state.controller_opt, params)
        planner, controller = optax.apply_updates(params, updates)

        new_state = HissdState(
            value=value,
            value_target=momentum_update(value, state.value_target, c.target_rate),
            planner=planner,
            controller=controller,
            task_target=momentum_update(
                controller["task_encoder"], state.task_target, c.momentum_rate
            ),
            value_opt=value_opt,
            planner_opt=planner_opt,
            controller_opt=controller_opt,
            step=state.step + 1,
        )
        metrics = dict(value_loss=v_loss, planner_loss=p_loss, controller_loss=c_loss,
                       **p_metrics, **c_metrics)  # fmt: skip
        return new_state, metrics

    def _contrastive(self, query, keys, mask, num_tasks, sample_key, positive_key):
        """InfoNCE over agent-steps: positives from the same task, negatives from the others.

        ``query``/``keys``: ``[N*B, H, K, D]`` online / momentum projections. For each task,
        ``contrastive_samples`` real agent-steps are drawn as queries and as many, drawn
        again, as their positives (another agent or step of the same task); the keys of
        every other task are the negatives. With one source task there are no negatives
        and the term is zero (the authors' code crashes there).
        """
        c = self.config
        if num_tasks < 2:
            return jnp.zeros(())
        d = query.shape[-1]
        per_task = lambda x: x.reshape(num_tasks, -1, *x.shape[1:])
        q_all, k_all = per_task(query).reshape(num_tasks, -1, d), per_task(keys).reshape(
            num_tasks, -1, d
        )
        m_all = per_task(mask).reshape(num_tasks, -1)
        logits = jnp.where(m_all, 0.0, -jnp.inf)
        n = c.contrastive_samples
        q_idx = jax.random.categorical(sample_key, logits, axis=-1, shape=(n, num_tasks)).T
        p_idx = jax.random.categorical(positive_key, logits, axis=-1, shape=(n, num_tasks)).T
        queries = jnp.take_along_axis(q_all, q_idx[..., None], axis=1)  # [N, n, D]
        positives = jnp.take_along_axis(k_all, p_idx[..., None], axis=1)  # [N, n, D]
        losses = []
        for i in range(num_tasks):
            negatives = jnp.concatenate([positives[j] for j in range(num_tasks) if j != i])
            losses.append(info_nce(queries[i], positives[i], negatives, c.temperature))
        return jnp.stack(losses).mean()

    # -- acting ----------------------------------------------------------------------------
    @property
    def policy(self) -> HissdPolicy:
        return self._policy

    def policy_params(self, state: HissdState) -> dict:
        return {"skill_encoder": state.planner["skill_encoder"], **state.controller}


class HissdPolicy:
    """Decentralised execution: each agent's tokens and its own history only."""

    def __init__(self, method: Hissd):
        self.method = method

    def initial_carry(self, layout):
        return jnp.zeros((layout.max_agents, self.method.config.dim))

    def logits(self, params, carry, tokens):
        m = self.method
        skill, history = m.skill_encoder.apply(params["skill_encoder"], tokens, carry)
        z = m.task_encoder.apply(params["task_encoder"], tokens)
        return m.decoder.apply(params["decoder"], tokens, skill, carry, z), history

    def act(self, params, carry, tokens, avail_actions, key, greedy):
        logits, history = self.logits(params, carry, tokens)
        return select_actions(logits, avail_actions, key, greedy), history
