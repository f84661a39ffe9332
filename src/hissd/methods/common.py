"""Pieces every offline method shares: transitions of a task batch, task-weighted masked
averages, the recurrent unroll over time, shape-invariant random draws and the
optimisers. The loss terms themselves are in :mod:`hissd.methods.losses`."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from hissd.config import ConfigError
from hissd.data.sampler import Batch
from hissd.envs.tokens import ObservationTokens
from hissd.policy import masked_logits


class Transitions(NamedTuple):
    """One task's episodes as transitions ``t -> t + 1`` (``[B, H - 1, ...]``)."""

    episodes: Batch  # [B, H, ...], for recurrent parts that need every step
    now: Batch
    nxt: Batch
    reward: jax.Array  # scaled
    not_done: jax.Array
    step_mask: jax.Array  # real transitions
    agent_now: jax.Array  # agents alive at t (and t real)
    agent_next: jax.Array  # agents alive at t + 1 (and t real)


def transitions(batch: Batch, reward_scale: float) -> Transitions:
    """``[1, B, H, ...]`` (one task of :data:`~hissd.data.sampler.TaskBatches`) -> its
    transitions, rewards multiplied by ``reward_scale``."""
    b = jax.tree.map(lambda x: x[0], batch)
    now = jax.tree.map(lambda a: a[:, :-1] if a.ndim >= 2 else a, b)
    nxt = jax.tree.map(lambda a: a[:, 1:] if a.ndim >= 2 else a, b)
    return Transitions(
        episodes=b, now=now, nxt=nxt, reward=now.reward * reward_scale,
        not_done=1.0 - now.terminated.astype(jnp.float32), step_mask=now.filled,
        agent_now=now.agent_mask, agent_next=nxt.tokens.agent_alive & now.filled[..., None],
    )  # fmt: skip


def masked_sum(x: jax.Array, mask: jax.Array) -> jax.Array:
    """Sum of ``x`` where ``mask`` (the per-slice sums :func:`accumulate` adds up)."""
    return (x * mask.astype(x.dtype)).sum()


def task_weights(masks: Sequence[jax.Array]) -> list[jax.Array]:
    """Per-sample weight of each task, ``1 / (N * n_i)`` for a task with ``n_i`` real samples
    (``masks[i]`` true) among ``N`` tasks that have any (0 for a task with none).

    The paper's objectives (Eqs. 3, 6, 9) are sums over tasks of per-task expectations, so
    every task weighs the same whatever its number of agents or steps. The weights come from
    the whole batch: summing ``weight_i * masked_sum(x, mask)`` over slices of the episodes
    (:func:`accumulate`) adds up to the whole-batch :func:`task_mean`.
    """
    counts = [m.astype(jnp.float32).sum() for m in masks]
    present = sum((n > 0).astype(jnp.float32) for n in counts)
    return [(n > 0) / (jnp.maximum(present, 1.0) * jnp.maximum(n, 1.0)) for n in counts]


def task_mean(values: Sequence[jax.Array], masks: Sequence[jax.Array]) -> jax.Array:
    """The mean over tasks of each task's masked mean of ``values[i]`` where ``masks[i]``
    (tasks without a real sample left out; 0 when no task has one)."""
    weights = task_weights(masks)
    return sum(w * masked_sum(v, m) for v, m, w in zip(values, masks, weights, strict=True))


def momentum_update(online: Any, target: Any, rate: float) -> Any:
    """``target <- rate * online + (1 - rate) * target``: the EMA target networks of every
    method (HiSSD's value net and momentum encoder, ODIS's and UPDeT-m's Q targets)."""
    return jax.tree.map(lambda o, t: rate * o + (1.0 - rate) * t, online, target)


def masked_average(x: jax.Array, mask: jax.Array) -> jax.Array:
    """Mean of ``x`` where ``mask`` (0 when nothing is real)."""
    mask = mask.astype(x.dtype)
    return (x * mask).sum() / jnp.maximum(mask.sum(), 1.0)


