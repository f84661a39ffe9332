"""The multi-task sampler on a mixed Marine-Hard batch: shapes and masks."""

import functools

import jax
import numpy as np
import pytest

from hissd.behavior.collect import episodes_to_data
from hissd.data.sampler import MultiTaskSampler
from hissd.envs import SmaxTask, get_task_set
from hissd.policy import RandomPolicy
from hissd.rollout import make_episode_rollout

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


# --------------------------------------------------------------------------- length buckets


def episodes(spec, lengths, steps: int = 101, seed: int = 0):
    """Random episodes of ``spec`` with the given lengths, zero-padded to ``steps``."""
    from hissd.data import EpisodeData

    rng = np.random.default_rng(seed)
    lengths = np.asarray(lengths)
    n, k = len(lengths), spec.num_allies
    t = np.arange(steps)[None, :]
    inside, seen = t < lengths[:, None], (t <= lengths[:, None]).astype(np.float32)
    reward = (rng.uniform(0, 1, (n, steps)) * inside).astype(np.float32)
    return spec, EpisodeData(
        obs=rng.uniform(0, 1, (n, steps, k, spec.obs_size)) * seen[..., None, None],
        state=rng.uniform(0, 1, (n, steps, spec.state_size)) * seen[..., None],
        actions=rng.integers(0, spec.num_actions, (n, steps, k, 1)) * inside[..., None, None],
        avail_actions=np.ones((n, steps, k, spec.num_actions), np.int32),
        reward=reward[..., None], terminated=np.zeros((n, steps, 1), np.uint8),
        filled=inside[..., None], won=np.zeros(n, bool), episode_return=reward.sum(1),
        episode_length=lengths,
    )  # fmt: skip


@functools.cache
def long_tail_sampler(buckets: int = 4, tasks: int = 2):
    """Short battles, 3m's with a rare time-limit episode (and 5m_vs_6m's)."""
    from hissd.envs import get_map

    lengths = np.r_[np.arange(4, 12), 60]
    datasets = [episodes(get_map("3m"), lengths, 61), episodes(get_map("5m_vs_6m"), [5, 9, 7])]
    return MultiTaskSampler(datasets[:tasks], batch_per_task=2, buckets=buckets)


def test_bucket_horizons_follow_the_length_distribution():
    from hissd.data.sampler import bucket_horizons

    lengths = [np.r_[np.full(98, 20), 100, 100], np.full(50, 30)]
    buckets = bucket_horizons(lengths, (101, 31), batch_per_task=4, max_buckets=4)
    assert 1 < len(buckets) <= 4 and buckets[-1] == (101, 31)
    assert buckets[0] == (21, 31)  # a batch without the long episodes needs 21 steps
    assert all((np.diff(np.asarray(buckets), axis=0) > 0).any(1))
    assert (np.diff(np.asarray(buckets), axis=0) >= 0).all()
    assert bucket_horizons(lengths, (101, 31), 4, max_buckets=1) == ((101, 31),)
    # every episode equally long: nothing to gain from a second bucket
    assert bucket_horizons([np.full(9, 20)], (21,), 4, max_buckets=4) == ((21,),)
    assert long_tail_sampler(1).bucket_sizes == (long_tail_sampler(1).horizons,)
    assert long_tail_sampler().bucket_sizes[-1] == long_tail_sampler().horizons
    assert long_tail_sampler().bucket_sizes in long_tail_sampler().signature


