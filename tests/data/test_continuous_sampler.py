"""The MaMuJoCo transition sampler: B real transitions of every task whatever its size,
uniform over its filled steps, features as the evaluator builds them, bootstrapping
through the time limit; datasets of another layout or size are refused in one line."""

import dataclasses

import jax
import numpy as np
import pytest

from hissd.data.errors import LayoutMismatchError, ShapeMismatchError
from hissd.mamujoco.data import ContinuousEpisodeData
from hissd.mamujoco.env import get_mujoco_task, policy_features
from hissd.mamujoco.sampler import TransitionSampler, example_transition_batch


def datasets():
    """A task of one 10-step episode beside one of 8 episodes of 10 or 20 steps (the
    shorter ones padded: their padding must never be drawn)."""
    from conftest import _random_mujoco_dataset

    small = _random_mujoco_dataset("halfcheetah-complete", episodes=1, steps=10)
    spec, long = _random_mujoco_dataset("halfcheetah-back-thigh", episodes=4, steps=20)
    _, short = _random_mujoco_dataset("halfcheetah-back-thigh", episodes=4, steps=10, seed=1)
    return [small, (spec, ContinuousEpisodeData.concatenate([long, short]))]


def transitions(spec, data):
    """Every real transition of a dataset as rows ``(obs features, action, reward,
    next obs features)``, flattened."""
    rows = []
    for n in range(data.num_episodes):
        for t in range(int(data.episode_length[n])):
            rows.append(np.concatenate([
                policy_features(spec, data.obs[n, t]).ravel(), data.actions[n, t].ravel(),
                data.reward[n, t], policy_features(spec, data.obs[n, t + 1]).ravel(),
            ]))  # fmt: skip
    return np.stack(rows)


def test_every_task_gives_b_real_transitions_uniformly():
    parts = datasets()
    sampler = TransitionSampler(parts, batch_per_task=3000)
    assert sampler.sizes == (10, 4 * 20 + 4 * 10)
    batch = jax.jit(sampler.sample_tasks)(sampler.data, jax.random.PRNGKey(0))
    assert batch.obs.shape == (2, 3000, 6, 15) and batch.actions.shape == (2, 3000, 6, 1)
    assert batch.reward.shape == batch.terminated.shape == (2, 3000)
    assert batch.state.shape == batch.next_state.shape == (2, 3000, 17)
    for i, (spec, data) in enumerate(parts):
        np.testing.assert_array_equal(batch.feature_mask[i], spec.feature_mask())
        np.testing.assert_array_equal(batch.action_mask[i], spec.action_mask())
        real = transitions(spec, data)
        drawn = np.concatenate([batch.obs[i].reshape(3000, -1), batch.actions[i].reshape(3000, -1),
                                batch.reward[i][:, None], batch.next_obs[i].reshape(3000, -1)],
                               axis=1)  # fmt: skip
        # each drawn row is one of the task's real transitions (never padding) ...
        distance = np.abs(drawn[:, None] - real[None]).max(-1)
        match = distance.argmin(1)
        assert np.all(distance.min(1) < 1e-5)
        # ... and every one of them is drawn about equally often
        counts = np.bincount(match, minlength=len(real))
        expected = 3000 / len(real)
        assert counts.min() > 0 and np.abs(counts - expected).max() < 5 * np.sqrt(expected)
    # the disabled joint's data actions are the applied ones: 0
    assert np.all(batch.actions[1, :, 0] == 0)


