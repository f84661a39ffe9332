"""The hissd-mujoco implementation before its update was restructured for speed, frozen:
``src/hissd/methods/hissd_mujoco.py`` as of commit 7682ccc (module docstring left out).
The "before" of ``benchmarks/hissd_mujoco_update.py`` and the reference that
``tests/methods/test_hissd_mujoco_speed.py`` compares the current implementation with
(the same losses, gradients and updated parameters to float32 rounding). Do not edit it;
:mod:`hissd.methods.hissd_mujoco` describes the method."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from hissd.mamujoco.sampler import DataStatistics, TransitionBatch
from hissd.methods.common import flat, momentum_update
from hissd.methods.losses import (
    hissd_planner_error,
    hissd_value_error,
    multi_task_info_nce,
    positive_partners,
    squared_action_error,
    vector_prediction_error,
)
from hissd.methods.mujoco_common import (
    BENCHMARK,
    ContinuousConfig,
    Normaliser,
    check_action_dim,
    input_normaliser,
    per_task_mean,
)
from hissd.nets import MLP, EntityTransformer


# ---------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class HissdMujocoConfig(ContinuousConfig):
    """HiSSD's MAMuJoCo hyper-parameters; defaults are the paper's (its appendix table:
    hidden 256, gamma 0.99, target rate 0.005, alpha 10, beta 2.0, eps 0.9, lr 5e-4)."""

    gamma: float = 0.99
    target_rate: float = 0.005  # EMA of the value net (Vbar, e_bar)
    expectile: float = 0.9  # eps of Eq. 3
    alpha: float = 10.0  # temperature of the planner weight, Eq. 6
    w_max: float = 100.0
    beta: float = 2.0  # weight of InfoNCE in Eq. 9
    temperature: float = 0.1  # sigma of the cosine similarities in Eq. 8
    momentum_rate: float = 0.01  # eta: g_bar <- eta g + (1 - eta) g_bar
    heads: int = 1  # of the forward predictor's transformer layer
    max_grad_norm: float = 10.0

    @property
    def dim(self) -> int:
        """The width of the skills ``c``, ``z`` and of the embeddings ``e(o)``, ``l``."""
        return int(self.hidden[-1])


# -------------------------------------------------------------------------------- networks
class CommonSkillEncoder(nn.Module):
    """``pi_h(o_k) -> c_k``: one agent's features -> its common skill ``[..., dim]``."""

    config: HissdMujocoConfig

    @nn.compact
    def __call__(self, features: jax.Array) -> jax.Array:
        return MLP((*self.config.hidden, self.config.dim))(features)


class ForwardPredictor(nn.Module):
    """``f(c_{1:K}) -> (s'_{t+1} [..., S], l^{1:K}_{t+1} [..., K, dim])``: one transformer
    layer across the agents' skill tokens; the state from the mean of the output tokens,
    each agent's next local information from its own token."""

    config: HissdMujocoConfig
    state_size: int

    @nn.compact
    def __call__(self, skills: jax.Array) -> tuple[jax.Array, jax.Array]:
        c = self.config
        every_agent = jnp.ones(skills.shape[:-1], jnp.bool_)
        out = EntityTransformer(c.dim, c.heads, 1, c.hidden[0])(skills, every_agent)
        next_state = MLP((c.hidden[0], self.state_size), name="state")(out.mean(-2))
        next_local = MLP((c.hidden[0], c.dim), name="local_information")(out)
        return next_state, next_local


class ValueNet(nn.Module):
    """``e(o_k)``, per-agent values ``v(e)`` and ``V_tot = sum_k |w_k(s)| v_k + b(s)``."""

    config: HissdMujocoConfig
    num_agents: int

    def setup(self):
        c = self.config
        self.encoder = MLP((*c.hidden, c.dim))
        self.head = MLP((c.hidden[0], 1))
        self.mixer_weight = MLP((c.hidden[0], self.num_agents))
        self.mixer_bias = MLP((c.hidden[0], 1))

    def embed(self, features: jax.Array) -> jax.Array:
        """``e(o)``: ``[..., K, F] -> [..., K, dim]``."""
        return self.encoder(features)

    def total(self, embedding: jax.Array, state: jax.Array) -> jax.Array:
        """``V_tot`` of per-agent embeddings ``[..., K, dim]`` (``e(o)`` or a predicted ``l``)
        and the global state ``[..., S]``: ``[...]``, monotonic in every agent's value."""
        values = self.head(embedding)[..., 0]
        weights = jnp.abs(self.mixer_weight(state))
        return (weights * values).sum(-1) + self.mixer_bias(state)[..., 0]

    def __call__(self, features: jax.Array, state: jax.Array) -> jax.Array:
        return self.total(self.embed(features), state)