def test_bucketed_batches_are_the_drawn_episodes_cut_to_the_right_bucket():
    import jax.numpy as jnp

    sampler = long_tail_sampler()
    full = sampler.horizons
    assert len(sampler.bucket_sizes) > 1

    def report(state, batches, key):  # the batches padded back to the full horizons
        def pad(x, h):
            x = x.astype(jnp.float32)
            if x.ndim < 3:
                return x
            return jnp.pad(x, [(0, 0), (0, 0), (0, h - x.shape[2])] + [(0, 0)] * (x.ndim - 3),
                           constant_values=-1)  # fmt: skip
        padded = tuple(jax.tree.map(lambda x, h=h: pad(x, h), b)
                       for b, h in zip(batches, full, strict=True))  # fmt: skip
        return padded, jnp.asarray([b.filled.shape[2] for b in batches])

    apply = jax.jit(lambda data, key: sampler.apply(report, None, data, key, key))
    seen = set()
    for seed in range(12):
        key = jax.random.PRNGKey(seed)
        native = sampler.sample_tasks(sampler.data, key)
        cut, horizons = apply(sampler.data, key)
        steps = [int(b.filled[0].sum(-1).max()) + 1 for b in native]
        index = int(sampler.bucket(sampler.data, key))
        expected = min(j for j, b in enumerate(sampler.bucket_sizes)
                       if all(s <= h for s, h in zip(steps, b, strict=True)))  # fmt: skip
        assert index == expected
        seen.add(index)
        horizons = tuple(int(h) for h in horizons)
        assert horizons == sampler.bucket_sizes[index]
        for b, c, h in zip(native, cut, horizons, strict=True):
            assert not b.filled[0, :, h:].any()  # only padding was cut
            jax.tree.map(lambda x, y, h=h: np.testing.assert_array_equal(
                np.asarray(x[:, :, :h] if x.ndim >= 3 else x, np.float32),
                y[:, :, :h] if y.ndim >= 3 else y), b, c)  # fmt: skip
    assert len(seen) > 1  # both a short and the full bucket were drawn


def assert_updates_agree(method, sampler, seeds=range(8), noise_atol=1e-6):
    """The update on the first of ``seeds``' batches that fits a short bucket, bucketed and
    at the full horizons."""
    key = jax.random.PRNGKey(0)
    state = jax.jit(method.init)(key, sampler.sample_tasks(sampler.data, key))
    for seed in seeds:
        key, update_key = jax.random.split(jax.random.PRNGKey(seed))
        if int(sampler.bucket(sampler.data, key)) < len(sampler.bucket_sizes) - 1:
            break
    else:
        raise AssertionError("no batch fits a short bucket")
    full = jax.jit(lambda s, d, k, u: method.update(s, sampler.sample_tasks(d, k), u))
    bucketed = jax.jit(lambda s, d, k, u: sampler.apply(method.update, s, d, k, u))
    expected = full(state, sampler.data, key, update_key)
    got = bucketed(state, sampler.data, key, update_key)
    for name in expected[1]:
        np.testing.assert_allclose(got[1][name], expected[1][name], rtol=1e-5, atol=1e-6,
                                   err_msg=name)  # fmt: skip
    for (path, a), b in zip(jax.tree_util.tree_flatten_with_path(expected[0])[0],
                            jax.tree.leaves(got[0]), strict=True):  # fmt: skip
        name = jax.tree_util.keystr(path)
        # softmax ignores attention key biases: their gradient is float noise, which
        # Adam's first step scales to up to lr either way (see test_hissd_padding)
        atol = noise_atol if name.endswith("['key']['bias']") else 1e-6
        np.testing.assert_allclose(b, a, rtol=1e-5, atol=atol, err_msg=name)


# HiSSD's contrastive agent-steps and ODIS's Gumbel noise are drawn per cell, not per
# padded shape (methods.common.uniform_true_cells, per_step_gumbel); they get two buckets,
# since each bucket is one more compiled update of the costlier methods
@pytest.mark.parametrize(("name", "buckets"), [("bc-t", 4), ("bc-r", 4), ("updet-m", 4),
                                               ("hissd", 2), ("odis", 2)])  # fmt: skip
def test_bucketed_update_equals_the_full_horizon_update(name, buckets):
    """The methods the trainer buckets (``horizon_invariant``) lose nothing by the cut."""
    from hissd.methods import build

    method, _ = build(name, "tiny")
    assert method.horizon_invariant
    assert_updates_agree(method, long_tail_sampler(buckets), noise_atol=2.5 * method.config.lr)
