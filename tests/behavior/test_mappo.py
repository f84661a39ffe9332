"""MAPPO pieces: GAE against a hand computation, checkpoint round trip and bad files."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hissd.behavior.mappo import gae
from hissd.behavior.mappo_checkpoints import load_params
from hissd.behavior.mappo_networks import Actor, Critic
from hissd.envs import SmaxTask, observation_tokens, state_tokens
from hissd.errors import HissdError


def test_gae_by_hand():
    # one episode of 2 real steps then padding; one agent; gamma 0.5, lambda 0.5
    reward = jnp.array([[1.0, 2.0, 0.0]])
    value = jnp.array([[[0.5], [1.0], [4.0], [9.0]]])  # V(s0..s3); s2 is the final obs
    filled = jnp.array([[1.0, 1.0, 0.0]])
    truncated = gae(reward, value, jnp.zeros((1, 3)), filled, 0.5, 0.5)
    d1 = 2.0 + 0.5 * 4.0 - 1.0  # bootstraps the time-limit cut from V(s2)
    d0 = 1.0 + 0.5 * 1.0 - 0.5
    np.testing.assert_allclose(truncated[0, :, 0], [d0 + 0.25 * d1, d1, 0.0], rtol=1e-6)
    terminated = gae(reward, value, jnp.array([[0.0, 1.0, 0.0]]), filled, 0.5, 0.5)
    d1 = 2.0 - 1.0  # no bootstrap after a true terminal
    np.testing.assert_allclose(terminated[0, :, 0], [d0 + 0.25 * d1, d1, 0.0], rtol=1e-6)


def _templates(name="3m", hidden=16):
    task = SmaxTask(name)
    _, tr = task.reset(jax.random.PRNGKey(0))
    tokens = observation_tokens(task.layout(), tr.obs, jnp.full((task.num_agents,), -1))
    states = state_tokens(task.layout(), tr.world_state)
    return (Actor(hidden).init(jax.random.PRNGKey(1), tokens),
            Critic(hidden).init(jax.random.PRNGKey(2), tokens, states), tokens)  # fmt: skip


def test_actor_is_population_invariant_and_checkpoints_round_trip(tmp_path):
    from flax import serialization

    actor, critic, tokens = _templates("3m")
    path = tmp_path / "ckpt.msgpack"
    path.write_bytes(serialization.msgpack_serialize({"actor": actor, "critic": critic}))
    loaded_actor, _ = load_params(path, actor, critic)
    jax.tree.map(np.testing.assert_array_equal, loaded_actor, actor)
    # the same parameters act on a map with other numbers of allies and enemies
    _, _, big_tokens = _templates("13m_vs_15m")
    assert Actor(16).apply(actor, big_tokens).shape == (13, 5 + 15)
    assert Actor(16).apply(actor, tokens).shape == (3, 5 + 3)

    other_actor, other_critic, _ = _templates("3m", hidden=32)
    with pytest.raises(HissdError, match="another network size"):
        load_params(path, other_actor, other_critic)
    (tmp_path / "bad.msgpack").write_bytes(b"\x00garbage")
    with pytest.raises(HissdError, match=r"bad\.msgpack"):
        load_params(tmp_path / "bad.msgpack", actor, critic)
