"""ODIS on MaMuJoCo as its authors wrote it (hissd.methods.odis_mujoco): each term of its
losses against a value worked out by hand on a tiny batch (the action reconstruction,
the KL to the uniform skill prior at 0.001, the observation skill head's cross-entropy
to the encoder's labels at 5.0), no next-state model and no entropy bonus, the hard
target copy every 80 Q-learning updates, and skills chosen at execution by the skill
values."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from hissd.mamujoco.sampler import TransitionSampler
from hissd.methods import build
from hissd.methods.losses import (
    gumbel_softmax_log_sample,
    skill_label_cross_entropy,
    uniform_prior_kl,
)


@functools.cache
def tiny(*overrides: str):
    """``(method, batch, state)``: the tiny preset on 8 transitions of each of two tasks
    (complete: 6 acting agents; back-thigh: 5), the state before any update (no
    normalisation: the terms below are worked out on the batch as it is)."""
    from conftest import _random_mujoco_dataset

    datasets = [_random_mujoco_dataset("halfcheetah-complete", episodes=1, steps=10),
                _random_mujoco_dataset("halfcheetah-back-thigh", episodes=1, steps=10, seed=1)]
    sampler = TransitionSampler(datasets, 8)
    batch = sampler.sample_tasks(sampler.data, jax.random.PRNGKey(0))
    method, _ = build("odis-mujoco", "tiny", list(overrides))
    return method, batch, jax.jit(method.init)(jax.random.PRNGKey(1), batch)


def zeros_like(tree):
    return jax.tree.map(jnp.zeros_like, tree)


def per_task(values, mask):
    """The mean over the tasks of each task's masked mean, in numpy."""
    values, mask = np.asarray(values), np.broadcast_to(np.asarray(mask), np.shape(values))
    return np.mean([v[m > 0].mean() for v, m in zip(values, mask, strict=True)])


def with_head_bias(encoder, bias):
    """The encoder's parameters with its linear head's bias set to ``bias``."""
    params = jax.tree.map(lambda x: x, encoder)  # a copy
    params["params"]["head"]["bias"] = jnp.asarray(bias, jnp.float32)
    return params


def acting(batch):
    return np.asarray(batch.acting())


def test_the_kl_to_the_uniform_prior_by_hand():
    # y = (1/2, 1/4, 1/4): mean_z y_z log(3 y_z)
    log_y = jnp.log(jnp.array([0.5, 0.25, 0.25]))
    hand = (0.5 * math.log(1.5) + 2 * 0.25 * math.log(0.75)) / 3
    np.testing.assert_allclose(uniform_prior_kl(log_y), hand, rtol=1e-6)
    np.testing.assert_allclose(uniform_prior_kl(jnp.log(jnp.full(3, 1 / 3))), 0.0, atol=1e-7)
    # a one-hot sample: log(3) / 3, whatever the underflowed zeros
    one_hot = gumbel_softmax_log_sample(jnp.array([200.0, 0.0, 0.0]), jnp.zeros(3), 1.0)
    np.testing.assert_allclose(uniform_prior_kl(one_hot), math.log(3) / 3, rtol=1e-6)


def test_the_skill_cross_entropy_by_hand():
    logits = jnp.array([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])
    hand = [math.log(math.e + math.e**2 + math.e**3) - 1.0, math.log(3)]
    np.testing.assert_allclose(skill_label_cross_entropy(logits, jnp.array([0, 2])), hand,
                               rtol=1e-6)  # fmt: skip


def test_action_reconstruction_is_the_acting_agents_squared_error():
    """A decoder of zero weights acts 0 (tanh(0)), so the reconstruction term is the mean
    of the data's squared actions over each task's acting agents, averaged over the two
    tasks (back-thigh's disabled agent left out)."""
    method, batch, state = tiny()
    discovery = {**state.discovery, "decoder": zeros_like(state.discovery["decoder"])}
    _, terms = method.discovery_loss(discovery, batch, jax.random.PRNGKey(2))
    actions = np.asarray(batch.applied_actions())
    hand = per_task(actions**2, np.asarray(batch.action_mask)[:, None])
    assert float(acting(batch)[1].sum()) == 5  # back-thigh's agent 0 is out
    np.testing.assert_allclose(terms["bc_loss"], hand, rtol=1e-5)


