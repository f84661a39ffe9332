"""UPDeT-m: the UPDeT transformer agent with a transformer Q mixer, trained offline with a
conservative Q term (docs/design.md section 6; Hu et al., ICLR 2021, multi-task offline as
in ODIS).

Agent: the shared entity transformer over [own, allies, enemies, history]; the own
token's output gives the Q-values of the non-attack actions, enemy token j's output the
Q-value of attacking j (UPDeT's policy decoupling), and the history token's output is the
next history. Mixer: the monotonic attention mixer over the world-state tokens.

Loss per step, averaged over each task's masked transitions, then over the tasks (every
task weighs the same):

- TD (double Q): ``(Q_tot(s_t, a_t) - r_t - gamma (1 - d_t) Qbar_tot(s_{t+1}, a*))^2`` with
  ``a* = argmax_a Q(o_{t+1}, a)`` per agent over available actions;
- conservative (CQL(H), Kumar et al., 2020, Eq. 4, per agent):
  ``alpha * mean_k [logsumexp_a Q_k(o_t, a) - Q_k(o_t, a_t)]`` over available actions.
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
from hissd.envs.tokens import ObservationTokens
from hissd.methods.base import MethodConfig
from hissd.methods.common import (
    agent_q_values,
    clipped_adamw,
    momentum_update,
    recurrent_unroll,
    task_mean,
    transitions,
)
from hissd.methods.losses import conservative_penalty, td_target
from hissd.nets import AttentionMixer, EntityActionHead, RecurrentEntityEncoder
from hissd.policy import masked_logits, select_actions


@dataclass(frozen=True)
class UpdetConfig(MethodConfig):
    """UPDeT-m hyper-parameters: a recurrent entity-transformer Q-network, TD with a
    conservative (CQL) term, mixed across agents by the attention mixer."""

    gamma: float = 0.99
    # alpha of the CQL term: the authors' UPDeT-m setting (LAMDA-RL/ODIS,
    # src/config/algs/updet-m.yaml, coef_conservative: 5.0)
    conservative: float = 5.0
    target_rate: float = 0.005
    reward_scale: float = 10.0  # SMAX rewards x10, as for HiSSD


class UpdetAgent(nn.Module):
    """``(tokens, history) -> (Q [..., K, 5 + E], new history)``."""

    config: UpdetConfig

    @nn.compact
    def __call__(self, tokens: ObservationTokens, history: jax.Array):
        c = self.config
        out, history = RecurrentEntityEncoder(c.dim, c.heads, c.layers, c.mlp_dim)(tokens, history)
        q = EntityActionHead(c.mlp_dim, name="q")(
            out, tokens.allies.shape[-2], tokens.enemies.shape[-2]
        )
        return q, history


@struct.dataclass
class UpdetState:
    params: Any  # {"agent", "mixer"}
    target: Any
    opt_state: Any
    step: jax.Array


class UpdetM:
    """UPDeT-m behind the Method interface."""

    name = "updet-m"
    # trailing padded steps change nothing (masked sums, no random draws shaped by the
    # horizon), so the trainer may cut each batch to its length bucket (tested)
    benchmark = "smax"
    horizon_invariant = True
    uses_data_statistics = False

    def __init__(self, config: UpdetConfig | None = None):
        self.config = config or UpdetConfig()
        c = self.config
        self.agent = UpdetAgent(c)
        self.mixer = AttentionMixer(c.dim, c.heads, c.mlp_dim)
        self._policy = UpdetPolicy(self)

    def _optimizer(self) -> optax.GradientTransformation:
        return clipped_adamw(self.config)

    def init(self, key: jax.Array, batches: TaskBatches) -> UpdetState:
        b = batches[0]
        tokens, states, mask = jax.tree.map(
            lambda x: x[0, 0, 0], (b.tokens, b.states, b.agent_mask)
        )
        agent_key, mixer_key = jax.random.split(key)
        history = jnp.zeros((*tokens.own.shape[:-1], self.config.dim))
        params = {
            "agent": self.agent.init(agent_key, tokens, history),
            "mixer": self.mixer.init(mixer_key, jnp.zeros(tokens.own.shape[:-1]), states.allies,
                                     states.enemies, states.ally_alive, states.enemy_alive, mask),
        }  # fmt: skip
        return UpdetState(params=params, target=params, opt_state=self._optimizer().init(params),
                          step=jnp.zeros((), jnp.int32))  # fmt: skip

    def _mix(self, params, q_chosen, states, mask):
        return self.mixer.apply(params, q_chosen, states.allies, states.enemies,
                                states.ally_alive, states.enemy_alive, mask)  # fmt: skip

    def update(self, state: UpdetState, batches: TaskBatches, key: jax.Array):
        c = self.config
        tasks = [transitions(b, c.reward_scale) for b in batches]
        unroll = lambda params, t: recurrent_unroll(
            self.agent, params, t.episodes.tokens, c.dim, c.remat
        )
        targets = []
        for t in tasks:
            q_online_next = jax.lax.stop_gradient(unroll(state.params["agent"], t))[:, 1:]
            q_target_next = unroll(state.target["agent"], t)[:, 1:]
            best = masked_logits(q_online_next, t.nxt.avail_actions).argmax(-1)
            chosen_next = jnp.take_along_axis(q_target_next, best[..., None], -1)[..., 0]
            total_next = self._mix(state.target["mixer"], chosen_next, t.nxt.states, t.agent_next)
            targets.append(jax.lax.stop_gradient(td_target(t.reward, t.not_done, total_next,
                                                           c.gamma)))  # fmt: skip
        step_masks = [t.step_mask for t in tasks]
        agent_masks = [t.agent_now for t in tasks]

        def loss(params):
            td, penalty = [], []
            for t, y in zip(tasks, targets, strict=True):
                q = unroll(params["agent"], t)[:, :-1]
                chosen = agent_q_values(q, t.now.actions)
                total = self._mix(params["mixer"], chosen, t.now.states, t.agent_now)
                td.append((total - y) ** 2)
                penalty.append(conservative_penalty(q, t.now.avail_actions, t.now.actions))
            td_loss = task_mean(td, step_masks)
            cql = task_mean(penalty, agent_masks)
            return td_loss + c.conservative * cql, dict(td_loss=td_loss, cql=cql)

        (total, metrics), grads = jax.value_and_grad(loss, has_aux=True)(state.params)
        updates, opt_state = self._optimizer().update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        target = momentum_update(params, state.target, c.target_rate)
        new_state = UpdetState(params=params, target=target, opt_state=opt_state,
                               step=state.step + 1)  # fmt: skip
        return new_state, dict(loss=total, **metrics)

    @property
    def policy(self) -> UpdetPolicy:
        return self._policy

    def policy_params(self, state: UpdetState):
        return state.params["agent"]


class UpdetPolicy:
    """Each agent acts greedily on its own Q-values (sampled: softmax over them)."""

    def __init__(self, method: UpdetM):
        self.method = method

    def initial_carry(self, layout):
        return jnp.zeros((layout.max_agents, self.method.config.dim))

    def act(self, params, carry, tokens, avail_actions, key, greedy):
        q, history = self.method.agent.apply(params, tokens, carry)
        return select_actions(q, avail_actions, key, greedy), history