class TaskSkillEncoder(nn.Module):
    """``g(o_k) -> z_k [..., dim]`` and its contrastive projection head."""

    config: HissdMujocoConfig

    def setup(self):
        self.encoder = MLP((*self.config.hidden, self.config.dim))
        self.projection = MLP((self.config.dim, self.config.dim))

    def __call__(self, features: jax.Array) -> jax.Array:
        return self.encoder(features)

    def project(self, z: jax.Array) -> jax.Array:
        return self.projection(z)

    def encode_and_project(self, features: jax.Array) -> jax.Array:
        return self.project(self(features))


class ActionDecoder(nn.Module):
    """``pi_l(o_k, c_k, z_k) -> a_k`` in (-1, 1): ``h = MLP([features, c])``, then
    ``tanh(MLP([h, z]))``."""

    config: HissdMujocoConfig

    @nn.compact
    def __call__(self, features: jax.Array, skill: jax.Array, task_skill: jax.Array):
        c = self.config
        h = MLP((*c.hidden, c.dim), name="decoder")(jnp.concatenate([features, skill], -1))
        head = MLP((c.hidden[-1], c.action_dim), name="action")
        return jnp.tanh(head(jnp.concatenate([nn.relu(h), task_skill], -1)))


# ----------------------------------------------------------------------------------- state
@struct.dataclass
class HissdMujocoState:
    value: Any  # value net parameters
    value_target: Any  # its EMA copy (Vbar, e_bar)
    planner: Any  # {"skill_encoder", "predictor"}
    controller: Any  # {"task_encoder", "decoder"}
    task_target: Any  # momentum copy of the task encoder (g_bar)
    value_opt: Any
    planner_opt: Any
    controller_opt: Any  # of (planner, controller): Eq. 9 trains both
    state_scale: jax.Array  # [S] the state features' standard deviations (init's batch)
    normaliser: Normaliser  # the input pipeline's, of the training data, fixed
    step: jax.Array


