"""Every task weighs the same in every method's loss (the paper's Eqs. 3, 6, 9 are sums over
tasks of per-task expectations): the helper against a hand computation, and each method's
deterministic loss terms unchanged when one task's batch is duplicated."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hissd.methods import build
from hissd.methods.common import masked_sum, task_mean, task_weights


def test_task_mean_is_the_mean_of_each_tasks_masked_mean():
    small = jnp.array([1.0, 2.0, 3.0, 50.0])  # 3 real samples, mean 2
    small_mask = jnp.array([True, True, True, False])
    large = jnp.concatenate([jnp.full(97, 10.0), jnp.full(3, -99.0)])  # 97 real, mean 10
    large_mask = jnp.arange(100) < 97
    empty, empty_mask = jnp.ones(5), jnp.zeros(5, bool)  # no real sample: left out
    got = task_mean([small, large, empty], [small_mask, large_mask, empty_mask])
    np.testing.assert_allclose(got, (2.0 + 10.0) / 2, rtol=1e-6)  # pooled would be 9.76
    np.testing.assert_allclose(
        task_weights([small_mask, large_mask, empty_mask]), [1 / 6, 1 / 194, 0.0], rtol=1e-6
    )
    # weights from the whole batch: slice sums add up to the whole-batch mean
    w_small, w_large = task_weights([small_mask, large_mask])
    sliced = sum(w_small * masked_sum(small[i : i + 2], small_mask[i : i + 2]) for i in (0, 2))
    sliced += sum(w_large * masked_sum(large[i : i + 50], large_mask[i : i + 50]) for i in (0, 50))
    np.testing.assert_allclose(sliced, 6.0, rtol=1e-6)


def first_task_twice(batches, copies_real: bool):
    """Task 0's first half of episodes twice over (``[e1, e2, e1, e2]``), the copies real or
    masked out as padding, the other tasks as they are: the same shapes either way, so one
    compiled update serves both (and :func:`_tiny_hissd`'s, shared with the padding tests)."""
    first = batches[0]
    half = first.filled.shape[1] // 2
    doubled = jax.tree.map(lambda x: jnp.concatenate([x[:, :half], x[:, :half]], axis=1), first)
    if not copies_real:
        real = (jnp.arange(2 * half) < half)[None, :, None]
        doubled = doubled.replace(filled=doubled.filled & real,
                                  agent_mask=doubled.agent_mask & real[..., None])  # fmt: skip
    return (doubled, *batches[1:])


# the terms that do not depend on random draws (HiSSD's InfoNCE and ODIS's Gumbel noise
# in skill discovery draw samples whose number depends on the batch shape)
DETERMINISTIC = {
    "hissd": (
        "value_loss", "planner_loss", "bc_loss", "state_error", "local_error",
        "planner_weight", "action_accuracy",
    ),
    "bc-t": ("bc_loss", "action_accuracy"),
    "updet-m": ("td_loss", "cql"),
    "odis": ("td_loss", "cql", "bc_loss", "action_accuracy"),  # the Q-learning phase
}


@pytest.mark.parametrize("name", [
    pytest.param(name, marks=pytest.mark.xdist_group("hissd-updates")) if name == "hissd"
    else name for name in sorted(DETERMINISTIC)
])  # fmt: skip
def test_duplicating_one_tasks_batch_does_not_change_the_loss(name):
    """Task 0's episodes counted once (copies masked) or twice (copies real): a per-task
    mean does not change, a mean pooled over agent-steps would (task 0's share doubles)."""
    from conftest import _asymmetric_batches, _tiny_hissd, _tiny_hissd_first_update

    key = jax.random.PRNGKey(0)
    if name == "hissd":  # the tiny preset's HiSSD, compiled once with the padding tests
        method, update = _tiny_hissd()
        assert method.config == build("hissd", "tiny")[0].config
        state, batches, _, _ = _tiny_hissd_first_update()
    else:
        _, batches = _asymmetric_batches()
        method, _ = build(name, "tiny")
        state = jax.jit(method.init)(key, batches)
        if name == "odis":
            state = state.replace(step=jnp.asarray(method.config.pretrain_updates, jnp.int32))
        update = jax.jit(method.update)
    _, once = update(state, first_task_twice(batches, copies_real=False), key)
    _, twice = update(state, first_task_twice(batches, copies_real=True), key)
    for term in DETERMINISTIC[name]:
        np.testing.assert_allclose(once[term], twice[term], rtol=1e-4, atol=1e-6, err_msg=term)
