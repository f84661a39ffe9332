"""A HiSSD update at each task's own sizes equals the update on the set-padded batch:
padding (agents, entities, steps) is masked everywhere."""

import jax
import numpy as np
import pytest

from hissd.methods.hissd import Hissd, HissdConfig


def split_tasks(batch):
    """``[N, ...]`` padded batch -> N one-task batches, still padded to the set's sizes."""
    return tuple(jax.tree.map(lambda x, i=i: x[i : i + 1], batch) for i in range(batch.num_tasks))


@pytest.mark.parametrize("remat", [True, False])
def test_native_and_padded_updates_agree(random_dataset, remat):
    from hissd.data.sampler import MultiTaskSampler

    datasets = [random_dataset("3m"), random_dataset("5m_vs_6m")]
    sampler = MultiTaskSampler(datasets, batch_per_task=3)
    key = jax.random.PRNGKey(0)
    native = sampler.sample_tasks(sampler.data, key)
    padded = split_tasks(sampler.sample(sampler.data, key))
    method = Hissd(HissdConfig(dim=16, mlp_dim=32, contrastive_samples=8, remat=remat))
    state = method.init(key, native)
    update = jax.jit(method.update)
    _, native_metrics = update(state, native, key)
    _, padded_metrics = update(state, padded, key)
    # the contrastive term draws its agent-steps by flat index, which padding shifts
    for name in ("value_loss", "planner_loss", "bc_loss", "action_accuracy", "state_error",
                 "local_error", "planner_weight"):  # fmt: skip
        np.testing.assert_allclose(native_metrics[name], padded_metrics[name], rtol=2e-4,
                                   err_msg=name)  # fmt: skip
