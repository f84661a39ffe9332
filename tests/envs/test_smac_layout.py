"""SMAC's observations and states as entity tokens: the real 3m sample of the authors'
data reconstructed exactly, masks against the data's own "visible" and "alive", a
stalker and zealot layout, SMAC's action numbering, and the sampler on the sample."""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from hissd.data import read_pymarl_dir
from hissd.data.sampler import MultiTaskSampler
from hissd.envs.smac_layout import (
    common_actions,
    common_avail,
    smac_actions,
    smac_episode_tokens,
    smac_observation_tokens,
    smac_state_tokens,
    smac_tokens_to_observation,
    smac_tokens_to_state,
)
from hissd.envs.smac_maps import SmacTokenLayout, get_smac_map
from hissd.envs.tokens import previous_actions


@functools.cache
def sample():
    from conftest import odis_sample

    data, _ = read_pymarl_dir(odis_sample("3m", "medium"))
    return data


def per_step(f):
    return jax.jit(jax.vmap(jax.vmap(f)))


def test_the_3m_layout_is_smacs():
    spec = get_smac_map("3m")
    layout = SmacTokenLayout.for_map(spec)
    assert (spec.obs_size, spec.state_size, spec.num_actions) == (30, 48, 9)
    assert layout.describe() == ("obs 30 = move 4 + enemies 3 x 5 + allies 2 x 5 + own 1; "
                                 "state 48 = allies 3 x 4 + enemies 3 x 3 + last actions 3 x 9")
    # stalkers and zealots: shields and two unit-type bits on both teams
    sz = SmacTokenLayout.for_map(get_smac_map("2s3z"))
    assert (sz.obs_size, sz.state_size) == (4 + 5 * 8 + 4 * 8 + 4, 5 * 7 + 5 * 6 + 5 * 11)
    assert (sz.own_features, sz.ally_features, sz.enemy_features, sz.state_features) == (
        4 + 4 + 5 + 6, 8, 9, 7)
    assert get_smac_map("3s5z_vs_3s6z").num_enemies == 9
    assert get_smac_map("13m_vs_15m").episode_limit > 0


def test_the_real_3m_sample_is_reconstructed_exactly_with_its_masks():
    data = sample()
    layout = SmacTokenLayout.for_map(get_smac_map("3m"))
    smac = data.actions[..., 0]
    tokens, states, _ = jax.jit(lambda *a: smac_episode_tokens(layout, *a))(
        data.obs, data.state, common_actions(smac), common_avail(data.avail_actions))
    obs, last = per_step(lambda t: smac_tokens_to_observation(layout, t))(tokens)
    np.testing.assert_array_equal(np.asarray(obs), data.obs)  # every step, padding too
    np.testing.assert_array_equal(np.asarray(last), np.asarray(previous_actions(
        common_actions(smac))))
    state = per_step(lambda t, a: smac_tokens_to_state(layout, t, a))(
        states, np.asarray(previous_actions(jnp.asarray(smac))))
    # a step holds data up to the final observation (t = len); after it, zeros
    valid = np.arange(data.max_len)[None] <= data.episode_length[:, None]
    np.testing.assert_array_equal(np.asarray(state)[valid], data.state[valid])
    assert not data.state[~valid].any()

    # masks: SMAC's "visible" bit of allies, any feature of a visible enemy, alive agents
    allies = data.obs[..., 19:29].reshape(*data.obs.shape[:3], 2, 5)
    enemies = data.obs[..., 4:19].reshape(*data.obs.shape[:3], 3, 5)
    np.testing.assert_array_equal(np.asarray(tokens.ally_mask[..., :2]), allies[..., 0] == 1)
    np.testing.assert_array_equal(np.asarray(tokens.enemy_mask), (enemies != 0).any(-1))
    alive = data.state[..., :12].reshape(*data.state.shape[:2], 3, 4)[..., 0] > 0
    np.testing.assert_array_equal(np.asarray(tokens.agent_alive)[valid], alive[valid])
    np.testing.assert_array_equal(np.asarray(states.ally_alive), alive)
    enemy_alive = data.state[..., 12:21].reshape(*data.state.shape[:2], 3, 3)[..., 0] > 0
    np.testing.assert_array_equal(np.asarray(states.enemy_alive), enemy_alive)
    assert alive[valid].any() and not alive[valid].all()  # the sample has deaths


