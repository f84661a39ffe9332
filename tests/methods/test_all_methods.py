"""Every registered SMAX method and variant: it learns on a tiny dataset, and its policy
acts on a small and a large map with the same parameters, with valid actions only (the
MaMuJoCo methods: tests/methods/test_continuous_methods.py)."""

import jax
import numpy as np
import pytest

from hissd.data.sampler import MultiTaskSampler
from hissd.evaluation import evaluate
from hissd.methods import METHODS, build
from hissd.training import compiled_programs

# One xdist worker per method, so that each method is trained (and compiled) once; HiSSD
# and its ablations share a worker with tests/methods/test_hissd_ablations.py, which reads
# the same training (conftest._tiny_training) and compares the variants with full HiSSD.
HISSD_FAMILY = {name for name in METHODS if name.startswith("hissd")}
SMAX_METHODS = sorted(name for name, entry in METHODS.items() if entry.kind == "smax")
ALL = [pytest.param(name, marks=pytest.mark.xdist_group(
    "hissd-family" if name in HISSD_FAMILY else name)) for name in SMAX_METHODS]  # fmt: skip
# variants that change only HiSSD's training objective act with HiSSD's own policy code
OBJECTIVE_ONLY = {"hissd-no-prediction", "hissd-half-negative", "hissd-l2-loss"}
ACTING = [p for p in ALL if p.values[0] not in OBJECTIVE_ONLY]


def trained(name: str):
    """``(method, final state, losses)`` of the method's tiny training."""
    from conftest import _tiny_training

    method, _, states, metrics = _tiny_training(name)
    return method, states[-1], [float(m["loss"]) for m in metrics]


@pytest.mark.parametrize("name", ALL)
def test_a_few_updates_lower_the_training_loss(name):
    _, _, losses = trained(name)
    assert np.all(np.isfinite(losses))
    assert np.mean(losses[-3:]) < np.mean(losses[:3])


@pytest.mark.parametrize("name", ALL)
def test_update_keeps_the_state_types_so_the_step_compiles_once(name):
    from conftest import _tiny_training

    method, sampler, states, _ = _tiny_training(name)
    fresh = jax.eval_shape(lambda: states[-1])
    key = jax.random.PRNGKey(0)
    init = jax.eval_shape(lambda: method.init(key, sampler.sample_tasks(sampler.data, key)))
    # a weakly typed or re-shaped leaf would make the second call compile again
    avals = lambda tree: [(x.shape, x.dtype, x.weak_type) for x in jax.tree.leaves(tree)]
    assert avals(init) == avals(fresh)


@pytest.mark.parametrize("name", ACTING)
@pytest.mark.parametrize("map_name", ["3m", "13m_vs_15m"])
def test_policy_acts_on_any_map_with_valid_actions(name, map_name):
    method, state, _ = trained(name)
    result = evaluate(method.policy, method.policy_params(state), map_name, episodes=2)
    assert result.episodes == 2 and result.invalid_actions == 0


def test_variant_names_are_the_registry_names():
    for name in METHODS:
        method, _ = build(name, "tiny")
        assert method.name == name


def test_odis_switches_from_skill_discovery_to_conservative_q_learning():
    from conftest import _random_dataset

    sampler = MultiTaskSampler([_random_dataset("3m"), _random_dataset("4m")], 3)
    from conftest import TINY_OVERRIDES

    method, _ = build("odis", "tiny", [*TINY_OVERRIDES, "pretrain_updates=3"])
    key = jax.random.PRNGKey(0)
    init, step = compiled_programs(method, sampler)
    state = init(sampler.data, key)
    metrics, decoders = [], []
    for i in range(14):
        state, m = step(state, sampler.data, key, i)
        metrics.append(jax.device_get(m))
        decoders.append(jax.device_get(state.discovery["decoder"]))
    # discovery: no TD term yet; then the skill-value phase, whose loss goes down
    assert all(m["td_loss"] == 0 for m in metrics[:3])
    assert all(m["td_loss"] > 0 and m["skill_entropy"] == 0 for m in metrics[3:])
    q_losses = [float(m["loss"]) for m in metrics[3:]]
    assert np.mean(q_losses[-3:]) < np.mean(q_losses[:3])
    # the skills the encoder found are not all one
    assert metrics[2]["skill_entropy"] > 0.1
    # the action decoder learns in discovery, then is frozen (no gradient in phase 2)
    same = lambda a, b: all(jax.tree.leaves(jax.tree.map(np.array_equal, a, b)))
    assert not same(decoders[0], decoders[2])
    assert all(same(decoders[2], later) for later in decoders[3:])


@pytest.mark.xdist_group("bc-r")
def test_bc_r_return_conditioning_changes_the_action_distribution():
    method, state, _ = trained("bc-r")
    params = method.policy_params(state)
    from hissd.envs import TokenLayout, get_map
    from hissd.envs.smax import SmaxTask
    from hissd.envs.tokens import observation_tokens

    task = SmaxTask("3m")
    _, tr = task.reset(jax.random.PRNGKey(0))
    layout = TokenLayout.for_map(get_map("3m"))
    tokens = observation_tokens(layout, tr.obs, jax.numpy.full((3,), -1))
    carry = method.policy.initial_carry(layout)

    def logits(target):
        p = {**params, "target_return": jax.numpy.asarray(target)}
        rtg = jax.numpy.broadcast_to(p["target_return"], (3,))
        out, _ = method.agent.apply(p["agent"], tokens, carry[0], rtg)
        return np.asarray(out)

    assert not np.allclose(logits(0.0), logits(5.0), atol=1e-4)
