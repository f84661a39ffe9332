"""Entity tokens on the maps of the three task sets: shapes on every map; exact round trip
and masks against SMAX's own unit state on maps of every kind."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hissd.envs import (
    TASK_SETS,
    SmaxTask,
    TokenLayout,
    get_map,
    observation_tokens,
    pad_avail_actions,
    state_tokens,
    tokens_to_observation,
    tokens_to_state,
)
from hissd.envs.maps import STOP_ACTION
from hissd.envs.tokens import DEFAULT_ID_BITS

EPISODES, STEPS = 4, 24


def _set_padding():
    """Each map with the padding of (the largest of) the task sets it belongs to."""
    padding: dict[str, tuple[int, int]] = {}
    for task_set in (s for s in TASK_SETS.values() if s.benchmark == "smax"):
        for name in task_set.tasks:
            old = padding.get(name, (0, 0))
            padding[name] = (max(old[0], task_set.max_allies), max(old[1], task_set.max_enemies))
    return padding


PADDING = _set_padding()


@functools.cache
def random_rollout(name: str):
    """EPISODES x STEPS of uniformly random play, with the raw SMAX unit state."""
    task = SmaxTask(name)

    @jax.jit
    def run(key):
        reset_key, key = jax.random.split(key)
        env_state, tr = jax.vmap(task.reset)(jax.random.split(reset_key, EPISODES))
        last = jnp.full((EPISODES, task.num_agents), -1, jnp.int32)

        def step(carry, key):
            env_state, tr, last = carry
            act_key, env_key = jax.random.split(key)
            logits = jnp.where(tr.avail_actions, 0.0, -jnp.inf)
            actions = jax.random.categorical(act_key, logits).astype(jnp.int32)
            record = dict(
                obs=tr.obs, world_state=tr.world_state, avail=tr.avail_actions,
                last_actions=last, alive=env_state.state.unit_alive,
                positions=env_state.state.unit_positions,
            )  # fmt: skip
            env_state, tr = jax.vmap(task.step)(
                jax.random.split(env_key, EPISODES), env_state, actions
            )
            return (env_state, tr, actions), record

        _, records = jax.lax.scan(step, (env_state, tr, last), jax.random.split(key, STEPS))
        return records

    records = jax.device_get(run(jax.random.PRNGKey(0)))
    return task, {k: v.reshape(EPISODES * STEPS, *v.shape[2:]) for k, v in records.items()}


def all_maps():
    return sorted({name for task_set in TASK_SETS.values() if task_set.benchmark == "smax"
                   for name in task_set.tasks})


# The token code depends on a map only through its numbers of allies and enemies, their
# unit types and the task set's padding: the smallest and largest map of each task set,
# the asymmetric marine maps and a mixed stalker/zealot map cover every case. (Playing
# SMAX compiles it per map, ~4 s each; every map's shapes are checked below without it.)
PLAYED = ["3m", "12m", "5m_vs_6m", "13m_vs_15m", "1s3z", "2s3z", "3s5z", "4s6z"]


@pytest.mark.parametrize("name", all_maps())
def test_token_shapes_on_every_map(name):
    spec = get_map(name)
    k, (max_agents, max_enemies) = spec.num_allies, PADDING[name]
    layout = TokenLayout.for_map(spec, max_agents, max_enemies)
    obs = jax.ShapeDtypeStruct((k, spec.obs_size), jnp.float32)
    tokens = jax.eval_shape(functools.partial(observation_tokens, layout), obs,
                            jax.ShapeDtypeStruct((k,), jnp.int32))  # fmt: skip
    assert tokens.own.shape == (max_agents, 10 + 5 + DEFAULT_ID_BITS)
    assert tokens.allies.shape == (max_agents, max_agents - 1, 13)
    assert tokens.enemies.shape == (max_agents, max_enemies, 14)
    back, _ = jax.eval_shape(functools.partial(tokens_to_observation, layout), tokens)
    assert back.shape == (k, spec.obs_size)
    states = jax.eval_shape(functools.partial(state_tokens, layout),
                            jax.ShapeDtypeStruct((spec.state_size,), jnp.float32))  # fmt: skip
    world = jax.eval_shape(functools.partial(tokens_to_state, layout), states)
    assert world.shape == (spec.state_size,)


@pytest.mark.parametrize("name", PLAYED)
def test_tokens_round_trip_and_masks(name):
    task, rec = random_rollout(name)
    spec = task.spec
    k, m = spec.num_allies, spec.num_enemies
    layout = TokenLayout.for_map(spec, *PADDING[name])
    n = rec["obs"].shape[0]

    tokens = jax.jit(jax.vmap(functools.partial(observation_tokens, layout)))(
        rec["obs"], rec["last_actions"]
    )
    # shapes as `hissd tasks` reports them, padded to the task set
    assert rec["obs"].shape == (n, k, spec.obs_size)
    assert rec["world_state"].shape == (n, spec.state_size)
    assert tokens.own.shape == (n, layout.max_agents, 10 + 5 + DEFAULT_ID_BITS)
    assert tokens.allies.shape == (n, layout.max_agents, layout.max_agents - 1, 13)
    assert tokens.enemies.shape == (n, layout.max_agents, layout.max_enemies, 14)

    # exact round trip of observations and previous actions
    obs, last = jax.vmap(functools.partial(tokens_to_observation, layout))(tokens)
    np.testing.assert_array_equal(np.asarray(obs), rec["obs"])
    np.testing.assert_array_equal(np.asarray(last), rec["last_actions"])

    states = jax.vmap(functools.partial(state_tokens, layout))(rec["world_state"])
    world = jax.vmap(functools.partial(tokens_to_state, layout))(states)
    np.testing.assert_allclose(np.asarray(world), rec["world_state"], rtol=1e-6, atol=1e-6)
    assert float(states.allies[..., 1:3].max()) <= 1.0  # positions normalised

    # masks against SMAX's own unit state
    alive = rec["alive"]  # [n, K + M]
    pos = rec["positions"]
    sight = np.asarray(task.env.unit_type_sight_ranges)[np.asarray(spec.unit_types)]
    dist = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1)  # [n, U, U]
    seen = alive[:, :, None] & alive[:, None, :] & (dist < sight[None, :, None])
    near_edge = np.abs(dist - sight[None, :, None]) < 1e-4  # float ties at the sight range
    for i in range(k):
        others = [j for j in range(k) if j != i]
        got = np.asarray(tokens.ally_mask[:, i, : k - 1])
        ok = ~near_edge[:, i, others]
        np.testing.assert_array_equal(got[ok], seen[:, i, others][ok])
        got = np.asarray(tokens.enemy_mask[:, i, :m])
        ok = ~near_edge[:, i, k:]
        np.testing.assert_array_equal(got[ok], seen[:, i, k:][ok])
    np.testing.assert_array_equal(np.asarray(tokens.agent_alive[:, :k]), alive[:, :k])
    np.testing.assert_array_equal(np.asarray(states.ally_alive[:, :k]), alive[:, :k])
    np.testing.assert_array_equal(np.asarray(states.enemy_alive[:, :m]), alive[:, k:])
    # padding is masked everywhere
    assert not tokens.agent_mask[:, k:].any() and tokens.agent_mask[:, :k].all()
    assert not tokens.ally_mask[:, :, k - 1 :].any()
    assert not tokens.enemy_mask[:, :, m:].any()
    assert not tokens.ally_mask[:, k:].any() and not tokens.enemy_mask[:, k:].any()
    # the rollout really exercised unseen and dead units
    assert (~seen[:, :k, k:] & alive[:, :k, None]).any()

    avail = jax.vmap(functools.partial(pad_avail_actions, layout))(rec["avail"])
    assert avail.shape == (n, layout.max_agents, 5 + layout.max_enemies)
    assert not avail[:, :, 5 + m :].any()
    assert avail[:, k:, STOP_ACTION].all() and avail[:, k:].sum() == (layout.max_agents - k) * n


def test_previous_action_codes():
    spec = get_map("3m")
    layout = TokenLayout.for_map(spec, 5, 4)
    obs = jnp.zeros((3, spec.obs_size))
    tokens = observation_tokens(layout, obs, jnp.array([-1, 2, 5 + 1]))
    move_code = tokens.own[:, 10:15]
    np.testing.assert_array_equal(move_code[0], np.zeros(5))
    np.testing.assert_array_equal(move_code[1], np.eye(5)[2])
    np.testing.assert_array_equal(move_code[2], np.zeros(5))
    np.testing.assert_array_equal(tokens.enemies[2, :, 13], [0, 1, 0, 0])
    assert not tokens.enemies[:2, :, 13].any()
    ids = tokens.own[:, 15:]
    np.testing.assert_array_equal(ids[:3, :3], [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