class HissdMujoco:
    """HiSSD with continuous actions behind the :class:`hissd.methods.base.Method` interface."""

    benchmark = BENCHMARK
    horizon_invariant = False  # transitions: no padded steps to cut
    uses_data_statistics = True  # the trainer passes init the data's statistics

    def __init__(self, config: HissdMujocoConfig | None = None):
        self.config = config or HissdMujocoConfig()
        self.name = "hissd-mujoco"
        c = self.config
        self.skill_encoder = CommonSkillEncoder(c)
        self.task_encoder = TaskSkillEncoder(c)
        self.decoder = ActionDecoder(c)
        self._policy = HissdMujocoPolicy(self)

    def _optimizer(self) -> optax.GradientTransformation:
        return flat(optax.chain(optax.clip_by_global_norm(self.config.max_grad_norm),
                                optax.adam(self.config.lr)))  # fmt: skip

    def value_net(self, batch: TransitionBatch) -> ValueNet:
        return ValueNet(self.config, int(batch.obs.shape[-2]))

    def predictor(self, batch: TransitionBatch) -> ForwardPredictor:
        return ForwardPredictor(self.config, int(batch.state.shape[-1]))

    # -- init ------------------------------------------------------------------------------
    def init(
        self, key: jax.Array, batch: TransitionBatch, statistics: DataStatistics | None = None
    ) -> HissdMujocoState:
        """The initial state; the input pipeline of ``statistics`` (raw without them)."""
        check_action_dim(self.config, batch)
        normaliser = input_normaliser(self.config, batch, statistics)
        batch = normaliser.batch(batch)
        features, state = batch.obs[0, :1], batch.state[0, :1]  # [1, K, F], [1, S]
        k_value, k_skill, k_pred, k_task, k_dec = jax.random.split(key, 5)
        value = self.value_net(batch).init(k_value, features, state)
        skill_params = self.skill_encoder.init(k_skill, features)
        skill = self.skill_encoder.apply(skill_params, features)
        planner = {"skill_encoder": skill_params,
                   "predictor": self.predictor(batch).init(k_pred, skill)}  # fmt: skip
        task_params = self.task_encoder.init(
            k_task, features, method=TaskSkillEncoder.encode_and_project
        )
        z = self.task_encoder.apply(task_params, features)
        controller = {"task_encoder": task_params,
                      "decoder": self.decoder.init(k_dec, features, skill, z)}  # fmt: skip
        opt = self._optimizer()
        return HissdMujocoState(
            value=value, value_target=value, planner=planner, controller=controller,
            task_target=task_params, value_opt=opt.init(value), planner_opt=opt.init(planner),
            controller_opt=opt.init((planner, controller)),
            state_scale=state_scale(batch), normaliser=normaliser,
            step=jnp.zeros((), jnp.int32),
        )  # fmt: skip

    # -- losses ----------------------------------------------------------------------------
    def targets(self, value_target: Any, batch: TransitionBatch) -> tuple[jax.Array, jax.Array]:
        """``(e_bar(o_{t+1}) [N, B, K, dim], Vbar_tot(o_{t+1}) [N, B])`` of the EMA value net,
        without gradient: the targets of Eqs. 3 and 6."""
        net = self.value_net(batch)
        embedding = net.apply(value_target, features(batch, following=True), method=ValueNet.embed)
        total = net.apply(value_target, embedding, batch.next_state, method=ValueNet.total)
        return jax.lax.stop_gradient(embedding), jax.lax.stop_gradient(total)

    def value_loss(self, params: Any, batch: TransitionBatch, next_value: jax.Array):
        """Eq. 3: the expectile regression of ``V_tot(o_t)`` onto the EMA net's TD target."""
        c = self.config
        v = self.value_net(batch).apply(params, features(batch), batch.state)
        error = hissd_value_error(batch.reward, not_done(batch), next_value,
                                  v, c.gamma, c.expectile)  # fmt: skip
        return per_task_mean(error, jnp.ones_like(error)), {"value": per_task_mean(v, 1.0)}

    def planner_loss(
        self, planner: Any, value_target: Any, batch: TransitionBatch, value_now: jax.Array,
        local_target: jax.Array, scale: jax.Array,
    ) -> tuple[jax.Array, dict]:  # fmt: skip
        """Eq. 6: the advantage-weighted error of the forward predictor's ``s'_{t+1}`` and
        ``l_{t+1}``; ``value_now`` is ``V_tot(o_t)`` of the value net just updated, the
        weight reads ``Vbar_tot(l_{t+1})`` of its EMA copy; ``scale`` is the state's
        ``state_scale``."""
        c = self.config
        skills = self.skill_encoder.apply(planner["skill_encoder"], features(batch))
        next_state, next_local = self.predictor(batch).apply(planner["predictor"], skills)
        local_value = self.value_net(batch).apply(value_target, next_local, batch.next_state,
                                                  method=ValueNet.total)  # fmt: skip
        error, state_error, local_error = vector_prediction_error(
            next_state, next_local, batch.next_state, local_target, scale)  # fmt: skip
        weighted, weight = hissd_planner_error(batch.reward, not_done(batch),
                                               local_value, value_now, error, c.gamma, c.alpha,
                                               c.w_max)  # fmt: skip
        ones = jnp.ones_like(error)
        return per_task_mean(weighted, ones), {
            "planner_weight": per_task_mean(weight, ones),
            "state_error": per_task_mean(state_error, ones),
            "local_error": per_task_mean(local_error, ones),
        }  # fmt: skip

    def controller_loss(
        self, params: tuple[Any, Any], task_target: Any, batch: TransitionBatch, key: jax.Array
    ) -> tuple[jax.Array, dict]:
        """Eq. 9: behaviour cloning of the acting agents' actions plus ``beta`` InfoNCE
        (Eq. 8), for ``params = (planner, controller)``: the behaviour-cloning gradient
        reaches the common skill encoder too."""
        planner, controller = params
        obs = features(batch)
        skill = self.skill_encoder.apply(planner["skill_encoder"], obs)
        z = self.task_encoder.apply(controller["task_encoder"], obs)
        predicted = self.decoder.apply(controller["decoder"], obs, skill, z)
        mask = batch.action_mask[:, None]  # [N, 1, K, A]
        bc = per_task_mean(squared_action_error(predicted, batch.actions, mask), mask)
        contrastive = self.contrastive_loss(controller["task_encoder"], task_target, z, batch,
                                            key)  # fmt: skip
        return bc + self.config.beta * contrastive, {
            "bc_loss": bc, "infonce": contrastive,
            "action_error": per_task_mean(jnp.abs(predicted - batch.actions), mask),
        }  # fmt: skip

    def contrastive_loss(
        self, task_params: Any, task_target: Any, z: jax.Array, batch: TransitionBatch,
        key: jax.Array,
    ) -> jax.Array:  # fmt: skip
        """InfoNCE (Eq. 8) averaged over the tasks. Every transition of a task gives one
        query, the online projection of ``z`` (``[N, B, K, dim]``, already encoded for
        behaviour cloning) of a random agent ``k``, and its positive, the momentum
        encoder's projection of another random agent ``k' != k`` of the same transition;
        a task's negatives are every other task's positives. With one source task there
        are no negatives and the loss is 0."""
        n, b, k = z.shape[:3]
        if n < 2:
            return jnp.zeros(())
        query_key, partner_key, negative_key = jax.random.split(key, 3)
        agent = jax.random.randint(query_key, (n, b), 0, k)
        every_agent = jnp.ones((n * b, k), jnp.bool_)
        partner = positive_partners(partner_key, every_agent, agent.reshape(-1)).reshape(n, b)
        pick = lambda x, who: jnp.take_along_axis(x, who[..., None, None], 2)[:, :, 0]
        queries = self.task_encoder.apply(task_params, pick(z, agent),
                                          method=TaskSkillEncoder.project)  # fmt: skip
        positives = jax.lax.stop_gradient(self.task_encoder.apply(
            task_target, pick(features(batch), partner),
            method=TaskSkillEncoder.encode_and_project))  # fmt: skip
        return multi_task_info_nce(negative_key, list(queries), list(positives),
                                   self.config.temperature)  # fmt: skip

    def losses(self, state: HissdMujocoState, batch: TransitionBatch, key: jax.Array) -> dict:
        """Every loss of one update at ``state``'s parameters, none updated (the update
        reads the planner's and controller's terms after the earlier steps)."""
        local_target, next_value = self.targets(state.value_target, batch)
        value_loss, _ = self.value_loss(state.value, batch, next_value)
        value_now = self.value_net(batch).apply(state.value, features(batch), batch.state)
        planner_loss, _ = self.planner_loss(state.planner, state.value_target, batch,
                                            value_now, local_target, state.state_scale)  # fmt: skip
        controller_loss, aux = self.controller_loss((state.planner, state.controller),
                                                    state.task_target, batch, key)  # fmt: skip
        return {"value_loss": value_loss, "planner_loss": planner_loss,
                "controller_loss": controller_loss, **aux}  # fmt: skip

    # -- update ----------------------------------------------------------------------------
    def update(
        self, state: HissdMujocoState, batch: TransitionBatch, key: jax.Array
    ) -> tuple[HissdMujocoState, dict]:
        """One step on every source task: value (Eq. 3), planner (Eq. 6), controller (Eq. 9),
        in that order, each step reading the parameters the earlier ones produced."""
        c = self.config
        opt = self._optimizer()
        batch = state.normaliser.batch(batch)  # the pipeline's features, states and rewards
        local_target, next_value = self.targets(state.value_target, batch)

        # 1. IQL expectile value loss (Eq. 3), Vbar the EMA target.
        (v_loss, v_aux), grads = jax.value_and_grad(self.value_loss, has_aux=True)(
            state.value, batch, next_value
        )
        updates, value_opt = opt.update(grads, state.value_opt, state.value)
        value = optax.apply_updates(state.value, updates)

        # 2. Planner: advantage-weighted prediction of s_{t+1} and l_{t+1} (Eq. 6).
        value_now = jax.lax.stop_gradient(
            self.value_net(batch).apply(value, features(batch), batch.state)
        )
        (p_loss, p_aux), grads = jax.value_and_grad(self.planner_loss, has_aux=True)(
            state.planner, state.value_target, batch, value_now, local_target, state.state_scale
        )
        updates, planner_opt = opt.update(grads, state.planner_opt, state.planner)
        planner = optax.apply_updates(state.planner, updates)

        # 3. Controller: behaviour cloning + beta * InfoNCE, end to end through pi_h (Eq. 9).
        params = (planner, state.controller)
        (c_loss, c_aux), grads = jax.value_and_grad(self.controller_loss, has_aux=True)(
            params, state.task_target, batch, key
        )
        updates, controller_opt = opt.update(grads, state.controller_opt, params)
        planner, controller = optax.apply_updates(params, updates)

        new_state = HissdMujocoState(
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
            state_scale=state.state_scale,
            normaliser=state.normaliser,
            step=state.step + 1,
        )
        metrics = dict(loss=v_loss + p_loss + c_loss, value_loss=v_loss, planner_loss=p_loss,
                       controller_loss=c_loss, **v_aux, **p_aux, **c_aux)  # fmt: skip
        return new_state, metrics

    # -- acting ----------------------------------------------------------------------------
    @property
    def policy(self) -> HissdMujocoPolicy:
        return self._policy

    def policy_params(self, state: HissdMujocoState) -> dict:
        return {"skill_encoder": state.planner["skill_encoder"], **state.controller,
                "normaliser": state.normaliser}


