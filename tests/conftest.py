"""Shared test settings: JAX on the CPU, compiled with cheap optimisation.

The suite compiles SMAX for dozens of maps and runs each program only briefly, so XLA's
expensive backend passes cost more time than they save; numbers do not change.
"""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("XLA_FLAGS", "--xla_backend_optimization_level=0")


import functools

import pytest


@functools.cache
def _random_dataset(name: str, episodes: int = 6, seed: int = 0):
    """``(spec, EpisodeData)`` of uniformly random play on ``name`` (cached per session)."""
    import jax

    from hissd.behavior.collect import episodes_to_data
    from hissd.behavior.rollout import make_episode_rollout
    from hissd.envs import SmaxTask
    from hissd.policy import RandomPolicy

    task = SmaxTask(name)
    rollout = jax.jit(make_episode_rollout(RandomPolicy(), task, episodes))
    out = jax.device_get(rollout(None, jax.random.PRNGKey(seed)))
    return task.spec, episodes_to_data(out)


@pytest.fixture(scope="session")
def random_dataset():
    return _random_dataset
