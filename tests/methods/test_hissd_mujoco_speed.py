"""hissd-mujoco's restructured update computes what it computed before: the frozen copy of
the implementation before the restructuring (benchmarks/hissd_mujoco_reference.py, the
"before" of benchmarks/hissd_mujoco_update.py) and the current one agree, on the same
state, batch and key, in their initial state (exactly), every loss and metric, the
gradients of the three losses, and the whole state after a few updates (parameters,
targets and optimiser moments), to float32 rounding. The pieces that changed are checked
on their own too: the stacked InfoNCE against the per-task one, the predictor's attention
against flax's with an all-true mask."""

import functools
import importlib.util
import sys
from pathlib import Path

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hissd.mamujoco.sampler import TransitionSampler
from hissd.methods import build
from hissd.methods.hissd_nets import agent_attention
from hissd.methods.losses import multi_task_info_nce, stacked_info_nce

REFERENCE = Path(__file__).resolve().parents[2] / "benchmarks" / "hissd_mujoco_reference.py"
# Float32 rounding: the restructured update sums in other orders (matrix products on rows
# instead of [N, B, K] blocks, one logsumexp over the stacked negatives), about 1e-7 of each
# number per operation; three Adam steps keep it below these.
RTOL, ATOL = 2e-5, 1e-6
UPDATES = 3


def reference_module():
    """The frozen implementation, imported from its file (registered first: its dataclasses
    resolve their annotations through ``sys.modules``)."""
    name = "hissd_mujoco_reference"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, REFERENCE)
        sys.modules[name] = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(sys.modules[name])
    return sys.modules[name]


@functools.cache
def setup():
    """``(method, reference, batch, statistics)``: the tiny preset's method, the reference
    with the same config, a fixed batch of three source tasks (the disabled agent of
    back-thigh among them) and the data's statistics (the input pipeline is not the
    identity)."""
    from conftest import _random_mujoco_dataset

    tasks = [_random_mujoco_dataset("halfcheetah-complete", episodes=1, steps=20),
             _random_mujoco_dataset("halfcheetah-back-thigh", episodes=1, steps=20, seed=1),
             _random_mujoco_dataset("halfcheetah-front-shin", episodes=1, steps=20, seed=2)]
    sampler = TransitionSampler(tasks, 16)
    batch = sampler.sample_tasks(sampler.data, jax.random.PRNGKey(0))
    method, _ = build("hissd-mujoco", "tiny")
    reference = reference_module().HissdMujoco(method.config)
    return method, reference, batch, sampler.statistics(sampler.data)


# The attention's key bias adds one number to all of a query's logits, which the softmax
# ignores: its exact gradient is 0, its computed one rounding, which Adam scales to steps of
# up to lr whatever its size. It changes no output; it is compared with the looser bound.
KEY_BIAS = "['MultiHeadDotProductAttention_0']['key']['bias']"


def assert_trees_close(got, expected, what: str, rtol: float = RTOL, atol: float = ATOL,
                       skip: str | None = None):  # fmt: skip
    paths = jax.tree_util.tree_flatten_with_path(expected)[0]
    assert jax.tree.structure(got) == jax.tree.structure(expected), what
    for (path, want), have in zip(paths, jax.tree.leaves(got), strict=True):
        if skip is not None and skip in jax.tree_util.keystr(path):
            continue
        np.testing.assert_allclose(have, want, rtol=rtol, atol=atol,
                                   err_msg=f"{what}: {jax.tree_util.keystr(path)}")  # fmt: skip


def test_the_initial_state_is_the_references():
    method, reference, batch, statistics = setup()
    key = jax.random.PRNGKey(1)
    got = jax.jit(method.init)(key, batch, statistics)
    want = jax.jit(reference.init)(key, batch, statistics)
    assert jax.tree.structure(got) == jax.tree.structure(want)
    for have, expected in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_array_equal(have, expected)


