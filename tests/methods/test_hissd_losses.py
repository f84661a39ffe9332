"""HiSSD's losses against values computed by hand: the per-sample functions the update
sums (Eqs. 3, 6, 8, 9 of the paper)."""

import jax
import jax.numpy as jnp
import numpy as np

from hissd.methods.common import masked_average, masked_sum, momentum_update
from hissd.methods.losses import (
    behaviour_cloning_nll,
    choose_negatives,
    entity_prediction_error,
    expectile_loss,
    info_nce,
    planner_weight,
    positive_partners,
)


def masked_expectile_loss(u, mask, eps):
    """Eq. 3 as the update computes it: the masked sum of the per-sample term over the
    number of real samples."""
    return masked_sum(expectile_loss(u, eps), mask) / mask.sum()


def test_expectile_weights_fall_on_the_right_signs():
    u = jnp.array([2.0, -2.0, 1.0, 5.0])
    mask = jnp.array([True, True, True, False])
    # target above V (u > 0) weighs eps = 0.9, below weighs 1 - eps = 0.1; masked out: 5.0
    expected = (0.9 * 4.0 + 0.1 * 4.0 + 0.9 * 1.0) / 3
    np.testing.assert_allclose(masked_expectile_loss(u, mask, 0.9), expected, rtol=1e-6)
    grad = jax.grad(lambda x: masked_expectile_loss(x, mask, 0.9))(u)
    expected_grad = [2 * 0.9 * 2 / 3, -2 * 0.1 * 2 / 3, 2 * 0.9 / 3, 0.0]
    np.testing.assert_allclose(grad, expected_grad, rtol=1e-6)


def test_planner_weight_is_clipped_and_carries_no_gradient():
    advantage = jnp.array([0.0, 10.0, 1000.0, -20.0])
    w = planner_weight(advantage, alpha=10.0, w_max=100.0)
    np.testing.assert_allclose(w, [1.0, np.e, 100.0, np.exp(-2.0)], rtol=1e-6)
    grad = jax.grad(lambda a: planner_weight(a, 10.0, 100.0).sum())(advantage)
    np.testing.assert_array_equal(grad, np.zeros(4))
    # Eq. 6: the weight multiplies each transition's prediction error; padding is masked
    error = jnp.array([1.0, 2.0, 3.0, 4.0])
    mask = jnp.array([True, True, True, False])
    expected = (1.0 * 1 + np.e * 2 + 100.0 * 3) / 3
    np.testing.assert_allclose(masked_average(w * error, mask), expected, rtol=1e-6)


def test_prediction_error_averages_units_and_agents_that_exist():
    # one transition, 2 ally slots (the second does not exist), 1 enemy, 2 features;
    # local information of width 2 for 2 agents, the second dead
    allies, enemies = jnp.array([[1.0, 1.0], [9.0, 9.0]]), jnp.array([[0.0, 2.0]])
    ally_exists, enemy_exists = jnp.array([True, False]), jnp.array([True])
    agent_alive = jnp.array([True, False])
    next_local, local_target = jnp.array([[3.0, 1.0], [100.0, 0.0]]), jnp.zeros((2, 2))
    local_target = local_target.at[0, 0].set(1.0)
    error, state_err, local_err = entity_prediction_error(
        next_allies=jnp.array([[0.0, 1.0], [0.0, 0.0]]), next_enemies=jnp.array([[0.0, 0.0]]),
        next_local=next_local, ally_target=allies, enemy_target=enemies,
        local_target=local_target, ally_exists=ally_exists, enemy_exists=enemy_exists,
        agent_alive=agent_alive,
    )  # fmt: skip
    # one scale, the mean squared error per feature: state, ally (1^2 + 0^2) / 2 and enemy
    # (0^2 + 2^2) / 2 over the 2 existing units; local, ((3 - 1)^2 + 1^2) / 2 over the one
    # alive agent
    np.testing.assert_allclose(state_err, (0.5 + 2.0) / 2, rtol=1e-6)
    np.testing.assert_allclose(local_err, 2.5, rtol=1e-6)
    np.testing.assert_allclose(error, 1.25 + 2.5, rtol=1e-6)
    local_only, _, _ = entity_prediction_error(
        jnp.zeros((2, 2)), jnp.zeros((1, 2)), next_local, allies, enemies, local_target,
        ally_exists, enemy_exists, agent_alive, state_prediction=False,
    )  # fmt: skip
    np.testing.assert_allclose(local_only, 2.5, rtol=1e-6)  # no-prediction: no state term


