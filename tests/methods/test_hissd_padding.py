"""A HiSSD update at each task's own sizes equals the update on the set-padded batch:
padding (agents, entities, steps) is masked everywhere."""

import jax
import numpy as np
import pytest

from hissd.methods.hissd import Hissd, HissdConfig

# one worker compiles the shared HiSSD update once (conftest._tiny_hissd), with
# tests/methods/test_task_weighting.py's HiSSD case
pytestmark = pytest.mark.xdist_group("hissd-updates")


def split_tasks(batch):
    """``[N, ...]`` padded batch -> N one-task batches, still padded to the set's sizes."""
    return tuple(jax.tree.map(lambda x, i=i: x[i : i + 1], batch) for i in range(batch.num_tasks))


def test_native_and_padded_updates_agree_with_and_without_remat():
    """Three updates of one state on one batch: at the tasks' own sizes and padded to the
    set's (remat, the default), and at their own sizes without remat; they agree."""
    from conftest import _asymmetric_batches, _tiny_hissd, _tiny_hissd_first_update

    sampler, _ = _asymmetric_batches()
    state, native, _, native_metrics = _tiny_hissd_first_update()
    key = jax.random.PRNGKey(0)  # the key that drew the native batch: the same episodes
    padded = split_tasks(sampler.sample(sampler.data, key))
    _, update = _tiny_hissd()
    _, padded_metrics = update(state, padded, key)
    _, no_remat_metrics = _tiny_hissd(remat=False)[1](state, native, key)
    # the contrastive term draws each query's positive partner over the agent slots,
    # which padding adds to
    for name in ("value_loss", "planner_loss", "bc_loss", "action_accuracy", "state_error",
                 "local_error", "planner_weight"):  # fmt: skip
        np.testing.assert_allclose(native_metrics[name], padded_metrics[name], rtol=2e-4,
                                   err_msg=name)  # fmt: skip
    for name in native_metrics:  # remat recomputes, it does not change the update
        np.testing.assert_allclose(no_remat_metrics[name], native_metrics[name], rtol=1e-5,
                                   atol=1e-6, err_msg=name)  # fmt: skip


def test_microbatched_update_equals_the_whole_batch_update():
    from conftest import _tiny_hissd, _tiny_hissd_first_update

    state, batches, state_1, metrics_1 = _tiny_hissd_first_update()
    state_2, metrics_2 = _tiny_hissd(microbatches=2)[1](state, batches, jax.random.PRNGKey(0))
    for name in metrics_1:
        np.testing.assert_allclose(metrics_1[name], metrics_2[name], rtol=1e-4, atol=1e-6,
                                   err_msg=name)  # fmt: skip
    # Adam's first step moves every parameter by lr (1e-4) times the sign of its gradient,
    # so a wrong gradient shows as a 2e-4 difference; parameters whose gradient is zero up
    # to float noise (biases before a softmax) move by less than lr either way
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=0, atol=1e-4),
                 (state_1.value, state_1.planner, state_1.controller),
                 (state_2.value, state_2.planner, state_2.controller))  # fmt: skip


def test_microbatches_must_divide_the_episodes(random_dataset):
    from hissd.config import ConfigError
    from hissd.data.sampler import MultiTaskSampler

    sampler = MultiTaskSampler([random_dataset("3m")], 3)
    batches = sampler.sample_tasks(sampler.data, jax.random.PRNGKey(0))
    method = Hissd(HissdConfig(dim=16, mlp_dim=32, contrastive_samples=8, microbatches=2))
    state = jax.eval_shape(method.init, jax.random.PRNGKey(0), batches)
    with pytest.raises(ConfigError, match="microbatches"):  # raised while tracing
        jax.eval_shape(method.update, state, batches, jax.random.PRNGKey(0))