def test_the_losses_and_their_gradients_are_the_references():
    method, reference, batch, statistics = setup()
    state = jax.jit(method.init)(jax.random.PRNGKey(1), batch, statistics)
    batch = state.normaliser.batch(batch)  # what the losses see in the update
    key = jax.random.PRNGKey(2)
    assert_trees_close(jax.jit(method.losses)(state, batch, key),
                       jax.jit(reference.losses)(state, batch, key), "losses")

    def gradients(m):
        local_target, next_value = m.targets(state.value_target, batch)
        value_now = reference.value_net(batch).apply(state.value, batch.obs * batch.feature_mask[
            :, None], batch.state)  # fmt: skip
        terms = {
            "value": lambda p: m.value_loss(p, batch, next_value),
            "planner": lambda p: m.planner_loss(p, state.value_target, batch, value_now,
                                                local_target, state.state_scale),
            "controller": lambda p: m.controller_loss(p, state.task_target, batch, key),
        }  # fmt: skip
        params = {"value": state.value, "planner": state.planner,
                  "controller": (state.planner, state.controller)}  # fmt: skip
        return {name: jax.grad(lambda p, f=f: f(p)[0])(params[name]) for name, f in terms.items()}

    got, want = jax.jit(lambda: gradients(method))(), jax.jit(lambda: gradients(reference))()
    for name in want:
        # a gradient's rounding is relative to its largest entries (the key bias's are all
        # rounding, KEY_BIAS)
        scale = max(float(jnp.abs(g).max()) for g in jax.tree.leaves(want[name]))
        assert_trees_close(got[name], want[name], f"{name} gradient", atol=1e-5 * scale)


def test_updates_give_the_references_state_and_metrics():
    method, reference, batch, statistics = setup()
    ours = theirs = jax.jit(method.init)(jax.random.PRNGKey(1), batch, statistics)
    update, reference_update = jax.jit(method.update), jax.jit(reference.update)
    for i in range(UPDATES):
        key = jax.random.PRNGKey(10 + i)
        ours, got = update(ours, batch, key)
        theirs, want = reference_update(theirs, batch, key)
        assert_trees_close(got, want, f"metrics of update {i + 1}")
    params = ("value", "value_target", "planner", "controller", "task_target")
    assert_trees_close({p: getattr(ours, p) for p in params},
                       {p: getattr(theirs, p) for p in params}, "parameters", skip=KEY_BIAS)
    # the whole state, the key bias and the optimisers' flat moments included
    assert_trees_close(ours, theirs, "state", atol=UPDATES * method.config.lr)


def test_the_stacked_info_nce_is_the_per_task_one():
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    queries, positives = (jax.random.normal(k, (4, 8, 5)) for k in keys)
    per_task = lambda q, p: multi_task_info_nce(jax.random.PRNGKey(4), list(q), list(p), 0.1)
    stacked = lambda q, p: stacked_info_nce(q, p, 0.1)
    np.testing.assert_allclose(stacked(queries, positives), per_task(queries, positives),
                               rtol=1e-6)  # fmt: skip
    grad = jax.grad(stacked, (0, 1))(queries, positives)
    expected = jax.grad(per_task, (0, 1))(queries, positives)
    for have, want in zip(grad, expected, strict=True):
        np.testing.assert_allclose(have, want, rtol=1e-5, atol=1e-7)
    assert float(stacked_info_nce(queries[:1], positives[:1], 0.1)) == 0.0


@pytest.mark.parametrize("heads", [1, 2])
def test_the_agent_attention_is_flaxs_with_every_key_seen(heads):
    keys = jax.random.split(jax.random.PRNGKey(5), 3)
    q, k, v = (jax.random.normal(key, (3, 4, 6, heads, 8)) for key in keys)
    every_key = jnp.ones((3, 4, 1, 1, 6), jnp.bool_)
    np.testing.assert_allclose(agent_attention(q, k, v),
                               nn.dot_product_attention(q, k, v, mask=every_key),
                               rtol=1e-5, atol=1e-6)  # fmt: skip
