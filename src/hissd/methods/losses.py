"""The loss terms of every method, as small pure functions (in the style of rlax): each
takes arrays and hyper-parameters, returns a per-sample term unless its docstring says
it reduces, and cites the equation it implements. How samples are averaged (over a
task's masked samples, then over the tasks) is the method's business
(:func:`hissd.methods.common.task_mean`, :func:`hissd.methods.mujoco_common.per_task_mean`).

Grouped by use: temporal-difference and value terms (all value methods; IQL and HiSSD's
expectile), policy terms (IQL, TD3-BC, behaviour cloning), HiSSD's planner and InfoNCE
(both HiSSD variants), ODIS's skill discovery, and BC-r's returns-to-go.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp

from hissd.methods.common import action_log_likelihood, agent_q_values
from hissd.policy import masked_logits


# ---------------------------------------------------------------------- TD and value terms
def td_target(
    reward: jax.Array, not_done: jax.Array, next_value: jax.Array, gamma: float
) -> jax.Array:
    """The one-step bootstrapped target ``r + gamma (1 - done) V(s')`` (Sutton & Barto,
    2018, Eq. 6.2), the target of every value method here (HiSSD Eqs. 3 and 6, IQL Eq. 6,
    TD3's ``y``, ODIS's and UPDeT-m's double-Q targets). ``not_done`` is ``1 - terminated``:
    a time-limit truncation bootstraps."""
    return reward + gamma * not_done * next_value


def expectile_loss(u: jax.Array, expectile: float) -> jax.Array:
    """The asymmetric squared loss ``L2_tau(u) = |tau - 1(u < 0)| u^2`` of expectile
    regression (Kostrikov et al., 2022, IQL Eq. 5; HiSSD Eq. 3's term), per sample.

    With ``tau = 0.9``, samples whose target lies above the prediction (``u > 0``) weigh 0.9
    and those below 0.1, so the prediction approaches an upper expectile of the targets;
    ``tau = 0.5`` is half the squared error."""
    return jnp.abs(expectile - (u < 0).astype(u.dtype)) * u**2


def hissd_value_error(
    reward: jax.Array, not_done: jax.Array, next_value: jax.Array, value: jax.Array,
    gamma: float, expectile: float,
) -> jax.Array:  # fmt: skip
    """HiSSD Eq. 3 per transition: ``L2_eps(r + gamma (1 - done) Vbar_tot(o_{t+1}) -
    V_tot(o_t))`` (``next_value`` is the EMA net's, without gradient): averaged per sample,
    not reduced to one scalar per batch first as in the authors' code."""
    return expectile_loss(td_target(reward, not_done, next_value, gamma) - value, expectile)


def iql_value_error(target_q: jax.Array, value: jax.Array, expectile: float) -> jax.Array:
    """IQL's value term (Kostrikov et al., 2022, Eq. 5) per sample: ``L2_tau(Q_target(s, a) -
    V(s))``, ``target_q`` the minimum over the target critics (without gradient)."""
    return expectile_loss(target_q - value, expectile)


def twin_critic_error(q: jax.Array, target: jax.Array) -> jax.Array:
    """``sum_j (Q_j(s, a) - sg(y))^2`` over the critics on the leading axis of ``q``
    (``[J, ...] -> [...]``): TD3's clipped double-Q critic loss (Fujimoto et al., 2018,
    Eq. 10, ``y`` with the minimum over the target critics) and IQL's Q loss (Eq. 6, with
    ``y = r + gamma V(s')``) for each of its twin critics."""
    return ((q - jax.lax.stop_gradient(target)) ** 2).sum(0)


def conservative_penalty(q: jax.Array, avail: jax.Array, actions: jax.Array) -> jax.Array:
    """The CQL(H) regulariser (Kumar et al., 2020, Eq. 4) per agent:
    ``logsumexp_a Q(o, a) - Q(o, a_data)`` over the available actions (``avail`` true),
    ``q [..., K, A] -> [..., K]``. It is 0 where one action is available and
    ``log(n)`` where ``n`` available actions share the data action's value."""
    return jax.nn.logsumexp(masked_logits(q, avail), axis=-1) - agent_q_values(q, actions)


# ----------------------------------------------------------------------------- policy terms
def gaussian_log_prob(x: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """Elementwise ``log N(x; mean, exp(log_std)^2)``: the ``log pi(a | s)`` of IQL's
    Gaussian policy (Kostrikov et al., 2022, Eq. 7) per action dimension (sum over the
    dimensions for the density of a diagonal Gaussian)."""
    return -0.5 * ((x - mean) * jnp.exp(-log_std)) ** 2 - log_std - 0.5 * jnp.log(2 * jnp.pi)


def advantage_weight(
    advantage: jax.Array, inverse_temperature: float, max_weight: float
) -> jax.Array:
    """The weight ``min(exp(beta A), max_weight)`` of advantage-weighted regression (IQL,
    Kostrikov et al., 2022, Eq. 7, with ``A = Q - V``), without gradient."""
    return jax.lax.stop_gradient(jnp.minimum(jnp.exp(inverse_temperature * advantage),
                                             max_weight))  # fmt: skip


def iql_actor_error(log_prob: jax.Array, weight: jax.Array) -> jax.Array:
    """IQL's policy term (Kostrikov et al., 2022, Eq. 7) per sample: ``-w log pi(a | s)``,
    ``weight`` from :func:`advantage_weight`."""
    return -(weight * log_prob)


def td3bc_actor_loss(
    q_mean: jax.Array, abs_q_mean: jax.Array, bc: jax.Array, alpha: float
) -> jax.Array:
    """TD3-BC's actor objective (Fujimoto & Gu, 2021, Eqs. 3-4), to minimise:
    ``-lambda mean Q(s, pi(s)) + mean (pi(s) - a)^2`` with ``lambda = alpha / mean |Q|``,
    a constant of the step (no gradient through it; the mean floored at 1e-6).

    The three batch means are the caller's (``q_mean``, ``abs_q_mean`` of ``Q(s, pi(s))``,
    ``bc`` the mean squared error to the data's actions): the paper writes lambda over the
    data's ``Q(s, a)``; the authors' code, followed here, over the policy's."""
    scale = alpha / jnp.maximum(jax.lax.stop_gradient(abs_q_mean), 1e-6)
    return -scale * q_mean + bc


def behaviour_cloning_nll(
    logits: jax.Array, avail: jax.Array, actions: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """The first term of HiSSD Eq. 9 per agent-step, ``-log pi_l(a_t | o_t, c_t, z_t)``
    under the available-action mask, and whether the most likely action is the data's."""
    log_prob, hit = action_log_likelihood(logits, avail, actions)
    return -log_prob, hit


def squared_action_error(
    predicted: jax.Array, action: jax.Array, action_mask: jax.Array
) -> jax.Array:
    """HiSSD Eq. 9's first term for continuous actions, per agent and action dimension:
    ``-log pi_l(a | o, c, z)`` of a fixed-variance (1/2) Gaussian around the deterministic
    action, up to a constant, ``(pi_l(o, c, z) - a)^2``; 0 where ``action_mask`` is 0 (a
    disabled agent's row, action padding), whatever the data hold there."""
    return jnp.where(action_mask > 0, (predicted - action) ** 2, 0.0)


# ------------------------------------------------------------------------ HiSSD's planner
def planner_weight(advantage: jax.Array, alpha: float, w_max: float) -> jax.Array:
    """HiSSD Eq. 6 weight ``min(exp(A / alpha), w_max)``, per sample, without gradient."""
    return jax.lax.stop_gradient(jnp.minimum(jnp.exp(advantage / alpha), w_max))


def hissd_planner_error(
    reward: jax.Array, not_done: jax.Array, next_local_value: jax.Array, value: jax.Array,
    error: jax.Array, gamma: float, alpha: float, w_max: float,
) -> tuple[jax.Array, jax.Array]:  # fmt: skip
    """HiSSD Eq. 6 per transition: ``w * error`` with ``w = min(exp((r + gamma (1 - done)
    Vbar_tot(l_{t+1}) - V_tot(o_t)) / alpha), w_max)`` without gradient (``error`` from
    :func:`entity_prediction_error` or :func:`vector_prediction_error`). Returns
    ``(w * error, w)``."""
    advantage = td_target(reward, not_done, next_local_value, gamma) - value
    weight = planner_weight(advantage, alpha, w_max)
    return weight * error, weight


def entity_prediction_error(
    next_allies: jax.Array,  # [..., K, F] predicted ally units of s'_{t+1}
    next_enemies: jax.Array,  # [..., E, F]
    next_local: jax.Array,  # [..., K, D] predicted l_{t+1}^k
    ally_target: jax.Array,  # [..., K, F] the data's s_{t+1} ally units
    enemy_target: jax.Array,  # [..., E, F]
    local_target: jax.Array,  # [..., K, D] sg(e_bar(o_{t+1}^k))
    ally_exists: jax.Array,  # [..., K]
    enemy_exists: jax.Array,  # [..., E]
    agent_alive: jax.Array,  # [..., K] agents whose local information is predicted
    state_prediction: bool = True,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The bracket of HiSSD Eq. 6 per transition on entity tokens (SMAX),
    ``-log f(s'|c) - log f(l|c)`` as squared errors on one scale, the mean squared error
    per feature: the state term averages over the ``F`` features of every unit that
    exists, the local term over the ``D`` dimensions of every alive agent's ``l``. Returns
    ``(error, state_error, local_error)``; without ``state_prediction`` (the
    no-prediction ablation) the error is the local term alone.

    The paper writes the two log-likelihoods side by side without weights or variances, so
    their balance is left open. Gaussians of one fixed variance per feature give squared
    errors summed over features, which lets the term with more numbers dominate: summed over
    a unit's ``STATE_UNIT_FEATURES`` (10) features and the 64 dimensions of ``l``, the local
    term was ~5.45 and the state term ~0.18 in a small run (~3% of the loss, so the
    no-prediction ablation barely differed from HiSSD). Averaging per feature weighs the
    two predictions alike.
    """
    ally_err = ((next_allies - ally_target) ** 2).mean(-1)
    enemy_err = ((next_enemies - enemy_target) ** 2).mean(-1)
    units = ally_exists.sum(-1) + enemy_exists.sum(-1)
    state_err = (ally_err * ally_exists).sum(-1) + (enemy_err * enemy_exists).sum(-1)
    state_err = state_err / jnp.maximum(units, 1)
    local_err = ((next_local - local_target) ** 2).mean(-1)
    local_err = (local_err * agent_alive).sum(-1) / jnp.maximum(agent_alive.sum(-1), 1)
    error = state_err + local_err if state_prediction else local_err
    return error, state_err, local_err


def vector_prediction_error(
    next_state: jax.Array,  # [..., S] predicted s'_{t+1}
    next_local: jax.Array,  # [..., K, D] predicted l^k_{t+1}
    state_target: jax.Array,  # [..., S] the data's s_{t+1}
    local_target: jax.Array,  # [..., K, D] sg(e_bar(o^k_{t+1}))
    state_scale: jax.Array | float = 1.0,  # [S] each state feature's standard deviation
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The bracket of HiSSD Eq. 6 per transition on a state vector (MaMuJoCo),
    ``||s' - s||^2 + ||l - sg(e_bar(o'))||^2`` as mean squared errors per feature: the
    state term over its ``S`` numbers, each in units of its ``state_scale``, the local term
    over the ``D`` numbers of every agent's ``l`` (:mod:`hissd.methods.hissd_mujoco`).
    Returns ``(error, state_error, local_error)``."""
    state_error = (((next_state - state_target) / state_scale) ** 2).mean(-1)
    local_error = ((next_local - local_target) ** 2).mean((-2, -1))
    return state_error + local_error, state_error, local_error


# ---------------------------------------------------------------------- HiSSD's InfoNCE
def unit_vectors(x: jax.Array) -> jax.Array:
    """``x / |x|`` over the last axis, the norm floored at 1e-8."""
    return x / jnp.maximum(jnp.linalg.norm(x, axis=-1, keepdims=True), 1e-8)


def cosine_similarity(a: jax.Array, b: jax.Array) -> jax.Array:
    """``<a, b> / (|a| |b|)`` over the last axis (norms floored at 1e-8)."""
    return (unit_vectors(a) * unit_vectors(b)).sum(-1)


def info_nce(
    query: jax.Array,  # [Q, D]
    positive: jax.Array,  # [Q, D]
    negatives: jax.Array,  # [M, D]
    temperature: float,
) -> jax.Array:
    """InfoNCE, HiSSD Eq. 8 (van den Oord et al., 2018), reduced to the mean over queries:
    ``-mean log exp(sim(q, k+) / s) / (exp(sim(q, k+) / s) + sum_k- exp(sim(q, k-) / s))``
    with cosine similarities, every query against the same negatives. The ``Q x M``
    similarities are one matrix product of the normalised vectors (broadcast ``[Q, M, D]``
    products were 0.7 s of a 1.8 s MaMuJoCo update at the paper's sizes, ``Q = 128``,
    ``M = 512``, ``D = 256``)."""
    unit = lambda x: x / jnp.maximum(jnp.linalg.norm(x, axis=-1, keepdims=True), 1e-8)
    positive_logit = cosine_similarity(query, positive) / temperature  # [Q]
    negative_logits = unit(query) @ unit(negatives).T / temperature  # [Q, M]
    logits = jnp.concatenate([positive_logit[:, None], negative_logits], axis=1)
    return -(positive_logit - jax.nn.logsumexp(logits, axis=1)).mean()


def positive_partners(key: jax.Array, alive: jax.Array, agent: jax.Array) -> jax.Array:
    """Eq. 8's positives: for each query agent ``agent [n]`` with the alive agents of its
    step ``alive [n, K]``, another alive agent drawn uniformly (the paper: "another agent of
    the same task"), or the agent itself where no other is alive."""
    slots = jnp.arange(alive.shape[-1])
    others = alive & (slots != agent[:, None])
    candidates = jnp.where(others.any(-1, keepdims=True), others, slots == agent[:, None])
    return jax.random.categorical(key, jnp.where(candidates, 0.0, -jnp.inf))


def choose_negatives(
    key: jax.Array, positives: Sequence[jax.Array], task: int, fraction: float
) -> jax.Array:
    """Eq. 8's negatives of task ``task``'s queries: from every other task ``j`` a random
    subset of ``round(fraction * n_j)`` (at least one) of its ``n_j`` positives, so that
    every other task is among the negatives (the half-negative ablation keeps half of
    each); all of them, in task order, at ``fraction = 1``."""
    chosen = []
    for j, (rows, k) in enumerate(zip(positives, jax.random.split(key, len(positives)),
                                      strict=True)):  # fmt: skip
        if j == task:
            continue
        if fraction < 1.0:
            keep = max(1, round(rows.shape[0] * fraction))
            rows = rows[jax.random.permutation(k, rows.shape[0])[:keep]]
        chosen.append(rows)
    return jnp.concatenate(chosen)


def multi_task_info_nce(
    key: jax.Array, queries: Sequence[jax.Array], positives: Sequence[jax.Array],
    temperature: float, negative_fraction: float = 1.0,
) -> jax.Array:  # fmt: skip
    """HiSSD Eq. 8 over the source tasks: the mean over tasks ``i`` of :func:`info_nce` of
    task ``i``'s queries and positives (``[Q_i, D]`` each) against the negatives
    :func:`choose_negatives` draws from the other tasks' positives (``negative_fraction``
    of each; one key per task, split from ``key``). With one task there are no negatives
    and the loss is 0."""
    if len(queries) < 2:
        return jnp.zeros(())
    losses = [
        info_nce(queries[i], positives[i],
                 choose_negatives(k, positives, i, negative_fraction), temperature)
        for i, k in enumerate(jax.random.split(key, len(queries)))
    ]  # fmt: skip
    return jnp.stack(losses).mean()


def stacked_info_nce(queries: jax.Array, positives: jax.Array, temperature: float) -> jax.Array:
    """:func:`multi_task_info_nce` with all of every other task's positives as negatives
    (``negative_fraction`` 1) for tasks of one size, stacked ``[N, Q, D]``: one ``[N, Q, N Q]``
    matrix of similarities, each task's own block left out of its negatives. The same loss
    to float rounding (the order of the terms of each ``logsumexp`` differs) in a few
    operations instead of ``N`` of each; 0 with one task."""
    n, q, _ = queries.shape
    if n < 2:
        return jnp.zeros(())
    positive_logit = cosine_similarity(queries, positives) / temperature  # [N, Q]
    similarity = unit_vectors(queries) @ unit_vectors(positives).reshape(n * q, -1).T / temperature
    own_task = (jnp.arange(n * q) // q)[None, None, :] == jnp.arange(n)[:, None, None]
    logits = jnp.concatenate([positive_logit[..., None],
                              jnp.where(own_task, -jnp.inf, similarity)], -1)  # fmt: skip
    return -(positive_logit - jax.nn.logsumexp(logits, axis=-1)).mean()


def byol_loss(prediction: jax.Array, target: jax.Array) -> jax.Array:
    """BYOL's regression loss (Grill et al., 2020, Eq. 2), the l2-loss ablation of Eq. 8:
    ``mean ||q/|q| - k/|k|||^2 = mean(2 - 2 cos(q, k))`` between the online predictor's
    output ``q`` on the query's projection and the momentum projection ``k``, no negatives."""
    return (2.0 - 2.0 * cosine_similarity(prediction, target)).mean()


# -------------------------------------------------------------------- ODIS's skill discovery
# ODIS (Zhang et al., 2023) discovers discrete skills with a beta-VAE over each agent's
# (state, action): the skill-conditioned action decoder's log-likelihood and a KL to a
# uniform skill prior. The SMAX port (hissd.methods.odis) samples the skill with a
# straight-through Gumbel-softmax, adds a state model's reconstruction of s_{t+1}, and
# keeps every skill in use with a bonus on the entropy of the average skill use instead
# of the per-sample KL. The MaMuJoCo port (hissd.methods.odis_mujoco) is the authors':
# a soft Gumbel-softmax sample, its KL to the uniform prior (uniform_prior_kl), and, in
# the Q-learning phase, the observation skill head's cross-entropy to the encoder's
# labels (skill_label_cross_entropy).
def straight_through_gumbel_softmax(
    logits: jax.Array, noise: jax.Array, temperature: float
) -> jax.Array:
    """A one-hot skill ``[..., Z]`` from ``logits`` and standard Gumbel ``noise`` of the same
    shape, whose gradient is that of ``softmax((logits + noise) / temperature)``
    (Jang et al., 2017, Eq. 2 and its straight-through estimator)."""
    soft = jax.nn.softmax((logits + noise) / temperature)
    hard = jax.nn.one_hot(soft.argmax(-1), logits.shape[-1])
    return soft + jax.lax.stop_gradient(hard - soft)


def gumbel_softmax_log_sample(
    logits: jax.Array, noise: jax.Array, temperature: float
) -> jax.Array:
    """``log y`` of the Gumbel-softmax sample ``y = softmax((logits + noise) / temperature)``
    (Jang et al., 2017, Eq. 2), ``[..., Z]``, with standard Gumbel ``noise`` of the same
    shape: the soft (``hard=False``) sample ODIS's authors feed their decoder, as its log
    so that :func:`uniform_prior_kl` never takes the log of an underflowed 0."""
    return jax.nn.log_softmax((logits + noise) / temperature)


def uniform_prior_kl(log_sample: jax.Array) -> jax.Array:
    """ODIS's prior term (the authors' ``odis_learner.py``, ``kl_seq_skill``) per sample:
    ``mean_z y_z (log y_z - log(1 / Z))`` of a skill sample ``y`` given as its log
    ``[..., Z] -> [...]``, the KL of ``y`` to the uniform distribution over ``Z`` skills
    divided by ``Z`` (their ``.mean()`` runs over the skill axis too). 0 at the uniform
    ``y``, ``log(Z) / Z`` at a one-hot one."""
    z = log_sample.shape[-1]
    return (jnp.exp(log_sample) * (log_sample + jnp.log(z))).mean(-1)


def skill_label_cross_entropy(logits: jax.Array, labels: jax.Array) -> jax.Array:
    """``-log softmax(logits)[label]`` per sample, ``[..., Z]`` logits and ``[...]`` integer
    labels: ODIS's ``dist_loss`` (the authors' ``odis_learner.py``), the observation-based
    skill head's cross-entropy to the state-based encoder's skills."""
    return -jnp.take_along_axis(jax.nn.log_softmax(logits), labels[..., None], -1)[..., 0]


def skill_usage_entropy(use: jax.Array) -> jax.Array:
    """``H(p) = -sum_z p_z log(p_z + 1e-8)`` of the average skill use ``use [Z]`` (ODIS's
    prior term as the port computes it, module comment above); reduces to a scalar."""
    return -(use * jnp.log(use + 1e-8)).sum()


def unit_state_error(predicted: jax.Array, target: jax.Array, exists: jax.Array) -> jax.Array:
    """ODIS's state-model term on entity tokens, per transition: the squared error of each
    unit's predicted next features ``[..., U, F]``, summed over the features and averaged
    over the units that exist (``exists [..., U]``; 0 where none does)."""
    err = ((predicted - target) ** 2).sum(-1) * exists
    return err.sum(-1) / jnp.maximum(exists.sum(-1), 1)


def odis_discovery_loss(
    reconstruction: jax.Array, prediction: jax.Array, skill_entropy: jax.Array, bonus: float
) -> jax.Array:
    """The skill-discovery objective of both ODIS ports (module comment above), to
    minimise: action reconstruction + state prediction - ``bonus`` * skill-use entropy."""
    return reconstruction + prediction - bonus * skill_entropy


# ------------------------------------------------------------------------ returns-to-go
def returns_to_go(reward: jax.Array, filled: jax.Array) -> jax.Array:
    """``R_t = sum_{t' >= t} r_t'`` over the real steps (``filled``) of ``[B, H]`` episodes,
    0 on padding: the return-to-go BC-r conditions on (Chen et al., 2021, Decision
    Transformer, section 3)."""
    r = jnp.where(filled, reward, 0.0)
    return jnp.flip(jnp.cumsum(jnp.flip(r, -1), -1), -1) * filled
