"""The HiSSD policy: permutation equivariance over entities, any map size, valid actions."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hissd.envs import TokenLayout, get_map
from hissd.envs.tokens import ObservationTokens
from hissd.evaluation import evaluate
from hissd.methods.hissd import Hissd, HissdConfig
from hissd.methods.hissd_nets import ForwardPredictor, TaskSkillEncoder

TINY = HissdConfig(dim=16, mlp_dim=32)


def random_tokens(key, layout: TokenLayout) -> ObservationTokens:
    k, a, e = layout.max_agents, layout.max_allies, layout.max_enemies
    keys = jax.random.split(key, 3)
    return ObservationTokens(
        own=jax.random.normal(keys[0], (k, layout.own_features)),
        allies=jax.random.normal(keys[1], (k, a, layout.ally_features)),
        enemies=jax.random.normal(keys[2], (k, e, layout.enemy_features)),
        agent_mask=jnp.ones(k, bool), agent_alive=jnp.ones(k, bool),
        ally_mask=jnp.ones((k, a), bool), enemy_mask=jnp.ones((k, e), bool),
        ally_exists=jnp.ones(a, bool), enemy_exists=jnp.ones(e, bool),
    )  # fmt: skip


@functools.cache
def policy_params():
    """Randomly initialised policy parameters (sizes do not depend on the map)."""
    method = Hissd(TINY)

    @jax.jit  # one program, not hundreds of op-by-op compilations
    def init(key, tokens):
        keys = jax.random.split(key, 3)
        history = jnp.zeros((3, TINY.dim))
        skill_params = method.skill_encoder.init(keys[0], tokens, history)
        skill, _ = method.skill_encoder.apply(skill_params, tokens, history)
        task_params = method.task_encoder.init(
            keys[1], tokens, method=TaskSkillEncoder.encode_and_project
        )
        z = method.task_encoder.apply(task_params, tokens)
        decoder = method.decoder.init(keys[2], tokens, skill, history, z)
        return {"skill_encoder": skill_params, "task_encoder": task_params, "decoder": decoder}

    tokens = random_tokens(jax.random.PRNGKey(0), TokenLayout.for_map(get_map("3m")))
    return method, init(jax.random.PRNGKey(1), tokens)


@functools.cache
def policy_logits():
    """The policy's ``logits(params, carry, tokens)``, jitted (compiled once per shape)."""
    method, _ = policy_params()
    return jax.jit(method.policy.logits)


def test_permuting_entities_permutes_only_the_matching_logits():
    _, params = policy_params()
    layout = TokenLayout.for_map(get_map("5m_vs_6m"))
    tokens = random_tokens(jax.random.PRNGKey(4), layout)
    carry = jax.random.normal(jax.random.PRNGKey(5), (5, TINY.dim))
    logits_of = policy_logits()
    logits, history = logits_of(params, carry, tokens)
    assert logits.shape == (5, 5 + 6)

    ally_perm = np.array([2, 0, 3, 1])
    permuted = tokens.replace(
        allies=tokens.allies[:, ally_perm], ally_mask=tokens.ally_mask[:, ally_perm]
    )
    logits_a, history_a = logits_of(params, carry, permuted)
    np.testing.assert_allclose(logits_a, logits, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(history_a, history, rtol=1e-5, atol=1e-5)

    enemy_perm = np.array([4, 2, 0, 5, 1, 3])
    permuted = tokens.replace(enemies=tokens.enemies[:, enemy_perm],
                              enemy_mask=tokens.enemy_mask[:, enemy_perm])  # fmt: skip
    logits_e, history_e = logits_of(params, carry, permuted)
    np.testing.assert_allclose(logits_e[:, :5], logits[:, :5], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(logits_e[:, 5:], logits[:, 5:][:, enemy_perm], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(history_e, history, rtol=1e-5, atol=1e-5)


def test_masked_entities_do_not_change_the_output():
    _, params = policy_params()
    layout = TokenLayout.for_map(get_map("5m_vs_6m"))
    tokens = random_tokens(jax.random.PRNGKey(6), layout)
    tokens = tokens.replace(enemy_mask=tokens.enemy_mask.at[:, 2].set(False))
    carry = jnp.zeros((5, TINY.dim))
    logits, _ = policy_logits()(params, carry, tokens)
    noisy = tokens.replace(enemies=tokens.enemies.at[:, 2].add(100.0))
    logits_noisy, _ = policy_logits()(params, carry, noisy)
    # everything but the masked enemy's own attack logit is unchanged
    keep = np.r_[0:7, 8:11]
    np.testing.assert_allclose(logits_noisy[:, keep], logits[:, keep], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("name", ["3m", "13m_vs_15m"])
def test_same_parameters_act_on_any_map_with_valid_actions(name):
    method, params = policy_params()
    result = evaluate(method.policy, params, name, episodes=4, seed=0)
    assert result.invalid_actions == 0
    assert result.episodes == 4



def test_a_dead_agents_skill_does_not_change_the_others_predictions():
    layout = TokenLayout.for_map(get_map("5m_vs_6m"))
    tokens = random_tokens(jax.random.PRNGKey(7), layout)
    tokens = tokens.replace(agent_alive=tokens.agent_alive.at[1].set(False))
    k, length = layout.max_agents, 1 + layout.max_allies + layout.max_enemies
    skill = jax.random.normal(jax.random.PRNGKey(8), (k, length, TINY.dim))
    predictor = ForwardPredictor(TINY)
    params = jax.jit(predictor.init)(jax.random.PRNGKey(9), skill, tokens)
    apply = jax.jit(predictor.apply)  # every call below has the same shapes
    allies, enemies, local = apply(params, skill, tokens)
    # other values (not a constant shift, which the layer norms would remove)
    other = 10.0 * jax.random.normal(jax.random.PRNGKey(10), skill.shape[1:])
    noisy = apply(params, skill.at[1].set(other), tokens)
    others = np.r_[0, 2:k]
    np.testing.assert_allclose(noisy[0][others], allies[others], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(noisy[1], enemies, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(noisy[2][others], local[others], rtol=1e-5, atol=1e-5)
    # an alive agent's skill does change them (the test can fail)
    moved = apply(params, skill.at[0].set(other), tokens)
    assert not np.allclose(moved[2][2:], local[2:], atol=1e-3)
    # no agent alive: every row still has a key, the outputs are finite
    nobody = tokens.replace(agent_alive=jnp.zeros(k, bool), enemy_exists=jnp.zeros(6, bool))
    assert all(np.isfinite(x).all() for x in apply(params, skill, nobody))