def _numpy_info_nce(query, positive, negatives, temperature):
    def unit(x):
        return x / np.linalg.norm(x, axis=-1, keepdims=True)

    q, p, n = unit(query), unit(positive), unit(negatives)
    pos = (q * p).sum(-1) / temperature
    neg = q @ n.T / temperature
    losses = [-(pos[i] - np.log(np.exp(pos[i]) + np.exp(neg[i]).sum())) for i in range(len(q))]
    return float(np.mean(losses))


def test_info_nce_matches_numpy():
    rng = np.random.default_rng(0)
    query, positive = rng.normal(size=(5, 8)), rng.normal(size=(5, 8))
    negatives = rng.normal(size=(7, 8))
    got = info_nce(jnp.asarray(query), jnp.asarray(positive), jnp.asarray(negatives), 0.1)
    np.testing.assert_allclose(got, _numpy_info_nce(query, positive, negatives, 0.1), rtol=1e-5)
    # a query aligned with its positive and opposed to the negatives costs almost nothing
    q = jnp.array([[1.0, 0.0]])
    near_zero = info_nce(q, q, -jnp.ones((3, 2)), 0.1)
    assert float(near_zero) < 1e-3


def test_momentum_update_moves_the_target_by_the_rate():
    online = {"w": jnp.array([1.0, 2.0])}
    target = {"w": jnp.array([0.0, 0.0])}
    moved = momentum_update(online, target, 0.005)
    np.testing.assert_allclose(moved["w"], [0.005, 0.01], rtol=1e-6)
    np.testing.assert_allclose(momentum_update(online, target, 1.0)["w"], online["w"])


def test_behaviour_cloning_masks_unavailable_actions_and_padding():
    logits = jnp.array([[0.0, 0.0, 5.0], [1.0, 2.0, 3.0]])
    avail = jnp.array([[True, True, False], [True, True, True]])
    actions = jnp.array([0, 2])
    nll, hit = behaviour_cloning_nll(logits, avail, actions)
    mask = jnp.array([True, False])  # the second agent-step is padding
    np.testing.assert_allclose(masked_average(nll, mask), np.log(2.0), rtol=1e-6)  # 2 unavailable
    assert float(masked_average(hit, mask)) == 1.0  # argmax over the available: a tie -> index 0


def test_half_the_negatives_keep_every_other_task():
    # three tasks of 8 positives each; row r of task j is [j, r]
    positives = [jnp.stack([jnp.full(8, j), jnp.arange(8)], -1).astype(jnp.float32)
                 for j in range(3)]  # fmt: skip
    choose = jax.jit(lambda key: choose_negatives(key, positives, 0, 0.5))
    subsets = set()
    for seed in range(5):
        negatives = np.asarray(choose(jax.random.PRNGKey(seed)))
        assert len(negatives) == 8  # half of the 16 positives of tasks 1 and 2
        tasks = negatives[:, 0]
        assert (tasks != 0).all()  # never the query's own task
        assert (tasks == 1).sum() == 4 and (tasks == 2).sum() == 4  # half of each other task
        assert len({tuple(row) for row in negatives}) == 8  # no row twice
        subsets.add(tuple(map(tuple, negatives)))
    assert len(subsets) > 1  # a random subset, drawn from the key
    every = choose_negatives(jax.random.PRNGKey(0), positives, 1, 1.0)
    np.testing.assert_array_equal(every, jnp.concatenate([positives[0], positives[2]]))


def test_the_positive_is_another_alive_agent_of_the_same_step():
    alive = jnp.array([[True, True, True], [True, False, False], [False, True, True]])
    agent = jnp.array([0, 0, 2])
    draws = np.stack([positive_partners(jax.random.PRNGKey(i), alive, agent) for i in range(40)])
    assert set(draws[:, 0]) == {1, 2}  # another alive agent, uniformly
    assert set(draws[:, 1]) == {0}  # the only one alive: the agent itself
    assert set(draws[:, 2]) == {1}  # the other alive agent, not the dead agent 0
