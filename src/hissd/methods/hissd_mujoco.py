"""HiSSD for continuous actions: the paper's MAMuJoCo variant (Liu et al., ICLR 2025, section
4, Eqs. 3, 6, 8, 9 and its appendix on MAMuJoCo), registered as ``hissd-mujoco``.

Reads top to bottom: config, the three losses, the update step, the policy; the networks
are :mod:`hissd.methods.hissd_mujoco_nets`. The SMAX HiSSD (:mod:`hissd.methods.hissd`) is
the same algorithm on entity tokens; the two share their equation terms
(:mod:`hissd.methods.losses`: the expectile value error, the planner's weight, InfoNCE
with its positives and negatives) and differ in the networks and the batch (transitions,
not episodes).

There is no entity decomposition here: every task of a MaMuJoCo set has the same six
agents, and an agent's whole feature vector (padded local observation + one-hot agent id,
:func:`hissd.mamujoco.env.policy_features`) is one token. The per-agent modules are
MLPs shared across agents and tasks, each with the hidden layers ``hidden`` (two of 256 in
the paper preset, like the baselines' networks) and a ``dim = hidden[-1]`` output; the
forward predictor is the one transformer, a single layer across the ``K`` agents' skill
tokens.

High-level planner
- common skill encoder ``pi_h(o_k) -> c_k``;
- forward predictor ``f(c_{1:K}) -> (s'_{t+1}, l^{1:K}_{t+1})``: the next global state from
  the pooled output tokens, each agent's next local information ``l^k_{t+1}`` from its own
  token; ``l``'s target is ``sg(e_bar(o^k_{t+1}))``, the momentum value encoder's
  embedding of the agent's next observation;
- value net: ``e(o_k)``, a per-agent value head ``v(e)``, and ``V_tot = sum_k |w_k(s)| v_k
  + b(s)`` (QMIX-style: non-negative weights from the global state). ``V_tot(l_{t+1})``
  applies the same head to predicted embeddings. ``Vbar``/``e_bar`` are its EMA copy.

Low-level controller
- task-specific skill encoder ``g(o_k) -> z_k`` with a projection head and a momentum copy
  ``g_bar`` (rate ``eta``), trained with InfoNCE (Eq. 8): the positive of a query agent is
  another agent of the same task and transition, the negatives are the positives drawn
  from the other source tasks' batches (one query per transition: ``B`` per task);
- action decoder ``pi_l``: an MLP over ``[features, c_k]`` gives ``h_k``; ``[h_k, z_k]``
  goes through an MLP head to the action, ``tanh`` into (-1, 1).

The update optimises the three losses in the paper's order, each with its own Adam: the
IQL value (Eq. 3), the advantage-weighted prediction loss of the planner (Eq. 6, reading
the freshly updated ``V_tot(o_t)``), then behaviour cloning plus ``beta`` InfoNCE (Eq. 9),
whose behaviour-cloning gradient reaches the planner's skill encoder too (end to end).
Each loss is the mean over tasks of each task's mean
(:func:`hissd.methods.mujoco_common.per_task_mean`). Execution is decentralised: an agent's
action is a function of its own features only.

The disabled agent of a task (its ``action_mask`` row is 0) still observes, so its
observation enters the value net, the skill encoders, the predictor's tokens and targets
and the contrastive pairs; its data action (always 0) never enters an action loss.

Choices the paper leaves open, made here:

- The action distribution. ``pi_l`` is deterministic (a ``tanh`` mean) and Eq. 9's
  ``-log pi_l(a | o, c, z)`` is the squared error to the data's action, which is the
  negative log-likelihood of a Gaussian of fixed variance 1/2 up to a constant. A learned
  variance (tanh-Gaussian) was not taken: its log-likelihood is unbounded below as the
  variance shrinks, so its scale against ``beta`` InfoNCE (``beta = 2``, Eq. 9) would drift
  over training; it needs ``atanh`` of the data's actions, infinite at the +-1 a saturated
  behaviour policy stores; and the evaluator acts with the mean anyway. The squared error
  is also the BC baseline's loss (:mod:`hissd.methods.bc_mujoco`), so the two compare
  on the same footing.
- Balance of Eq. 6's two predictions: the squared errors are averaged per feature (the
  ``S`` state numbers; the ``dim`` numbers of every agent's ``l``) and added, as in the
  SMAX HiSSD, so neither term dominates by its size. The state's features are on very
  different scales (HalfCheetah's expert data: joint angles with standard deviations of
  0.1 to 0.4, joint velocities of 6 to 10), so each state feature's error is measured in
  units of its standard deviation, estimated once from the batch ``init`` sees (kept in
  the state, ``state_scale``): ``-log f(s' | c)`` of a Gaussian with the data's variance
  per feature. Unscaled, the velocities would make up nearly all of Eq. 6.
- The mixer mixes ``V_tot(l_{t+1})`` with the data's ``s_{t+1}`` (the SMAX HiSSD's choice).
- The skill width ``dim`` is ``hidden[-1]`` (the presets size every MaMuJoCo method by
  ``hidden`` alone); ``temperature`` (sigma, 0.1) and ``eta`` (0.01) are the SMAX HiSSD's.
- The optimiser is Adam (the paper's lr) after global-norm clipping at 10 (the SMAX
  HiSSD's clip, without its weight decay): the planner weights reach ``w_max = 100``.
- Inputs are the shared pipeline's (:func:`hissd.methods.mujoco_common.input_normaliser`,
  the baselines' too): by default standardised features and states and rewards scaled to a
  return range of 1000; ``normalise=false`` for raw ones.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from hissd.mamujoco.sampler import DataStatistics, TransitionBatch
from hissd.methods.common import flat, momentum_update
from hissd.methods.hissd_mujoco_nets import (
    ActionDecoder,
    CommonSkillEncoder,
    ForwardPredictor,
    TaskSkillEncoder,
    ValueNet,
)
from hissd.methods.losses import (
    hissd_planner_error,
    hissd_value_error,
    positive_partners,
    squared_action_error,
    stacked_info_nce,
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
    # The networks run on rows, agents [N * B * K, ...] and transitions [N * B, ...]: the
    # numbers of [N, B, K, ...], fewer copies (benchmarks/results/hissd_mujoco_update.md)
    def value(self, params: Any, batch: TransitionBatch, following: bool = False):
        """``(e(o) [N, B, K, dim], V_tot [N, B])`` of the value net ``params`` at ``o_t, s_t``
        (``o_{t+1}, s_{t+1}`` with ``following``)."""
        obs, state = features(batch, following), batch.next_state if following else batch.state
        (n, b, k, f), net = obs.shape, self.value_net(batch)
        e = net.apply(params, obs.reshape(-1, f), method=ValueNet.embed).reshape(n * b, k, -1)
        total = net.apply(params, e, state.reshape(n * b, -1), method=ValueNet.total)
        return e.reshape(n, b, k, -1), total.reshape(n, b)

    def targets(self, value_target: Any, batch: TransitionBatch) -> tuple[jax.Array, jax.Array]:
        """``(e_bar(o_{t+1}) [N, B, K, dim], Vbar_tot(o_{t+1}) [N, B])`` of the EMA value net,
        without gradient: the targets of Eqs. 3 and 6."""
        return jax.lax.stop_gradient(self.value(value_target, batch, following=True))

    def value_loss(self, params: Any, batch: TransitionBatch, next_value: jax.Array):
        """Eq. 3: the expectile regression of ``V_tot(o_t)`` onto the EMA net's TD target."""
        c = self.config
        v = self.value(params, batch)[1]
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
        n, b, k, f = batch.obs.shape
        skills = self.skill_encoder.apply(planner["skill_encoder"], features(batch).reshape(-1, f))
        next_state, next_local = self.predictor(batch).apply(planner["predictor"],
                                                             skills.reshape(n * b, k, -1))
        local_value = self.value_net(batch).apply(
            value_target, next_local, batch.next_state.reshape(n * b, -1), method=ValueNet.total)
        error, state_error, local_error = vector_prediction_error(
            next_state.reshape(n, b, -1), next_local.reshape(n, b, k, -1), batch.next_state,
            local_target, scale)  # fmt: skip
        weighted, weight = hissd_planner_error(batch.reward, not_done(batch),
                                               local_value.reshape(n, b), value_now, error,
                                               c.gamma, c.alpha, c.w_max)  # fmt: skip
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
        n, b, k, f = batch.obs.shape
        obs = features(batch).reshape(-1, f)
        skill = self.skill_encoder.apply(planner["skill_encoder"], obs)
        z = self.task_encoder.apply(controller["task_encoder"], obs)
        predicted = self.decoder.apply(controller["decoder"], obs, skill, z).reshape(n, b, k, -1)
        mask = batch.action_mask[:, None]  # [N, 1, K, A]
        bc = per_task_mean(squared_action_error(predicted, batch.actions, mask), mask)
        contrastive = self.contrastive_loss(controller["task_encoder"], task_target,
                                            z.reshape(n, b, k, -1), batch, key)  # fmt: skip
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
        a task's negatives are every other task's positives (:func:`stacked_info_nce`). With
        one source task there are no negatives and the loss is 0."""
        n, b, k = z.shape[:3]
        if n < 2:
            return jnp.zeros(())
        query_key, partner_key, _ = jax.random.split(key, 3)  # all negatives: no draw
        agent = jax.random.randint(query_key, (n, b), 0, k)
        every_agent = jnp.ones((n * b, k), jnp.bool_)
        partner = positive_partners(partner_key, every_agent, agent.reshape(-1)).reshape(n, b)
        pick = lambda x, who: jnp.take_along_axis(x, who[..., None, None], 2)[:, :, 0]
        queries = self.task_encoder.apply(task_params, pick(z, agent),
                                          method=TaskSkillEncoder.project)  # fmt: skip
        positives = jax.lax.stop_gradient(self.task_encoder.apply(task_target, pick(
            features(batch), partner), method=TaskSkillEncoder.encode_and_project))  # fmt: skip
        return stacked_info_nce(queries, positives, self.config.temperature)

    def losses(self, state: HissdMujocoState, batch: TransitionBatch, key: jax.Array) -> dict:
        """Every loss of one update at ``state``'s parameters, none updated (the update
        reads the planner's and controller's terms after the earlier steps)."""
        local_target, next_value = self.targets(state.value_target, batch)
        value_loss, _ = self.value_loss(state.value, batch, next_value)
        value_now = self.value(state.value, batch)[1]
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
        c, opt = self.config, self._optimizer()
        batch = state.normaliser.batch(batch)  # the pipeline's features, states and rewards
        local_target, next_value = self.targets(state.value_target, batch)

        # 1. IQL expectile value loss (Eq. 3), Vbar the EMA target.
        (v_loss, v_aux), grads = jax.value_and_grad(self.value_loss, has_aux=True)(
            state.value, batch, next_value)  # fmt: skip
        updates, value_opt = opt.update(grads, state.value_opt, state.value)
        value = optax.apply_updates(state.value, updates)

        # 2. Planner: advantage-weighted prediction of s_{t+1} and l_{t+1} (Eq. 6).
        value_now = jax.lax.stop_gradient(self.value(value, batch)[1])
        (p_loss, p_aux), grads = jax.value_and_grad(self.planner_loss, has_aux=True)(
            state.planner, state.value_target, batch, value_now, local_target, state.state_scale)
        updates, planner_opt = opt.update(grads, state.planner_opt, state.planner)
        planner = optax.apply_updates(state.planner, updates)

        # 3. Controller: behaviour cloning + beta * InfoNCE, end to end through pi_h (Eq. 9).
        params = (planner, state.controller)
        (c_loss, c_aux), grads = jax.value_and_grad(self.controller_loss, has_aux=True)(
            params, state.task_target, batch, key)  # fmt: skip
        updates, controller_opt = opt.update(grads, state.controller_opt, params)
        planner, controller = optax.apply_updates(params, updates)

        new_state = state.replace(  # state_scale and the normaliser stay
            value=value, value_target=momentum_update(value, state.value_target, c.target_rate),
            planner=planner, controller=controller,
            task_target=momentum_update(controller["task_encoder"], state.task_target,
                                        c.momentum_rate),
            value_opt=value_opt, planner_opt=planner_opt, controller_opt=controller_opt,
            step=state.step + 1,
        )  # fmt: skip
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

