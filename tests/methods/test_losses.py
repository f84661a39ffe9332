"""Every term of hissd.methods.losses against numbers worked out by hand (the arithmetic in
a comment beside each), with its masks and edge cases. HiSSD's SMAX-only terms (the
planner weight, the entity prediction error, InfoNCE's pairs) are checked in
tests/methods/test_hissd_losses.py."""

import jax
import jax.numpy as jnp
import numpy as np

from hissd.methods import losses as L

E = np.e


def close(got, expected, **kw):
    np.testing.assert_allclose(np.asarray(got), expected, rtol=kw.pop("rtol", 1e-6), **kw)


# --------------------------------------------------------------------- TD and value terms
def test_td_target_bootstraps_only_where_not_done():
    # 1 + 0.5 * 1 * 10 = 6; 2 + 0.5 * 0 * 10 = 2 (terminal)
    got = L.td_target(jnp.array([1.0, 2.0]), jnp.array([1.0, 0.0]), jnp.array([10.0, 10.0]), 0.5)
    close(got, [6.0, 2.0])


def test_expectile_weighs_targets_above_by_tau_and_below_by_one_minus_tau():
    u = jnp.array([2.0, -2.0, 0.0])
    # 0.9 * 2^2 = 3.6; (1 - 0.9) * (-2)^2 = 0.4; 0 at u = 0
    close(L.expectile_loss(u, 0.9), [3.6, 0.4, 0.0])
    # the gradient 2 |tau - 1(u < 0)| u: 2 * 0.9 * 2 = 3.6, 2 * 0.1 * -2 = -0.4
    close(jax.grad(lambda x: L.expectile_loss(x, 0.9).sum())(u), [3.6, -0.4, 0.0])


def test_expectile_at_one_half_is_half_the_squared_error():
    u = jnp.array([3.0, -1.5, 0.25])
    # 0.5 * [9, 2.25, 0.0625]
    close(L.expectile_loss(u, 0.5), [4.5, 1.125, 0.03125])
    close(L.expectile_loss(u, 0.5), 0.5 * np.asarray(u) ** 2)


def test_expectile_at_one_ignores_targets_below():
    # tau = 1: |1 - 1| = 0 below, 1 * 4 = 4 above
    close(L.expectile_loss(jnp.array([-2.0, 2.0]), 1.0), [0.0, 4.0])


def test_hissd_value_error_is_the_expectile_of_the_td_error():
    # u = 1 + 0.5 * 4 - 1 = 2 (weight eps = 0.9); u = 0 + 0 - 1 = -1 (weight 0.1)
    got = L.hissd_value_error(jnp.array([1.0, 0.0]), jnp.array([1.0, 0.0]),
                              jnp.array([4.0, 10.0]), jnp.array([1.0, 1.0]), gamma=0.5,
                              expectile=0.9)  # fmt: skip
    close(got, [0.9 * 4.0, 0.1 * 1.0])


def test_iql_value_error_regresses_v_onto_an_expectile_of_q():
    target_q, v = jnp.array([3.0, 1.0]), jnp.array([1.0, 2.0])
    # u = Q - V = [2, -1]: 0.7 * 4 = 2.8, 0.3 * 1 = 0.3
    close(L.iql_value_error(target_q, v, 0.7), [2.8, 0.3])
    # d/dV = -2 w u: -2 * 0.7 * 2 = -2.8, -2 * 0.3 * -1 = 0.6
    close(jax.grad(lambda x: L.iql_value_error(target_q, x, 0.7).sum())(v), [-2.8, 0.6])


def test_twin_critic_error_sums_both_critics_and_holds_the_target():
    q = jnp.array([[1.0, 2.0], [3.0, 0.0]])  # [critic, sample]
    target = jnp.array([2.0, 2.0])
    # sample 0: (1 - 2)^2 + (3 - 2)^2 = 2; sample 1: (2 - 2)^2 + (0 - 2)^2 = 4
    close(L.twin_critic_error(q, target), [2.0, 4.0])
    # no gradient reaches the target; d/dQ = 2 (Q - y)
    close(jax.grad(lambda y: L.twin_critic_error(q, y).sum())(target), [0.0, 0.0])
    close(jax.grad(lambda x: L.twin_critic_error(x, target).sum())(q), [[-2.0, 0.0], [2.0, -4.0]])