def recurrent_unroll(
    module: nn.Module, params: Any, tokens: ObservationTokens, dim: int, remat: bool,
    *inputs: jax.Array, with_history: bool = False,
) -> Any:  # fmt: skip
    """``module.apply(params, tokens_t, history, *inputs_t) -> (output, history)`` over the
    steps of ``[B, H]`` episodes with ``lax.scan`` from a zero history; returns the outputs
    ``[B, H, ...]`` (and, ``with_history``, the history each step received, ``[B, H, K,
    dim]``).

    With ``remat`` the backward pass recomputes each step's activations from the carried
    history instead of storing them for all ``H`` steps.
    """
    time_major = jax.tree.map(lambda x: jnp.moveaxis(x, 1, 0), (tokens, inputs))
    history0 = jnp.zeros((tokens.own.shape[0], tokens.own.shape[2], dim))

    def step(history, step_inputs):
        tokens_t, inputs_t = step_inputs
        output, new_history = module.apply(params, tokens_t, history, *inputs_t)
        return new_history, ((output, history) if with_history else output)

    if remat:
        step = jax.checkpoint(step)
    _, outputs = jax.lax.scan(step, history0, time_major)
    return jax.tree.map(lambda x: jnp.moveaxis(x, 0, 1), outputs)


def action_log_likelihood(
    logits: jax.Array, avail: jax.Array, actions: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """``log pi(a_t | ...)`` of the data's actions under the available-action mask, and
    whether the policy's most likely action is the data's (1.0 or 0.0)."""
    log_probs = jax.nn.log_softmax(masked_logits(logits, avail))
    chosen = jnp.take_along_axis(log_probs, actions[..., None], -1)[..., 0]
    return chosen, (log_probs.argmax(-1) == actions).astype(jnp.float32)


def agent_q_values(q: jax.Array, actions: jax.Array) -> jax.Array:
    """``Q_k(o, a_k)``: the value of each agent's data action, ``[..., K]``."""
    return jnp.take_along_axis(q, actions[..., None], -1)[..., 0]


def split_microbatches(t: Transitions, parts: int) -> Transitions:
    """``[B, ...]`` leaves -> ``[parts, B / parts, ...]`` (for :func:`accumulate`)."""
    episodes = t.step_mask.shape[0]
    if episodes % parts:
        raise ConfigError(
            f"field 'microbatches' is {parts}, expected a divisor of the {episodes} episodes "
            "per task"
        )
    return jax.tree.map(lambda x: x.reshape(parts, episodes // parts, *x.shape[1:]), t)


def accumulate(
    loss_sum: Callable[[Any, Any], tuple[jax.Array, dict]], params: Any, slices: Any,
) -> tuple[jax.Array, Any, dict]:  # fmt: skip
    """``(loss, grads, aux sums)`` of ``loss_sum(params, slice)`` summed over the slices
    (leading axis of every leaf of ``slices``), one slice at a time (``lax.scan``).

    ``loss_sum`` returns a weighted *sum* over its samples and a dict of other sums, each
    sample weighted by its task's :func:`task_weights` of the whole batch, so that the sum
    over slices equals the whole-batch :func:`task_mean` and its gradient.
    """
    grad_fn = jax.value_and_grad(loss_sum, has_aux=True)
    first = jax.tree.map(lambda x: x[0], slices)
    if jax.tree.leaves(slices)[0].shape[0] == 1:  # one slice: no loop to trace and compile
        (total, aux), grads = grad_fn(params, first)
        return total, grads, aux
    aux_shape = jax.eval_shape(loss_sum, params, first)[1]

    def body(carry, part):
        grads, total, aux = carry
        (value, part_aux), part_grads = grad_fn(params, part)
        add = lambda a, b: jax.tree.map(jnp.add, a, b)
        return (add(grads, part_grads), total + value, add(aux, part_aux)), None

    zeros = (jax.tree.map(jnp.zeros_like, params), jnp.zeros(()),
             jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), aux_shape))  # fmt: skip
    (grads, total, aux), _ = jax.lax.scan(body, zeros, slices)
    return total, grads, aux


def uniform_true_cells(key: jax.Array, mask: jax.Array, n: int) -> jax.Array:
    """``n`` flat indices into ``mask``, drawn uniformly with replacement among its true
    cells (inverse-CDF over their row-major order; index 0 where none is true).

    Unlike a categorical over the flattened mask, the draw does not depend on how many
    all-false trailing steps or agents pad ``mask``: the ``r``-th true cell in row-major
    order is the same cell, so a batch cut to its length bucket draws the same agent-steps
    (``horizon_invariant`` methods, :func:`hissd.training.sample_and_update`).
    """
    count = jnp.cumsum(mask.reshape(-1).astype(jnp.int32))
    rank = jnp.floor(jax.random.uniform(key, (n,)) * count[-1]).astype(jnp.int32)
    return jnp.minimum(jnp.searchsorted(count, rank, side="right"), count.shape[0] - 1)


def per_step_gumbel(key: jax.Array, shape: tuple[int, ...], time_axis: int = 1) -> jax.Array:
    """Standard Gumbel noise of ``shape`` whose values at step ``t`` depend only on ``key``
    and ``t`` (``fold_in(key, t)``), so cutting trailing steps leaves the noise of the
    others unchanged (``horizon_invariant`` methods)."""
    rest = shape[:time_axis] + shape[time_axis + 1:]
    noise = jax.vmap(lambda t: jax.random.gumbel(jax.random.fold_in(key, t), rest))(
        jnp.arange(shape[time_axis])
    )
    return jnp.moveaxis(noise, 0, time_axis)


def agent_step_tokens(tokens: ObservationTokens, flat_index: jax.Array) -> ObservationTokens:
    """The tokens of single agent-steps of ``[B, H, K, ...]`` tokens, picked by index into
    the flattened ``B * H * K``: ``[n, 1, ...]`` (one agent each)."""
    b, h, k = jnp.unravel_index(flat_index, tokens.own.shape[:3])
    per_agent = lambda x: x[b, h, k][:, None]
    return ObservationTokens(
        own=per_agent(tokens.own), allies=per_agent(tokens.allies),
        enemies=per_agent(tokens.enemies), agent_mask=per_agent(tokens.agent_mask),
        agent_alive=per_agent(tokens.agent_alive), ally_mask=per_agent(tokens.ally_mask),
        enemy_mask=per_agent(tokens.enemy_mask), ally_exists=tokens.ally_exists[b, h],
        enemy_exists=tokens.enemy_exists[b, h],
    )  # fmt: skip


def flat(optimizer: optax.GradientTransformation) -> optax.GradientTransformation:
    """``optimizer`` applied to all parameters raveled into one vector (``optax.flatten``).

    Adam, weight decay and clipping are elementwise or one global norm, so the update is
    the same up to the summation order of that norm; but traced leaf by leaf they add ~15
    operations per parameter array, over half of HiSSD's compiled update (its networks
    have ~200 arrays per optimiser). One vector cuts the tiny HiSSD update's trace and
    compile time by ~40 % (18.9k -> 13.0k jaxpr equations; benchmarks/compile_time.py),
    at the cost of one concatenation and one split per step. The optimiser state is then
    one vector per moment, so checkpoints of the earlier per-leaf layout do not restore
    (:data:`hissd.runs.STATE_FORMAT`).
    """
    return optax.flatten(optimizer)


def clipped_adamw(config: Any) -> optax.GradientTransformation:
    """The optimiser every SMAX method uses: global-norm clipping (``config.max_grad_norm``),
    then AdamW (``config.lr``, ``config.weight_decay``), over one flat vector (:func:`flat`)."""
    return flat(optax.chain(
        optax.clip_by_global_norm(config.max_grad_norm),
        optax.adamw(config.lr, weight_decay=config.weight_decay),
    ))  # fmt: skip