def test_the_prior_kl_has_coefficient_0001():
    """An encoder whose logits are (200, 0, 0) at every agent-step gives one-hot samples
    whatever the Gumbel noise: the KL term is log(3) / 3 and the loss is the decoder's
    error plus 0.001 times it; at a temperature of 1e6 the samples are uniform and the
    KL is 0."""
    method, batch, state = tiny()
    assert method.config.prior_kl == 0.001
    encoder = with_head_bias(zeros_like(state.discovery["encoder"]), [200.0, 0.0, 0.0])
    discovery = {**state.discovery, "encoder": encoder}
    loss, terms = method.discovery_loss(discovery, batch, jax.random.PRNGKey(2))
    np.testing.assert_allclose(terms["prior_kl"], math.log(3) / 3, rtol=1e-6)
    np.testing.assert_allclose(loss, terms["bc_loss"] + 0.001 * math.log(3) / 3, rtol=1e-6)
    hot, batch, state = tiny("gumbel_temperature=1000000.0")
    _, terms = hot.discovery_loss(state.discovery, batch, jax.random.PRNGKey(2))
    np.testing.assert_allclose(terms["prior_kl"], 0.0, atol=1e-6)


def test_the_skill_head_cross_entropy_to_the_encoders_labels_has_coefficient_5():
    """Observation features of 0 from the trunk (its weights 0) leave the skill head with
    the encoder head's bias (1, 2, 3) as logits at every agent-step; the labels are the
    encoder's own (its random trunk, the same head). The term is then ``logsumexp(1, 2,
    3) - bias[label]`` over each task's acting agents, and it enters the loss 5 times."""
    method, batch, state = tiny()
    assert method.config.skill_head == 5.0
    encoder = with_head_bias(state.discovery["encoder"], [1.0, 2.0, 3.0])
    discovery = {**state.discovery, "encoder": encoder}
    values = {**state.values, "q": {"params": {**state.values["q"]["params"],
              "trunk": zeros_like(state.values["q"]["params"]["trunk"])}}}  # fmt: skip
    loss, terms = method.value_loss(values, state.target, discovery, batch)
    labels = np.asarray(method.labels(encoder, batch))
    assert len(np.unique(labels[np.broadcast_to(acting(batch), labels.shape) > 0])) > 1
    hand = per_task(math.log(math.e + math.e**2 + math.e**3) - (labels + 1.0),
                    acting(batch))  # fmt: skip
    np.testing.assert_allclose(terms["skill_ce"], hand, rtol=1e-5)
    np.testing.assert_allclose(loss, terms["td_loss"] + 5.0 * terms["cql"] + 5.0 * hand,
                               rtol=1e-5)  # fmt: skip


def test_there_is_no_next_state_model_and_no_entropy_bonus():
    method, batch, state = tiny()
    names = {"/".join(str(getattr(k, "key", k)) for k in path)
             for path, _ in jax.tree_util.tree_leaves_with_path(state)}  # fmt: skip
    assert set(state.discovery) == {"encoder", "decoder"}
    assert not [n for n in names if "state_model" in n or "entropy" in n]
    fields = set(vars(method.config))
    assert not fields & {"skill_entropy_bonus", "target_rate"}
    update = jax.jit(method.update)
    for step in (0, method.config.pretrain_updates):
        _, metrics = update(state.replace(step=jnp.full_like(state.step, step)), batch,
                            jax.random.PRNGKey(0))  # fmt: skip
        assert not set(metrics) & {"state_error", "skill_entropy"}


