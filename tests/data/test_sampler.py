"""The multi-task sampler on a mixed Marine-Hard batch: shapes and masks."""

import functools

import jax
import numpy as np

from hissd.behavior.collect import episodes_to_data
from hissd.behavior.rollout import make_episode_rollout
from hissd.data.sampler import MultiTaskSampler
from hissd.envs import SmaxTask, get_task_set
from hissd.policy import RandomPolicy

EPISODES = 6


@functools.cache
def random_data(name: str):
    task = SmaxTask(name)
    rollout = jax.jit(make_episode_rollout(RandomPolicy(), task, EPISODES))
    return task.spec, episodes_to_data(jax.device_get(rollout(None, jax.random.PRNGKey(0))))


def test_mixed_marine_hard_batch():
    task_set = get_task_set("marine-hard")
    datasets = [random_data(name) for name in task_set.source]
    sampler = MultiTaskSampler(datasets, batch_per_task=4)
    assert sampler.max_agents == 9 and sampler.max_enemies == 10
    longest = max(int(d.episode_length.max()) for _, d in datasets)
    assert sampler.horizon == longest + 1
    batch = sampler.sampler()(sampler.data, jax.random.PRNGKey(1))
    n, b, h, k, e = 3, 4, sampler.horizon, 9, 10
    assert batch.tokens.own.shape[:4] == (n, b, h, k)
    assert batch.tokens.allies.shape[:5] == (n, b, h, k, k - 1)
    assert batch.tokens.enemies.shape[:5] == (n, b, h, k, e)
    assert batch.states.allies.shape[:4] == (n, b, h, k)
    assert batch.avail_actions.shape == (n, b, h, k, 5 + e)
    assert batch.actions.shape == batch.agent_mask.shape == (n, b, h, k)
    assert batch.filled.shape == batch.reward.shape == (n, b, h)
    np.testing.assert_array_equal(batch.task_id, np.repeat(np.arange(3)[:, None], b, 1))

    for i, (spec, data) in enumerate(datasets):
        agents, enemies = spec.num_allies, spec.num_enemies
        # padding agents and enemies are never real
        assert not batch.agent_mask[i, :, :, agents:].any()
        assert not batch.tokens.agent_mask[i, :, :, agents:].any()
        assert batch.tokens.enemy_exists[i, :, :, :enemies].all()
        assert not batch.tokens.enemy_exists[i, :, :, enemies:].any()
        assert not batch.tokens.enemy_mask[i, ..., enemies:].any()
        assert not batch.avail_actions[i, ..., 5 + enemies :].any()
        # the time mask is the episode's filled mask; masked steps carry only stop
        lengths = np.asarray(batch.filled[i]).sum(-1)
        assert set(lengths) <= set(data.episode_length.tolist())
        assert not batch.agent_mask[i][~np.asarray(batch.filled[i])].any()
        assert (np.asarray(batch.actions[i])[~np.asarray(batch.agent_mask[i])] == 4).all()
        # a real agent's action is available to it
        real = np.asarray(batch.agent_mask[i])
        chosen = np.take_along_axis(
            np.asarray(batch.avail_actions[i]), np.asarray(batch.actions[i])[..., None], -1
        )[..., 0]
        assert chosen[real].all()


def test_same_key_same_batch():
    sampler = MultiTaskSampler([random_data("3m")], batch_per_task=3)
    sample = sampler.sampler()
    a = sample(sampler.data, jax.random.PRNGKey(5))
    b = sample(sampler.data, jax.random.PRNGKey(5))
    jax.tree.map(np.testing.assert_array_equal, a, b)


def test_datasets_of_different_lengths_share_the_longest_horizon(random_dataset):
    from hissd.data import EpisodeData

    spec, data = random_dataset("3m")
    lengths = data.episode_length
    short = data.select(lengths < lengths.max())
    short_t = int(short.episode_length.max()) + 1
    # the short episodes stored with a smaller step limit, as SMAC maps have different ones
    stored = EpisodeData(**{k: v[:, :short_t] if v.ndim > 1 else v
                            for k, v in short.arrays().items()})  # fmt: skip
    assert stored.max_len < data.max_len
    sampler = MultiTaskSampler([(spec, stored), (spec, data)], batch_per_task=3)
    assert sampler.horizon == int(lengths.max()) + 1
    batch = sampler.sample(sampler.data, jax.random.PRNGKey(0))
    assert batch.filled.shape == (2, 3, sampler.horizon)
    assert int(batch.filled[0].sum(-1).max()) < short_t  # padded, nothing invented
    assert not batch.agent_mask[0, :, short_t:].any()


def test_per_task_batches_are_the_padded_batch_without_the_padding():
    task_set = get_task_set("marine-hard")
    datasets = [random_data(name) for name in task_set.source]
    sampler = MultiTaskSampler(datasets, batch_per_task=4)
    key = jax.random.PRNGKey(3)
    padded = sampler.sample(sampler.data, key)
    native = jax.jit(sampler.sample_tasks)(sampler.data, key)
    assert len(native) == 3
    for i, ((spec, data), part) in enumerate(zip(datasets, native, strict=True)):
        k, e, h = spec.num_allies, spec.num_enemies, sampler.horizons[i]
        assert h == int(data.episode_length.max()) + 1
        assert part.tokens.own.shape[:4] == (1, 4, h, k)
        assert part.tokens.allies.shape[:5] == (1, 4, h, k, max(k - 1, 1))
        assert part.tokens.enemies.shape[:5] == (1, 4, h, k, e)
        assert part.avail_actions.shape == (1, 4, h, k, 5 + e)
        # the same episodes, the same values where the padded batch is real
        np.testing.assert_array_equal(part.filled[0], padded.filled[i, :, :h])
        assert not padded.filled[i, :, h:].any()
        np.testing.assert_array_equal(part.actions[0], padded.actions[i, :, :h, :k])
        np.testing.assert_array_equal(part.agent_mask[0], padded.agent_mask[i, :, :h, :k])
        enemies = padded.tokens.enemies[i, :, :h, :k, :e]
        np.testing.assert_array_equal(part.tokens.enemies[0], enemies)
        np.testing.assert_array_equal(part.avail_actions[0],
                                      padded.avail_actions[i, :, :h, :k, : 5 + e])  # fmt: skip
        np.testing.assert_array_equal(part.states.enemies[0], padded.states.enemies[i, :, :h, :e])
        np.testing.assert_array_equal(part.task_id, np.full((1, 4), i))