def test_conservative_penalty_is_logsumexp_minus_the_data_action():
    q = jnp.array([[1.0, 2.0, 3.0], [0.0, 0.0, 5.0]])  # two agents, three actions
    avail = jnp.array([[True, True, True], [True, True, False]])
    actions = jnp.array([2, 0])
    got = L.conservative_penalty(q, avail, actions)
    # agent 0: log(e^1 + e^2 + e^3) - 3 = log(1 + e^-1 + e^-2) = log(1.503215) = 0.407606
    # agent 1: the unavailable 5 is out, log(e^0 + e^0) - 0 = log 2 = 0.693147
    close(got, [np.log(1 + 1 / E + 1 / E**2), np.log(2.0)])
    close(got, [0.407606, 0.693147], rtol=1e-5)
    # the gradient: softmax over the available actions minus the data action's one-hot
    grad = jax.grad(lambda x: L.conservative_penalty(x, avail, actions).sum())(q)
    close(grad[1], [0.5 - 1.0, 0.5, 0.0])


def test_conservative_penalty_is_zero_with_one_available_action():
    # logsumexp over {a} = Q(a): log e^7 - 7 = 0, whatever the masked-out values
    got = L.conservative_penalty(jnp.array([[7.0, 100.0]]), jnp.array([[True, False]]),
                                 jnp.array([0]))  # fmt: skip
    close(got, [0.0], atol=1e-6)


# ----------------------------------------------------------------------------- policy terms
def test_gaussian_log_prob_by_hand():
    half_log_2pi = 0.5 * np.log(2 * np.pi)  # 0.918939
    x, mean = jnp.array([0.0, 1.0, 2.0]), jnp.zeros(3)
    log_std = jnp.array([0.0, 0.0, np.log(2.0)])
    # x = mean: -0 - 0 - 0.918939; x = 1, std 1: -0.5 - 0.918939 = -1.418939;
    # x = 2, std 2: -0.5 * (2 / 2)^2 - log 2 - 0.918939 = -2.112086
    close(L.gaussian_log_prob(x, mean, log_std),
          [-half_log_2pi, -0.5 - half_log_2pi, -0.5 - np.log(2.0) - half_log_2pi])  # fmt: skip
    close(L.gaussian_log_prob(x, mean, log_std), [-0.918939, -1.418939, -2.112086], rtol=1e-5)


def test_advantage_weight_is_clipped_and_carries_no_gradient():
    advantage = jnp.array([0.0, 1.0, 10.0, -1.0])
    # exp(3 * [0, 1, 10, -1]) = [1, e^3 = 20.085537, e^30 -> 100, e^-3 = 0.049787]
    w = L.advantage_weight(advantage, 3.0, 100.0)
    close(w, [1.0, E**3, 100.0, E**-3])
    close(jax.grad(lambda a: L.advantage_weight(a, 3.0, 100.0).sum())(advantage), np.zeros(4))


def test_iql_actor_error_is_the_weighted_negative_log_likelihood():
    log_prob, weight = jnp.array([-1.0, -2.0]), jnp.array([2.0, 0.5])
    # -(2 * -1) = 2; -(0.5 * -2) = 1
    close(L.iql_actor_error(log_prob, weight), [2.0, 1.0])
    close(jax.grad(lambda lp: L.iql_actor_error(lp, weight).sum())(log_prob), [-2.0, -0.5])