def test_the_time_limit_is_no_termination_so_the_last_step_bootstraps():
    spec, data = datasets()[0]  # one 10-step episode, truncated by the time limit
    sampler = TransitionSampler([(spec, data)], batch_per_task=200)
    batch = sampler.sample_tasks(sampler.data, jax.random.PRNGKey(1))
    assert not np.any(batch.terminated)
    last = np.abs(batch.obs[0] - policy_features(spec, data.obs[0, 9])).max((-1, -2)) < 1e-6
    assert last.any()
    # the truncated step's next observation is the real final one, not padding
    np.testing.assert_allclose(batch.next_obs[0][last], np.broadcast_to(
        policy_features(spec, data.obs[0, 10]), batch.next_obs[0][last].shape))  # fmt: skip
    # a terminated episode says so at its last step only
    flag = data.terminated.copy()
    flag[0, 9] = 1
    ended = dataclasses.replace(data, terminated=flag)
    sampler = TransitionSampler([(spec, ended)], batch_per_task=200)
    batch = sampler.sample_tasks(sampler.data, jax.random.PRNGKey(1))
    np.testing.assert_array_equal(batch.terminated[0], last)


def test_datasets_of_another_layout_or_size_are_refused():
    from hissd.envs import get_map

    parts = datasets()
    with pytest.raises(LayoutMismatchError) as error:  # a SMAX map's episodes
        TransitionSampler([parts[0], (get_map("3m"), parts[1][1])], 4)
    assert "\n" not in str(error.value) and "mamujoco-padded-v1" in str(error.value)
    two_d = dataclasses.replace(parts[1][0], action_dims=(2,) * 6)
    with pytest.raises(ShapeMismatchError) as error:
        TransitionSampler([parts[0], (two_d, parts[1][1])], 4)
    assert "\n" not in str(error.value) and "halfcheetah-back-thigh" in str(error.value)


def test_example_batch_has_the_shapes_of_the_tasks():
    specs = [get_mujoco_task("halfcheetah-complete"), get_mujoco_task("halfcheetah-front-foot")]
    batch = example_transition_batch(specs, batch_per_task=2)
    assert batch.obs.shape == (2, 2, 6, 15) and batch.action_mask[1, 5, 0] == 0


def test_statistics_are_task_balanced_over_the_filled_steps():
    """Rewards set by hand: 0.25 a step on the 10-step task (return 2.5), 1 a step on the
    other's episodes of 20 and 10 steps (returns 20 and 10), so the returns span 2.5 to 20
    and IQL's reward scale is 1000 / 17.5. The feature moments are the mean of the two
    tasks' own (one task has 10 transitions, the other 120), padding never counted; the
    agent id and the padded columns keep mean 0 and standard deviation 1."""
    from hissd.methods.mujoco_common import Normaliser

    (small_spec, small), (spec, big) = datasets()
    small = dataclasses.replace(small, reward=np.full_like(small.reward, 0.25))
    big = dataclasses.replace(big, reward=np.ones_like(big.reward))
    sampler = TransitionSampler([(small_spec, small), (spec, big)], 4)
    stats = jax.jit(sampler.statistics)(sampler.data)
    assert float(stats.return_min) == 2.5 and float(stats.return_max) == 20.0
    scale = Normaliser.from_statistics(stats, 1000.0).reward_scale
    np.testing.assert_allclose(scale, 1000 / 17.5, rtol=1e-6)

    per_task = [transitions(small_spec, small)[:, :90].reshape(-1, 6, 15),
                transitions(spec, big)[:, :90].reshape(-1, 6, 15)]
    assert [len(x) for x in per_task] == [10, 120]
    mean = np.mean([x.mean(0) for x in per_task], 0)
    std = np.sqrt(np.mean([(x**2).mean(0) for x in per_task], 0) - mean**2)
    observed = np.asarray(stats.observed)
    assert observed.sum() == sum(spec.obs_sizes)  # not the id, not the padding
    np.testing.assert_allclose(np.asarray(stats.feature_mean)[observed], mean[observed],
                               rtol=1e-4, atol=1e-5)  # fmt: skip
    np.testing.assert_allclose(np.asarray(stats.feature_std)[observed], std[observed],
                               rtol=1e-3, atol=1e-5)  # fmt: skip
    assert np.all(np.asarray(stats.feature_mean)[~observed] == 0)
    assert np.all(np.asarray(stats.feature_std)[~observed] == 1)