def test_the_target_is_a_hard_copy_every_80_q_learning_updates():
    """From the first Q-learning update on: the target stays the initial network until the
    80th, equals the online network right after the 80th and the 160th, and does not move
    in between."""
    method, batch, _ = tiny("pretrain_updates=3", "lr=0.003")
    assert method.config.target_update_interval == 80
    state = jax.jit(method.init)(jax.random.PRNGKey(1), batch)
    state = state.replace(step=jnp.full_like(state.step, 3))
    update = jax.jit(method.update)
    leaves = lambda tree: [np.asarray(x) for x in jax.tree.leaves(tree)]
    same = lambda a, b: all(np.array_equal(x, y) for x, y in zip(leaves(a), leaves(b),
                                                                 strict=True))  # fmt: skip
    held = state.target
    for n in range(1, 171):
        state, _ = update(state, batch, jax.random.PRNGKey(n))
        if n % 80 == 0:
            assert same(state.target, state.values), n
            held = state.target
        else:
            assert same(state.target, held), n
            assert not same(state.target, state.values), n


def test_execution_chooses_skills_with_the_skill_values():
    """The policy acts with ``decoder(o, one_hot(argmax_z Q(o, z)))``: changing the skill
    head (the encoder's head) changes no action, changing the skill values' head does."""
    method, batch, state = tiny()
    params = method.policy_params(state)
    assert set(params) == {"q", "decoder", "normaliser"}
    obs, mask = batch.obs[0], batch.feature_mask[0]
    key = jax.random.PRNGKey(0)
    actions = method.policy.act(params, obs, mask, key)
    features = params["normaliser"].features(obs, mask)
    q, h = method.q.apply(params["q"], features)
    skill = jax.nn.one_hot(q.argmax(-1), method.config.skills)
    np.testing.assert_allclose(actions, method.decoder.apply(params["decoder"], features, skill),
                               rtol=1e-6)  # fmt: skip
    # the skill head picks otherwise somewhere; the policy does not follow it
    head = method.skill_head_logits(state.discovery["encoder"], h).argmax(-1)
    assert bool((head != q.argmax(-1)).any())
    flipped = jax.tree.map(lambda x: x, params)
    flipped["q"]["params"]["q"]["bias"] = jnp.array([0.0, 0.0, 1e3])  # skill 2 everywhere
    moved = method.policy.act(flipped, obs, mask, key)
    skill_2 = jax.nn.one_hot(jnp.full(q.shape[:-1], 2), method.config.skills)
    np.testing.assert_allclose(moved, method.decoder.apply(params["decoder"], features, skill_2),
                               rtol=1e-6)  # fmt: skip


def test_the_decoder_reads_the_soft_sample_unless_straight_through():
    """With an encoder of zero logits the skill sample is ``softmax(g)`` of the step's
    Gumbel noise ``g``: the decoder is fed that (the authors'), or with
    ``straight_through`` its one-hot argmax."""
    key = jax.random.PRNGKey(2)
    errors = {}
    for straight in (False, True):
        method, batch, state = tiny(f"straight_through={straight}")
        encoder = zeros_like(state.discovery["encoder"])
        discovery = {**state.discovery, "encoder": encoder}
        _, terms = method.discovery_loss(discovery, batch, key)
        noise = jax.random.gumbel(key, (*batch.obs.shape[:-1], method.config.skills))
        skill = jax.nn.softmax(noise)
        if straight:
            skill = jax.nn.one_hot(noise.argmax(-1), method.config.skills)
        decoded = method.decoder.apply(state.discovery["decoder"], batch.obs, skill)
        hand = per_task((np.asarray(decoded) - np.asarray(batch.applied_actions())) ** 2,
                        np.asarray(batch.action_mask)[:, None])  # fmt: skip
        np.testing.assert_allclose(terms["bc_loss"], hand, rtol=1e-5)
        errors[straight] = float(terms["bc_loss"])
    assert errors[False] != errors[True]
    assert build("odis-mujoco", "tiny")[0].config.straight_through is False
