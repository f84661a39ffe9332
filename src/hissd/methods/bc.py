"""BC-t and BC-r: transformer behaviour cloning, plain or conditioned on return-to-go
(docs/design.md section 6; the multi-task BC baselines of ODIS and HiSSD).

The agent is the population-invariant transformer every method here shares: per-kind
token embeddings of one agent's [own, allies, enemies] plus a history token carried over
time (recurrence, as in UPDeT), and the entity action head (own token -> non-attack
logits, enemy token j -> attack j). BC-r adds one token, an embedding of the team's
return-to-go ``R_t = sum_{t' >= t} r_t'`` (raw SMAX reward).

BC-r at evaluation: the target return is the best episode return seen in the training
batches (a running maximum kept in the state, so over a run it reaches the datasets'
best returns); each step the policy conditions on the target minus the reward collected
so far (:meth:`BcPolicy.observe_reward`).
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

from hissd.data.sampler import Batch, TaskBatches
from hissd.envs.tokens import ObservationTokens
from hissd.methods.base import MethodConfig
from hissd.methods.common import (
    action_log_likelihood,
    clipped_adamw,
    recurrent_unroll,
    task_mean,
)
from hissd.methods.losses import returns_to_go
from hissd.nets import EntityActionHead, RecurrentEntityEncoder
from hissd.policy import select_actions


@dataclass(frozen=True)
class BcConfig(MethodConfig):
    """Behaviour cloning hyper-parameters (HiSSD's encoder widths and optimiser)."""

    return_conditioned: bool = False  # BC-r


class TransformerAgent(nn.Module):
    """``(tokens, history[, return-to-go]) -> (logits [..., K, 5 + E], new history)``."""

    config: BcConfig

    @nn.compact
    def __call__(self, tokens: ObservationTokens, history: jax.Array, rtg: jax.Array):
        c = self.config
        extra, masks = (), ()
        if c.return_conditioned:
            extra = (nn.Dense(c.dim, name="return_to_go")(rtg[..., None])[..., None, :],)
            masks = (jnp.ones((*history.shape[:-1], 1), jnp.bool_),)
        encoder = RecurrentEntityEncoder(c.dim, c.heads, c.layers, c.mlp_dim)
        out, history = encoder(tokens, history, extra, masks)
        logits = EntityActionHead(c.mlp_dim, name="actions")(
            out, tokens.allies.shape[-2], tokens.enemies.shape[-2]
        )
        return logits, history


@struct.dataclass
class BcState:
    params: Any
    opt_state: Any
    target_return: jax.Array  # best episode return seen (BC-r's evaluation target)
    step: jax.Array


class BehaviourCloning:
    """BC-t (``return_conditioned=False``) or BC-r behind the Method interface."""

    # trailing padded steps change nothing (masked sums, no random draws shaped by the
    # horizon), so the trainer may cut each batch to its length bucket (tested)
    benchmark = "smax"
    horizon_invariant = True
    uses_data_statistics = False

    def __init__(self, config: BcConfig | None = None):
        self.config = config or BcConfig()
        self.name = "bc-r" if self.config.return_conditioned else "bc-t"
        self.agent = TransformerAgent(self.config)
        self._policy = BcPolicy(self)

    def _optimizer(self) -> optax.GradientTransformation:
        return clipped_adamw(self.config)

    def init(self, key: jax.Array, batches: TaskBatches) -> BcState:
        tokens = jax.tree.map(lambda x: x[0, 0, 0], batches[0].tokens)
        history = jnp.zeros((*tokens.own.shape[:-1], self.config.dim))
        params = self.agent.init(key, tokens, history, jnp.zeros(tokens.own.shape[:-1]))
        return BcState(
            params=params, opt_state=self._optimizer().init(params),
            target_return=jnp.asarray(-jnp.inf, jnp.float32), step=jnp.zeros((), jnp.int32),
        )  # fmt: skip

    def unroll(self, params, tokens: ObservationTokens, rtg: jax.Array) -> jax.Array:
        """Logits ``[B, H, K, 5 + E]`` of ``[B, H]`` episodes, history carried by a scan."""
        per_agent = jnp.broadcast_to(rtg[..., None], tokens.own.shape[:-1])
        c = self.config
        return recurrent_unroll(self.agent, params, tokens, c.dim, c.remat, per_agent)

    def update(self, state: BcState, batches: TaskBatches, key: jax.Array):
        """One behaviour-cloning step, ``-log pi(a_t | o_<=t [, R_t])`` averaged over each
        task's masked agent-steps, then over the tasks (every task weighs the same)."""
        episodes: Sequence[Batch] = [jax.tree.map(lambda x: x[0], b) for b in batches]
        rtgs = [returns_to_go(e.reward, e.filled) for e in episodes]
        masks = [e.agent_mask for e in episodes]

        def loss(params):
            chosen, correct = [], []
            for e, rtg in zip(episodes, rtgs, strict=True):
                logits = self.unroll(params, e.tokens, rtg)
                log_prob, hit = action_log_likelihood(logits, e.avail_actions, e.actions)
                chosen.append(log_prob)
                correct.append(hit)
            return -task_mean(chosen, masks), task_mean(correct, masks)

        (bc, accuracy), grads = jax.value_and_grad(loss, has_aux=True)(state.params)
        updates, opt_state = self._optimizer().update(grads, state.opt_state, state.params)
        best = jnp.max(jnp.stack([jnp.max(rtg[:, 0]) for rtg in rtgs]))
        new_state = BcState(
            params=optax.apply_updates(state.params, updates), opt_state=opt_state,
            target_return=jnp.maximum(state.target_return, best), step=state.step + 1,
        )  # fmt: skip
        return new_state, dict(loss=bc, bc_loss=bc, action_accuracy=accuracy,
                               target_return=new_state.target_return)  # fmt: skip

    @property
    def policy(self) -> BcPolicy:
        return self._policy

    def policy_params(self, state: BcState) -> dict:
        return {"agent": state.params, "target_return": state.target_return}


class BcPolicy:
    """Decentralised execution; carry = (history per agent, team reward collected)."""

    def __init__(self, method: BehaviourCloning):
        self.method = method

    def initial_carry(self, layout):
        return jnp.zeros((layout.max_agents, self.method.config.dim)), jnp.zeros(())

    def observe_reward(self, carry, reward):
        history, collected = carry
        return history, collected + reward

    def act(self, params, carry, tokens, avail_actions, key, greedy):
        history, collected = carry
        rtg = jnp.broadcast_to(params["target_return"] - collected, tokens.own.shape[:-1])
        logits, history = self.method.agent.apply(params["agent"], tokens, history, rtg)
        return select_actions(logits, avail_actions, key, greedy), (history, collected)
