"""HiSSD: hierarchical and separate skill discovery (Liu et al., ICLR 2025, section 4 and
Eqs. 3, 6, 8, 9; docs/design.md sections 4-5).

Reads top to bottom: config, the update step with its three losses, the policy. The
networks are in :mod:`hissd.methods.hissd_nets`, each equation's term (a small pure
function citing it) in :mod:`hissd.methods.losses`, shared with the MaMuJoCo variant
(:mod:`hissd.methods.hissd_mujoco`).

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
Where the authors' code differs from the paper (docs/design.md section 8) the paper is
followed.

Two departures, both chosen here:

- History. The paper's appendix appends ``h_{t-1}`` to the skill encoder, the value net
  and the decoder. Only the common skill encoder is recurrent here; the decoder reads
  that encoder's ``h_{t-1}`` (the same agent's history, one recurrence instead of two),
  and the value net has no history. The reason is cost: a recurrent value net would add
  a scan over time for ``V(o_t)`` in the value and planner losses and for the EMA net's
  ``Vbar(o_{t+1})`` and ``e_bar(o_{t+1})`` targets, about as much again as the update's
  present unrolls, on an update that already takes 37.8 s on 2 CPU cores at the paper's
  shapes (benchmarks/results/hissd_update.md).
- Two steps on the skill encoder. ``pi_h`` takes one optimiser step per objective in each
  update: the planner optimiser's for Eq. 6, then the controller optimiser's for the end
  to end Eq. 9 (each with its own Adam moments). This follows the paper, which trains the
  planner on Eq. 6 and lets the behaviour-cloning gradient of Eq. 9 reach it too; summing
  the two into one step would weigh them by an unstated coefficient.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from hissd.config import ConfigError
from hissd.data.sampler import TaskBatches
from hissd.envs.tokens import ObservationTokens
from hissd.methods.base import MethodConfig
from hissd.methods.common import (
    Transitions,
    accumulate,
    agent_step_tokens,
    clipped_adamw,
    masked_sum,
    momentum_update,
    recurrent_unroll,
    split_microbatches,
    task_weights,
    transitions,
    uniform_true_cells,
)
from hissd.methods.hissd_nets import (
    ActionDecoder,
    CommonSkillEncoder,
    ForwardPredictor,
    TaskSkillEncoder,
    ValueNet,
)
from hissd.methods.losses import (
    behaviour_cloning_nll,
    byol_loss,
    entity_prediction_error,
    hissd_planner_error,
    hissd_value_error,
    multi_task_info_nce,
    positive_partners,
)
from hissd.nets import MLP
from hissd.policy import select_actions


# ---------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class HissdConfig(MethodConfig):
    """HiSSD hyper-parameters; defaults are the paper's SMAC values (its appendix table;
    docs/design.md section 5).

    SMAX rewards are about a tenth of SMAC's, so rewards are multiplied by
    ``reward_scale`` (10) before the losses: ``alpha = 10`` and ``w_max`` then keep the
    meaning they have at SMAC's reward scale.
    """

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
    # Gradients accumulated over this many slices of each task's episodes (must divide
    # the episodes per task): less memory, the same update.
    microbatches: int = 1
    # Ablations (the paper's Table 3), each a named variant in hissd.methods.METHODS:
    planning: bool = True  # False: no planner objective, no common skill tokens in pi_l
    state_prediction: bool = True  # False: the planner predicts local information only
    negative_fraction: float = 1.0  # 0.5: half the negatives (half-negative)
    contrastive: str = "infonce"  # "l2": BYOL-style, no negatives (l2-loss)
    task_specific: bool = True  # False: no task-specific skill z, no contrastive term


# ----------------------------------------------------------------------------------- state
@struct.dataclass
class HissdState:
    value: Any  # value net parameters
    value_target: Any  # EMA copy (Vbar, e_bar)
    planner: Any  # {"skill_encoder", "predictor"}
    controller: Any  # {"task_encoder", "decoder"[, "byol_predictor" (l2-loss)]}
    task_target: Any  # momentum copy of the task encoder (g_omega_bar)
    value_opt: Any
    planner_opt: Any
    controller_opt: Any
    step: jax.Array


class Hissd:
    """HiSSD behind the :class:`hissd.methods.base.Method` interface."""

    name = "hissd"
    # trailing padded steps change nothing: masked sums, and the contrastive agent-steps
    # are drawn by rank among the alive ones (uniform_true_cells), so the trainer may cut
    # each batch to its length bucket (tests/data/test_sampler.py)
    benchmark = "smax"
    horizon_invariant = True
    uses_data_statistics = False

    def __init__(self, config: HissdConfig | None = None):
        self.config = config or HissdConfig()
        c = self.config
        if c.contrastive not in ("infonce", "l2"):
            raise ConfigError(
                f"field 'contrastive' is {c.contrastive!r}, expected 'infonce' or 'l2'"
            )
        if not 0.0 < c.negative_fraction <= 1.0:
            raise ConfigError(
                f"field 'negative_fraction' is {c.negative_fraction}, expected a value in (0, 1]"
            )
        self.value_net = ValueNet(c)
        self.skill_encoder = CommonSkillEncoder(c)
        self.predictor = ForwardPredictor(c)
        self.task_encoder = TaskSkillEncoder(c)
        self.decoder = ActionDecoder(c)
        # BYOL's online predictor q_theta (Grill et al., 2020), for the l2-loss ablation only:
        # without it, regressing the online projection onto its momentum copy collapses
        self.byol_predictor = MLP((c.mlp_dim, c.dim)) if c.contrastive == "l2" else None
        self._policy = HissdPolicy(self)

    def _optimizer(self) -> optax.GradientTransformation:
        return clipped_adamw(self.config)

    # -- init ------------------------------------------------------------------------------
    def init(self, key: jax.Array, batches: TaskBatches) -> HissdState:
        c = self.config
        # one step of one episode, [K, ...]: parameter shapes do not depend on sizes
        tokens, states, agent_mask = jax.tree.map(
            lambda x: x[0, 0, 0], (batches[0].tokens, batches[0].states, batches[0].agent_mask)
        )
        k_value, k_skill, k_pred, k_task, k_dec = jax.random.split(key, 5)
        history = jnp.zeros((*tokens.own.shape[:-1], c.dim))
        value = self.value_net.init(k_value, tokens, states, agent_mask)
        skill_params = self.skill_encoder.init(k_skill, tokens, history)
        skill, _ = self.skill_encoder.apply(skill_params, tokens, history)
        planner = {
            "skill_encoder": skill_params,
            "predictor": self.predictor.init(k_pred, skill, tokens, states.allies.shape[-1]),
        }
        task_params = self.task_encoder.init(
            k_task, tokens, method=TaskSkillEncoder.encode_and_project
        )
        z = self.task_encoder.apply(task_params, tokens)
        controller = {
            "task_encoder": task_params,
            "decoder": self.decoder.init(k_dec, tokens, skill, history, z),
        }
        if self.byol_predictor is not None:
            controller["byol_predictor"] = self.byol_predictor.init(
                jax.random.fold_in(k_task, 1), jnp.zeros(c.dim)
            )
        opt = self._optimizer()
        return HissdState(
            value=value, value_target=value, planner=planner, controller=controller,
            task_target=task_params, value_opt=opt.init(value), planner_opt=opt.init(planner),
            controller_opt=opt.init((planner, controller)), step=jnp.zeros((), jnp.int32),
        )  # fmt: skip

    # -- pieces ----------------------------------------------------------------------------
    def common_skills(self, skill_params, tokens: ObservationTokens):
        """Run the recurrent planner over time: ``(skills [B,H,K,L,D], history_in [B,H,K,D])``,
        ``history_in[t]`` being ``h_{t-1}``, what the decoder reads beside ``c_t``."""
        return recurrent_unroll(self.skill_encoder, skill_params, tokens, self.config.dim,
                                self.config.remat, with_history=True)  # fmt: skip

    def _value_total(self, params, tokens, states, agent_mask):
        return self.value_net.apply(params, tokens, states, agent_mask)

    # -- update ----------------------------------------------------------------------------
    def update(self, state: HissdState, batches: TaskBatches, key: jax.Array):
        """One step on every source task: value loss (Eq. 3), planner loss (Eq. 6),
        controller loss (Eq. 9). Each task runs at its own sizes; every loss is the mean over
        the tasks of each task's average over its masked samples (the paper's sums over
        tasks of per-task expectations: no task weighs more for having more agents or
        longer episodes).

        Each loss's gradient is accumulated over ``config.microbatches`` slices of the
        episodes (a ``lax.scan``), so memory holds one slice's activations at a time; the
        result equals the whole-batch gradient.
        """
        c = self.config
        tasks = [transitions(b, c.reward_scale) for b in batches]
        slices = [split_microbatches(t, c.microbatches) for t in tasks]
        # per-sample weights of each task from the whole batch, so that slice sums add up
        step_weights = task_weights([t.step_mask for t in tasks])
        agent_weights = task_weights([t.agent_now for t in tasks])
        opt = self._optimizer()

        def target_embedding(t: Transitions):
            """``e_bar(o_{t+1})`` and ``Vbar_tot(o_{t+1})`` of the EMA value net."""
            embedding = self.value_net.apply(state.value_target, t.nxt.tokens,
                                             method=ValueNet.embed)  # fmt: skip
            total = self.value_net.apply(state.value_target, embedding, t.nxt.states,
                                         t.agent_next, method=ValueNet.total)  # fmt: skip
            return jax.lax.stop_gradient(embedding), jax.lax.stop_gradient(total)

        # 1. IQL expectile value loss (Eq. 3), Vbar is the EMA target.
        def value_sums(params, part):
            total = 0.0
            for t, w in zip(part, step_weights, strict=True):
                _, target_next = target_embedding(t)
                v = self._value_total(params, t.now.tokens, t.now.states, t.agent_now)
                error = hissd_value_error(t.reward, t.not_done, target_next, v, c.gamma,
                                          c.expectile)  # fmt: skip
                total += w * masked_sum(error, t.step_mask)
            return total, {}

        v_loss, grads, _ = accumulate(value_sums, state.value, slices)
        updates, value_opt = opt.update(grads, state.value_opt, state.value)
        value = optax.apply_updates(state.value, updates)

        # 2. Planner: advantage-weighted prediction of next state and local information.
        def planner_sums(planner, part):
            sums = dict(loss=0.0, planner_weight=0.0, state_error=0.0, local_error=0.0)
            for t, w in zip(part, step_weights, strict=True):
                local_target, _ = target_embedding(t)
                v_now = self._value_total(value, t.now.tokens, t.now.states, t.agent_now)
                skills, _ = self.common_skills(planner["skill_encoder"], t.episodes.tokens)
                ally_pred, enemy_pred, local_pred = self.predictor.apply(
                    planner["predictor"], skills[:, :-1], t.now.tokens,
                    t.nxt.states.allies.shape[-1],
                )
                v_local = self.value_net.apply(state.value_target, local_pred, t.nxt.states,
                                               t.agent_next, method=ValueNet.total)  # fmt: skip
                error, state_err, local_err = entity_prediction_error(
                    ally_pred, enemy_pred, local_pred, t.nxt.states.allies,
                    t.nxt.states.enemies, local_target, t.now.tokens.agent_mask,
                    t.now.tokens.enemy_exists, t.agent_now, c.state_prediction,
                )  # fmt: skip
                weighted, weight = hissd_planner_error(
                    t.reward, t.not_done, v_local, v_now, error, c.gamma, c.alpha, c.w_max
                )
                terms = dict(loss=weighted, planner_weight=weight, state_error=state_err,
                             local_error=local_err)  # fmt: skip
                for name, x in terms.items():
                    sums[name] += w * masked_sum(x, t.step_mask)
            return sums.pop("loss"), sums

        if c.planning:
            p_loss, grads, p_metrics = accumulate(planner_sums, state.planner, slices)
            updates, planner_opt = opt.update(grads, state.planner_opt, state.planner)
            planner = optax.apply_updates(state.planner, updates)
        else:  # ablation w/o planning: no planner objective (its encoder learns from BC)
            p_loss, p_metrics = jnp.zeros(()), {}
            planner, planner_opt = state.planner, state.planner_opt

        # 3. Controller: behaviour cloning + beta * InfoNCE, end to end through the planner.
        def bc_sums(params, part):
            planner_params, controller = params
            nll, correct = 0.0, 0.0
            for t, w in zip(part, agent_weights, strict=True):
                skills, histories = self.common_skills(planner_params["skill_encoder"],
                                                       t.now.tokens)  # fmt: skip
                z = self.task_encoder.apply(controller["task_encoder"], t.now.tokens)
                logits = self.decoder.apply(controller["decoder"], t.now.tokens, skills,
                                            histories, z)  # fmt: skip
                step_nll, hit = behaviour_cloning_nll(logits, t.now.avail_actions, t.now.actions)
                nll += w * masked_sum(step_nll, t.agent_now)
                correct += w * masked_sum(hit, t.agent_now)
            return nll, {"action_accuracy": correct}

        params = (planner, state.controller)
        bc, grads, bc_aux = accumulate(bc_sums, params, slices)
        if c.task_specific:
            contrastive, contrastive_grads = jax.value_and_grad(
                lambda p: self._contrastive(p[1], state.task_target, tasks, key)
            )(params)
            grads = jax.tree.map(lambda g, h: g + c.beta * h, grads, contrastive_grads)
        else:
            contrastive = jnp.zeros(())
        c_loss = bc + c.beta * contrastive
        c_metrics = dict(bc_loss=bc, infonce=contrastive,
                         action_accuracy=bc_aux["action_accuracy"])  # fmt: skip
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
        metrics = dict(loss=v_loss + p_loss + c_loss, value_loss=v_loss, planner_loss=p_loss,
                       controller_loss=c_loss, **p_metrics, **c_metrics)  # fmt: skip
        return new_state, metrics

    def _contrastive(self, controller, momentum, tasks: Sequence[Transitions], key):
        """InfoNCE over agent-steps (Eq. 8): positives from the same task, negatives from the
        others (``negative_fraction`` of each other task's); or, for the l2-loss ablation,
        BYOL's loss between the online prediction and the target projection, no negatives.

        For each task, ``contrastive_samples`` real agent-steps ``(b, h, k)`` are drawn as
        queries (online encoder ``g_omega`` and projection); the positive of each is another
        alive agent ``k' != k`` of the same task at the same ``(b, h)`` (the paper: "another
        agent of the same task"; the query's own agent where it is the only one alive),
        encoded by the momentum encoder ``g_omega_bar``. The positives of the other tasks are
        the negatives (:func:`hissd.methods.losses.choose_negatives`). Only the drawn
        agent-steps are encoded. With one source task there are no negatives and InfoNCE is
        zero (the authors' code crashes).
        """
        c = self.config
        num_tasks = len(tasks)
        if num_tasks < 2 and c.contrastive == "infonce":
            return jnp.zeros(())
        n = c.contrastive_samples
        project = TaskSkillEncoder.encode_and_project
        task_key, negative_key = jax.random.split(key)
        queries, positives = [], []
        for t, k in zip(tasks, jax.random.split(task_key, num_tasks), strict=True):
            q_key, p_key = jax.random.split(k)
            alive = t.agent_now  # [B, H - 1, K]
            query = uniform_true_cells(q_key, alive, n)
            b, h, agent = jnp.unravel_index(query, alive.shape)
            partner = positive_partners(p_key, alive[b, h], agent)
            positive = (b * alive.shape[1] + h) * alive.shape[2] + partner
            q_tokens = agent_step_tokens(t.now.tokens, query)
            p_tokens = agent_step_tokens(t.now.tokens, positive)
            queries.append(
                self.task_encoder.apply(controller["task_encoder"], q_tokens, method=project)[:, 0]
            )
            positives.append(jax.lax.stop_gradient(
                self.task_encoder.apply(momentum, p_tokens, method=project)[:, 0]))  # fmt: skip
        if c.contrastive == "l2":
            predict = lambda q: self.byol_predictor.apply(controller["byol_predictor"], q)
            return jnp.stack([byol_loss(predict(q), p)
                              for q, p in zip(queries, positives, strict=True)]).mean()  # fmt: skip
        return multi_task_info_nce(negative_key, queries, positives, c.temperature,
                                   c.negative_fraction)  # fmt: skip

    # -- acting ----------------------------------------------------------------------------
    @property
    def policy(self) -> HissdPolicy:
        return self._policy

    def policy_params(self, state: HissdState) -> dict:
        acting = {k: v for k, v in state.controller.items() if k != "byol_predictor"}
        return {"skill_encoder": state.planner["skill_encoder"], **acting}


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

    def skills(self, params, carry, tokens) -> dict[str, jax.Array]:
        """What each agent acts with at this step, for the skill plots: the common skill
        of its own token ``c_t^k [K, dim]`` and its task-specific skill ``z_t^k [K, dim]``."""
        m = self.method
        skill, _ = m.skill_encoder.apply(params["skill_encoder"], tokens, carry)
        task_skill = m.task_encoder.apply(params["task_encoder"], tokens)
        return {"common_skill": skill[..., 0, :], "task_skill": task_skill}
