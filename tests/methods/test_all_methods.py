"""Every registered SMAX method and variant: it learns on a tiny dataset, and its policy
acts on a small and a large map with the same parameters, with valid actions only (the
MaMuJoCo methods: tests/methods/test_continuous_methods.py)."""

import itertools

import jax
import numpy as np
import pytest

from hissd.evaluation import evaluate
from hissd.methods import METHODS, build

# One xdist worker per method, so that each method is trained (and compiled) once; HiSSD
# and its ablations share a worker with tests/methods/test_hissd_ablations.py, which reads
# the same training (conftest._tiny_training) and compares the variants with full HiSSD.
HISSD_FAMILY = {name for name in METHODS if name.startswith("hissd")}
SMAX_METHODS = sorted(name for name, entry in METHODS.items() if entry.benchmark == "smax")
ALL = [pytest.param(name, marks=pytest.mark.xdist_group(
    "hissd-family" if name in HISSD_FAMILY else name)) for name in SMAX_METHODS]  # fmt: skip
# variants that change only HiSSD's training objective act with HiSSD's own policy code
OBJECTIVE_ONLY = {"hissd-no-prediction", "hissd-half-negative", "hissd-l2-loss"}
ACTING = [p for p in ALL if p.values[0] not in OBJECTIVE_ONLY]


def trained(name: str):
    """``(method, final state, losses)`` of the method's tiny training; the losses of its
    last phase for a method trained in phases (ODIS: after skill discovery)."""
    from conftest import _tiny_training

    method, _, states, metrics = _tiny_training(name)
    switch = getattr(method.config, "pretrain_updates", 0)
    last_phase = switch if switch < len(metrics) else 0
    return method, states[-1], [float(m["loss"]) for m in metrics[last_phase:]]


@pytest.mark.parametrize("name", ALL)
def test_a_few_updates_lower_the_training_loss(name):
    _, _, losses = trained(name)
    assert np.all(np.isfinite(losses))
    assert np.mean(losses[-3:]) < np.mean(losses[:3])


@pytest.mark.parametrize("name", ALL)
def test_numerics_are_the_recorded_ones(name):
    """Metrics of the first 3 updates and state checksums (tests/methods/numerics.py)."""
    from numerics import check_or_record, numbers

    from conftest import _tiny_training

    _, _, states, metrics = _tiny_training(name)
    check_or_record(name, numbers(metrics, states[3], states[-1]))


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


@pytest.mark.xdist_group("odis")
def test_odis_switches_from_skill_discovery_to_conservative_q_learning():
    from conftest import _tiny_training

    method, _, states, metrics = _tiny_training("odis")  # 3 updates of discovery, then Q
    assert method.config.pretrain_updates == 3 and len(metrics) >= 9
    decoders = [state.discovery["decoder"] for state in states[1:]]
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


@pytest.mark.xdist_group("odis")
def test_odis_with_freeze_decoder_off_trains_the_decoder_on_in_q_learning():
    """The pre-authors'-settings variant: the decoder keeps learning from its
    reconstruction loss, which then enters the phase-2 loss."""
    from conftest import _tiny_training

    _, _, frozen_states, frozen = _tiny_training("odis")
    _, _, states, metrics = _tiny_training("odis", overrides=("freeze_decoder=false",))
    same = lambda a, b: all(jax.tree.leaves(jax.tree.map(np.array_equal, a, b)))
    # the decoder after the 3 discovery updates, then after each Q-learning update
    decoders = [state.discovery["decoder"] for state in states[3:]]
    assert all(not same(a, b) for a, b in itertools.pairwise(decoders))
    # discovery is the same either way; phase 2's loss adds the reconstruction term
    assert same(states[3].discovery, frozen_states[3].discovery)
    for m, f in zip(metrics[3:4], frozen[3:4], strict=True):
        np.testing.assert_allclose(m["loss"], f["loss"] + m["bc_loss"], rtol=1e-5)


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
