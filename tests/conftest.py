"""Shared test settings: JAX on the CPU, every program compiled in the fast mode.

The suite compiles SMAX for dozens of maps and runs each program only briefly, so XLA's
optimising passes cost far more time than they save (hissd.compilation: about 4x less
compile time). Numbers differ from the optimised build's in the last bits, which no
test depends on; test_training checks that the two modes agree to float precision.
"""

import os

from hissd.compilation import xla_flags  # imports JAX, which starts no backend yet

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {xla_flags('fast')}".strip()


import functools

import pytest


@functools.cache
def _random_dataset(name: str, episodes: int = 6, seed: int = 0):
    """``(spec, EpisodeData)`` of uniformly random play on ``name`` (cached per session)."""
    import jax

    from hissd.behavior.collect import episodes_to_data
    from hissd.envs import SmaxTask
    from hissd.policy import RandomPolicy
    from hissd.rollout import make_episode_rollout

    task = SmaxTask(name)
    rollout = jax.jit(make_episode_rollout(RandomPolicy(), task, episodes))
    out = jax.device_get(rollout(None, jax.random.PRNGKey(seed)))
    return task.spec, episodes_to_data(out)


@pytest.fixture(scope="session")
def random_dataset():
    return _random_dataset