def test_td3bc_actor_loss_normalises_q_by_its_mean_magnitude():
    # lambda = 2.5 / 4 = 0.625: -0.625 * 2 + 0.5 = -0.75
    close(L.td3bc_actor_loss(jnp.array(2.0), jnp.array(4.0), jnp.array(0.5), 2.5), -0.75)
    # Q ten times larger: lambda ten times smaller, the same loss
    close(L.td3bc_actor_loss(jnp.array(20.0), jnp.array(40.0), jnp.array(0.5), 2.5), -0.75)
    # d/dq_mean = -lambda = -0.625; no gradient through lambda; d/dbc = 1
    grads = jax.grad(lambda *a: L.td3bc_actor_loss(*a, 2.5), argnums=(0, 1, 2))(
        jnp.array(2.0), jnp.array(4.0), jnp.array(0.5))  # fmt: skip
    close(grads, [-0.625, 0.0, 1.0])


def test_td3bc_actor_loss_floors_a_zero_q_magnitude():
    # mean |Q| = 0 is floored at 1e-6: lambda = 2.5e6, -2.5e6 * 1e-6 + 0.25 = -2.25
    close(L.td3bc_actor_loss(jnp.array(1e-6), jnp.array(0.0), jnp.array(0.25), 2.5), -2.25,
          rtol=1e-5)  # fmt: skip


def test_squared_action_error_leaves_out_the_masked_dimensions():
    # (0.5 - 0)^2 = 0.25; the masked dimension is 0 whatever its data (here 1.0)
    got = L.squared_action_error(jnp.array([0.5, 0.2]), jnp.array([0.0, 1.0]),
                                 jnp.array([1.0, 0.0]))  # fmt: skip
    close(got, [0.25, 0.0])
    everything_masked = L.squared_action_error(jnp.ones(3), -jnp.ones(3), jnp.zeros(3))
    close(everything_masked, np.zeros(3))


# ------------------------------------------------------------------------ HiSSD's planner
def test_hissd_planner_error_weighs_by_the_clipped_advantage_without_gradient():
    # A = 1 + 0.9 * 10 - 1 = 9: w = exp(9 / 10); A = 1 + 0.9 * 1000 - 1 = 900: w = w_max
    reward, not_done, value = jnp.ones(2), jnp.ones(2), jnp.ones(2)
    local_value, error = jnp.array([10.0, 1000.0]), jnp.array([3.0, 3.0])
    weighted, weight = L.hissd_planner_error(reward, not_done, local_value, value, error,
                                             gamma=0.9, alpha=10.0, w_max=100.0)  # fmt: skip
    close(weight, [np.exp(0.9), 100.0])
    close(weighted, [3 * np.exp(0.9), 300.0])
    # a terminal transition does not bootstrap: A = 1 - 1 = 0, w = exp(0) = 1
    _, terminal = L.hissd_planner_error(reward, jnp.zeros(2), local_value, value, error,
                                        0.9, 10.0, 100.0)  # fmt: skip
    close(terminal, [1.0, 1.0])
    # the weight is a constant of the step: the gradient reaches the error only
    grad = jax.grad(lambda v, e: L.hissd_planner_error(reward, not_done, v, value, e, 0.9,
                                                       10.0, 100.0)[0].sum(),
                    argnums=(0, 1))  # fmt: skip
    d_value, d_error = grad(local_value, error)
    close(d_value, [0.0, 0.0])
    close(d_error, [np.exp(0.9), 100.0])


def test_vector_prediction_error_averages_each_prediction_per_feature():
    next_state, state = jnp.array([1.0, 2.0]), jnp.zeros(2)  # (1 + 4) / 2 = 2.5
    local, target = jnp.array([[1.0, 1.0], [0.0, 2.0]]), jnp.zeros((2, 2))  # (1+1+0+4)/4 = 1.5
    error, state_error, local_error = L.vector_prediction_error(next_state, local, state, target)
    close([error, state_error, local_error], [4.0, 2.5, 1.5])
    # each state feature in units of its scale: (1 / 1)^2 and (2 / 2)^2 average to 1
    error, state_error, _ = L.vector_prediction_error(next_state, local, state, target,
                                                      jnp.array([1.0, 2.0]))  # fmt: skip
    close([error, state_error], [2.5, 1.0])