def test_a_stalker_zealot_layout_round_trips_with_padding():
    spec = get_smac_map("2s3z")
    layout = SmacTokenLayout.for_map(spec, max_agents=8, max_enemies=9)
    rng = np.random.default_rng(0)
    obs = rng.uniform(0.1, 1, (spec.num_allies, spec.obs_size)).astype(np.float32)
    obs[1] = 0  # a dead agent sees nothing
    state = rng.uniform(0.1, 1, spec.state_size).astype(np.float32)
    last = np.array([0, 4, 5, 9, -1])
    tokens = smac_observation_tokens(layout, jnp.asarray(obs), jnp.asarray(last))
    assert tokens.own.shape == (8, layout.own_features)
    assert tokens.allies.shape == (8, 7, 8) and tokens.enemies.shape == (8, 9, 9)
    assert tokens.agent_alive.tolist() == [True, False, True, True, True, False, False, False]
    assert not tokens.enemy_mask[:, 5:].any() and tokens.enemy_mask[0, :5].all()
    back, back_last = smac_tokens_to_observation(layout, tokens)
    np.testing.assert_array_equal(np.asarray(back), obs)
    np.testing.assert_array_equal(np.asarray(back_last), last)
    smac_last = np.array([1, 0, 7, 10, 2])
    state[-5 * 11 :] = np.eye(11)[smac_last].reshape(-1)  # SMAC's last-action block
    states = smac_state_tokens(layout, jnp.asarray(state))
    assert states.allies.shape == (8, 7) and states.enemies.shape == (9, 7)
    assert not states.enemies[:, 1].any()  # enemies have no cooldown in SMAC's state
    rebuilt = smac_tokens_to_state(layout, states, jnp.asarray(smac_last))
    np.testing.assert_array_equal(np.asarray(rebuilt), state)


def test_smacs_action_numbering_round_trips():
    smac = np.arange(9)  # no-op, stop, N, S, E, W, attack 0-2
    np.testing.assert_array_equal(np.asarray(common_actions(smac)), [4, 4, 0, 1, 2, 3, 5, 6, 7])
    alive = np.ones(9, np.int32)
    alive[0] = 0
    dead = np.eye(9, dtype=np.int32)[0]
    np.testing.assert_array_equal(np.asarray(smac_actions(common_actions(smac[1:]), alive)),
                                  smac[1:])
    assert int(smac_actions(jnp.int32(4), dead)) == 0  # a dead agent's stop is no-op
    np.testing.assert_array_equal(np.asarray(common_avail(dead)), [0, 0, 0, 0, 1, 0, 0, 0])
    np.testing.assert_array_equal(np.asarray(common_avail(alive)), [1, 1, 1, 1, 1, 1, 1, 1])


def test_the_sampler_draws_tokenised_smac_batches_with_available_actions():
    data = sample()
    sampler = MultiTaskSampler([(get_smac_map("3m"), data)], batch_per_task=4)
    assert sampler.horizons == (int(data.episode_length.max()) + 1,)
    (batch,) = jax.jit(sampler.sample_tasks)(sampler.data, jax.random.PRNGKey(0))
    assert batch.avail_actions.shape[-1] == 5 + 3
    real = np.asarray(batch.agent_mask)
    assert real.any()
    chosen = np.take_along_axis(np.asarray(batch.avail_actions),
                                np.asarray(batch.actions)[..., None], -1)[..., 0]
    assert chosen[real].all()  # every real action is available in the common numbering
    assert batch.states.allies.shape[-1] == 4