def features(batch: TransitionBatch, following: bool = False) -> jax.Array:
    """The policy features of a batch (``o_t``, or ``o_{t+1}`` with ``following``), padding
    zeroed."""
    return (batch.next_obs if following else batch.obs) * batch.feature_mask[:, None]


def state_scale(batch: TransitionBatch, floor: float = 1e-2) -> jax.Array:
    """``[S]``: each global-state feature's standard deviation over a batch's next states
    (all tasks together), at least ``floor`` (a constant feature, or a zero template
    batch, divides by ``floor``)."""
    flat = batch.next_state.reshape(-1, batch.next_state.shape[-1])
    return jnp.maximum(flat.std(0), floor)


def not_done(batch: TransitionBatch) -> jax.Array:
    """``1 - terminated`` (never the time limit: a truncated step bootstraps)."""
    return 1.0 - batch.terminated.astype(jnp.float32)


@dataclass(frozen=True)
class HissdMujocoPolicy:
    """Decentralised execution, a :class:`~hissd.mamujoco.policy.ContinuousPolicy`:
    ``act(params, obs [N, K, F], mask [K, F], key) -> actions [N, K, A]``, each agent's
    action from its own features only (``c_k = pi_h(o_k)``, ``z_k = g(o_k)``, ``pi_l``);
    greedy (the key is unused)."""

    method: HissdMujoco

    @property
    def action_dim(self) -> int:
        return self.method.config.action_dim

    def act(self, params: Any, obs: jax.Array, mask: jax.Array, key: jax.Array) -> jax.Array:
        m, features = self.method, params["normaliser"].features(obs, mask)
        skill = m.skill_encoder.apply(params["skill_encoder"], features)
        z = m.task_encoder.apply(params["task_encoder"], features)
        return m.decoder.apply(params["decoder"], features, skill, z)

    def skills(self, params: Any, obs: jax.Array, mask: jax.Array) -> dict[str, jax.Array]:
        """What each agent acts with: its common skill ``c_k`` and task skill ``z_k``."""
        m, features = self.method, params["normaliser"].features(obs, mask)
        return {"common_skill": m.skill_encoder.apply(params["skill_encoder"], features),
                "task_skill": m.task_encoder.apply(params["task_encoder"], features)}