def test_entity_prediction_error_is_zero_where_nothing_exists():
    # no unit exists, no agent is alive: both averages divide 0 by the floor 1
    error, state_err, local_err = L.entity_prediction_error(
        jnp.ones((2, 3)), jnp.ones((1, 3)), jnp.ones((2, 4)), jnp.zeros((2, 3)),
        jnp.zeros((1, 3)), jnp.zeros((2, 4)), jnp.zeros(2, bool), jnp.zeros(1, bool),
        jnp.zeros(2, bool),
    )  # fmt: skip
    close([error, state_err, local_err], [0.0, 0.0, 0.0])


# ---------------------------------------------------------------------- HiSSD's InfoNCE
def test_cosine_similarity_by_hand():
    a = jnp.array([[1.0, 0.0], [3.0, 4.0], [0.0, 0.0]])
    b = jnp.array([[1.0, 1.0], [6.0, 8.0], [1.0, 0.0]])
    # 1 / sqrt(2) = 0.707107; parallel: 1; a zero vector (norm floored): 0
    close(L.cosine_similarity(a, b), [1 / np.sqrt(2), 1.0, 0.0])


def test_info_nce_by_hand():
    # sim(q, k+) = 1, sim(q, k-) = 0 at temperature 1: -log(e / (e + 1)) = log(1 + 1/e)
    q, positive, negatives = jnp.array([[2.0, 0.0]]), jnp.array([[1.0, 0.0]]), jnp.eye(2)[1:]
    close(L.info_nce(q, positive, negatives, 1.0), np.log1p(1 / E))  # 0.313262
    # two orthogonal negatives: -log(e / (e + 2)) = log(1 + 2/e) = log(1.735759) = 0.551444
    two = jnp.array([[0.0, 1.0], [0.0, -3.0]])
    close(L.info_nce(q, positive, two, 1.0), 0.551444, rtol=1e-5)
    # a huge temperature makes every logit 0: log(1 + M) = log 3
    close(L.info_nce(q, positive, two, 1e6), np.log(3.0), rtol=1e-5)
    # the mean over queries: the second query's positive is orthogonal, its negative
    # parallel, -log(e^0 / (e^0 + e^1)) = log(1 + e) = 1.313262; mean (0.313262 + 1.313262) / 2
    queries, positives = jnp.array([[1.0, 0.0], [0.0, 1.0]]), jnp.array([[1.0, 0.0], [1.0, 0.0]])
    close(L.info_nce(queries, positives, jnp.array([[0.0, 1.0]]), 1.0),
          (np.log1p(1 / E) + np.log1p(E)) / 2)  # fmt: skip


def test_multi_task_info_nce_averages_the_tasks_and_is_zero_for_one_task():
    # task 0's query [1, 0] has positive [1, 0] and, as negative, task 1's positive [0, 1]
    # (and the other way round): log(1 + 1/e) each, so their mean too
    queries = [jnp.array([[1.0, 0.0]]), jnp.array([[0.0, 1.0]])]
    positives = [jnp.array([[1.0, 0.0]]), jnp.array([[0.0, 1.0]])]
    key = jax.random.PRNGKey(0)
    close(L.multi_task_info_nce(key, queries, positives, 1.0), np.log1p(1 / E))
    # task 1's positive turned to [1, 1]: task 0's negative is then at cos 45 = 0.707107,
    # -log(e^1 / (e^1 + e^0.707107)) = log(1 + e^-0.292893) = log(1.746085) = 0.557386;
    # task 1's query [0, 1] has its positive at 0.707107 and its negative [1, 0] at 0,
    # log(1 + e^-0.707107) = log(1.493069) = 0.400834; the mean of the two
    turned = [positives[0], jnp.array([[1.0, 1.0]])]
    close(L.multi_task_info_nce(key, queries, turned, 1.0), (0.557386 + 0.400834) / 2,
          rtol=1e-5)  # fmt: skip
    # one source task: no negatives, no loss
    close(L.multi_task_info_nce(key, queries[:1], positives[:1], 1.0), 0.0)


def test_byol_loss_is_two_minus_twice_the_cosine():
    # orthogonal: 2 - 0 = 2; the same direction: 2 - 2 = 0; mean (2 + 0) / 2 = 1
    close(L.byol_loss(jnp.array([[1.0, 0.0], [5.0, 0.0]]), jnp.array([[0.0, 1.0], [1.0, 0.0]])),
          1.0)  # fmt: skip
    # opposite: 2 + 2 = 4
    close(L.byol_loss(jnp.array([[1.0, 1.0]]), jnp.array([[-2.0, -2.0]])), 4.0)


# -------------------------------------------------------------------- ODIS's skill discovery
def test_straight_through_gumbel_softmax_is_one_hot_with_the_softmax_gradient():
    logits, noise = jnp.array([0.0, 1.0, 0.0]), jnp.array([0.0, 0.0, 2.0])
    # logits + noise = [0, 1, 2]: the third skill, one-hot in the forward pass
    close(L.straight_through_gumbel_softmax(logits, noise, 1.0), [0.0, 0.0, 1.0], atol=1e-7)
    # backward: softmax([0, 1, 2] / 0.5)'s Jacobian, d(p . w) / dl = p (w - p . w) / T
    w = jnp.array([1.0, 2.0, 3.0])
    got = jax.grad(lambda x: (L.straight_through_gumbel_softmax(x, noise, 0.5) * w).sum())(logits)
    p = np.exp(np.array([0.0, 2.0, 4.0]))
    p = p / p.sum()  # [0.015876, 0.117310, 0.866813]
    close(got, p * (np.asarray(w) - p @ np.asarray(w)) / 0.5, rtol=1e-5)


def test_skill_usage_entropy_by_hand():
    # uniform over 3 skills: log 3 = 1.098612; two of three: log 2; one skill: 0
    close(L.skill_usage_entropy(jnp.full(3, 1 / 3)), np.log(3.0))
    close(L.skill_usage_entropy(jnp.array([0.5, 0.5, 0.0])), np.log(2.0))
    close(L.skill_usage_entropy(jnp.array([1.0, 0.0, 0.0])), 0.0, atol=1e-7)


def test_unit_state_error_sums_features_and_averages_existing_units():
    predicted = jnp.array([[1.0, 1.0], [0.0, 0.0], [5.0, 5.0]])
    exists = jnp.array([True, True, False])
    # per unit 1 + 1 = 2, 0, (the third does not exist); (2 + 0) / 2 = 1
    close(L.unit_state_error(predicted, jnp.zeros((3, 2)), exists), 1.0)
    # no unit exists: 0 / max(0, 1) = 0
    close(L.unit_state_error(predicted, jnp.zeros((3, 2)), jnp.zeros(3, bool)), 0.0)


def test_odis_discovery_loss_subtracts_the_entropy_bonus():
    # 1 + 2 - 0.01 * 1.5 = 2.985
    close(L.odis_discovery_loss(jnp.array(1.0), jnp.array(2.0), jnp.array(1.5), 0.01), 2.985)


# ------------------------------------------------------------------------ returns-to-go
def test_returns_to_go_sum_the_real_rewards_ahead():
    reward = jnp.array([[1.0, 2.0, 3.0, 4.0], [5.0, 1.0, 7.0, 7.0]])
    filled = jnp.array([[True, True, True, False], [True, True, False, False]])
    # episode 0: [1 + 2 + 3, 2 + 3, 3, padding 0] (its padded reward 4 left out);
    # episode 1: [5 + 1, 1, 0, 0]
    close(L.returns_to_go(reward, filled), [[6.0, 5.0, 3.0, 0.0], [6.0, 1.0, 0.0, 0.0]])
    # all padding: all 0
    close(L.returns_to_go(reward, jnp.zeros_like(filled)), np.zeros((2, 4)))
