"""The MaMuJoCo methods (BC, TD3-BC, IQL, ODIS, HiSSD): each learns on a tiny dataset and
acts within bounds on an unseen task; BC overfits a fixed policy's actions; ODIS switches
from skill discovery to conservative Q-learning; the disabled agent's data action changes
nothing; every task weighs the same whatever its size; methods and data of other kinds
are refused."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hissd.config import ConfigError
from hissd.mamujoco.sampler import TransitionSampler
from hissd.methods import METHODS, build
from hissd.methods.mujoco_common import per_task_mean
from hissd.training import compiled_programs

CONTINUOUS = sorted(name for name, entry in METHODS.items() if entry.benchmark == "mamujoco")
# a higher lr than the tiny preset's, so that a few dozen updates show the loss going down
OVERRIDES = ("lr=0.003",)


def two_tasks(big: int = 6):
    """The complete task (6 acting agents, 1 short episode) beside back-thigh (5 acting
    agents, ``big`` episodes): tasks of very different sizes."""
    from conftest import _random_mujoco_dataset

    return [_random_mujoco_dataset("halfcheetah-complete", episodes=1, steps=20),
            _random_mujoco_dataset("halfcheetah-back-thigh", episodes=big, steps=20, seed=1)]


@functools.cache
def trained(name: str, updates: int = 40):
    """``(method, sampler, first state, final state, metrics per update)`` of ``updates``
    compiled trainer steps at the tiny preset, every step with the same key."""
    sampler = TransitionSampler(two_tasks(), 32)
    method, _ = build(name, "tiny", OVERRIDES)
    key = jax.random.PRNGKey(0)
    init, step = compiled_programs(method, sampler, "fast")
    state = first = init(sampler.data, key)
    metrics = []
    for i in range(updates):
        state, m = step(state, sampler.data, key, i)
        metrics.append(jax.device_get(m))
        if i + 1 == 3:
            AFTER_3_UPDATES[name] = state
    return method, sampler, first, state, metrics


AFTER_3_UPDATES: dict = {}  # trained()'s state after its third update, per method


def trained_states(name: str):
    """``(state after 3 updates, final state)`` of :func:`trained`."""
    final = trained(name)[3]
    return AFTER_3_UPDATES[name], final


@pytest.mark.parametrize("name", CONTINUOUS)
def test_a_few_updates_lower_the_loss(name):
    *_, metrics = trained(name)
    losses = np.array([float(m["loss"]) for m in metrics])
    assert np.all(np.isfinite(losses))
    assert np.mean(losses[-5:]) < np.mean(losses[:5])


@pytest.mark.parametrize("name", CONTINUOUS)
def test_numerics_are_the_recorded_ones(name):
    """Metrics of the first 3 updates and state checksums (tests/methods/numerics.py)."""
    from numerics import check_or_record, numbers

    *_, metrics = trained(name)
    states = trained_states(name)
    check_or_record(name, numbers(metrics, states[0], states[1]))


@pytest.mark.parametrize("name", CONTINUOUS)
def test_policy_acts_within_bounds_on_an_unseen_task(name):
    from hissd.mamujoco.env import get_mujoco_task
    from hissd.mamujoco.evaluation import evaluate_mujoco

    method, _, _, state, _ = trained(name)
    spec = get_mujoco_task("halfcheetah-front-foot").with_episode_limit(10)
    result = evaluate_mujoco(method.policy, method.policy_params(state), spec, episodes=2)
    assert result.metric == "return" and np.isfinite(result.mean_return)
    assert result.invalid_actions == 0  # tanh outputs: nothing for the environment to clip


@pytest.mark.parametrize("name", CONTINUOUS)
def test_the_disabled_agents_data_action_changes_nothing(name):
    method, sampler, state, _, _ = trained(name)
    key = jax.random.PRNGKey(3)
    batch = sampler.sample_tasks(sampler.data, key)
    assert float((1 - batch.action_mask).sum()) == 1  # back-thigh's agent 0
    noise = jax.random.uniform(jax.random.PRNGKey(4), batch.actions.shape, minval=-1, maxval=1)
    altered = batch.replace(actions=batch.actions + noise * (1 - batch.action_mask[:, None]))
    assert not np.allclose(altered.actions, batch.actions)
    # step 1: an update with TD3-BC's delayed actor step; ODIS: both of its phases
    steps = [1, method.config.pretrain_updates] if name == "odis-mujoco" else [1]
    update = jax.jit(method.update)
    for step in steps:
        start = state.replace(step=jnp.full_like(state.step, step))
        (new, metrics), (new_altered, metrics_altered) = update(start, batch, key), update(
            start, altered, key
        )
        for term in metrics:
            np.testing.assert_allclose(metrics[term], metrics_altered[term], rtol=1e-6,
                                       err_msg=term)  # fmt: skip
        for a, b in zip(jax.tree.leaves(new), jax.tree.leaves(new_altered), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


def split(batch):
    return [jax.tree.map(lambda x, i=i: x[i : i + 1], batch) for i in range(batch.num_tasks)]


@pytest.mark.parametrize("name", CONTINUOUS)
def test_every_task_weighs_the_same_whatever_its_size(name):
    """Two tasks, one of 20 transitions and one of 600, one with 6 acting agents and one
    with 5: every loss term of the two-task batch is the mean of the tasks' own terms."""
    sampler = TransitionSampler(two_tasks(big=30), 64)
    assert sampler.sizes == (20, 600)
    batch = sampler.sample_tasks(sampler.data, jax.random.PRNGKey(0))
    # the stochastic target smoothing off, so TD3-BC's critic term is a plain function
    method, _ = build(name, "tiny", ["policy_noise=0.0"] if name == "td3-bc" else [])
    key = jax.random.PRNGKey(1)
    state = jax.jit(method.init)(key, batch)
    if name == "td3-bc":
        state = state.replace(step=jnp.ones_like(state.step))  # this update moves the actor
    if name == "iql":
        # value, policy and Q terms at fixed parameters and targets (an IQL update feeds
        # the updated value network to the others, which mixes the tasks' gradients)
        ones = jnp.ones((*batch.reward.shape, 6))
        terms = jax.jit(lambda b: {
            "value_loss": method.value_loss(state.value, b.reward[..., None] * 0.5, b),
            "actor_loss": method.actor_loss(state.actor, ones[: b.num_tasks], b),
            "critic_loss": method.critic_loss(state.critic, b.reward[..., None], b),
        })  # fmt: skip
    elif name == "odis-mujoco":
        # the Q-learning phase's terms (discovery draws Gumbel noise of the batch's shape)
        terms = jax.jit(lambda b: method.value_loss(state.values, state.target, state.discovery,
                                                    b)[1])  # fmt: skip
    elif name == "hissd-mujoco":
        # value, planner and behaviour-cloning terms at fixed parameters (InfoNCE pairs the
        # tasks by definition; an update feeds each step's parameters to the next)
        names = ("value_loss", "planner_loss", "bc_loss")
        losses = jax.jit(method.losses)
        terms = lambda b: {k: v for k, v in losses(state, b, key).items() if k in names}
    else:
        update = jax.jit(method.update)
        names = ("bc_loss",) if name == "bc" else ("critic_loss", "bc_loss")
        terms = lambda b: {k: v for k, v in update(state, b, key)[1].items() if k in names}
    both, alone = terms(batch), [terms(b) for b in split(batch)]
    for term, value in both.items():
        np.testing.assert_allclose(value, np.mean([t[term] for t in alone]), rtol=1e-5,
                                   err_msg=term)  # fmt: skip
    # the helper itself: tasks of 6 and 5 real values, not the pooled mean of the 11
    values = jnp.array([[1.0] * 6, [3.0] * 5 + [100.0]])
    mask = jnp.array([[1.0] * 6, [1.0] * 5 + [0.0]])
    np.testing.assert_allclose(per_task_mean(values, mask), 2.0)


def test_odis_switches_from_skill_discovery_to_conservative_q_learning():
    sampler = TransitionSampler(two_tasks(), 32)
    method, _ = build("odis-mujoco", "tiny", [*OVERRIDES, "pretrain_updates=3"])
    key = jax.random.PRNGKey(0)
    init, step = compiled_programs(method, sampler, "fast")
    state = init(sampler.data, key)
    metrics, decoders = [], []
    for i in range(20):
        state, m = step(state, sampler.data, key, i)
        metrics.append(jax.device_get(m))
        decoders.append(jax.device_get(state.discovery["decoder"]))
    # discovery: no TD term yet; then the skill-value phase, whose loss goes down
    assert all(m["td_loss"] == 0 and m["skill_ce"] == 0 for m in metrics[:3])
    assert all(m["td_loss"] > 0 and m["prior_kl"] == 0 for m in metrics[3:])
    q_losses = [float(m["loss"]) for m in metrics[3:]]
    assert np.mean(q_losses[-3:]) < np.mean(q_losses[:3])
    # the skills the encoder found are not all one
    batch = state.normaliser.batch(sampler.sample_tasks(sampler.data, key))
    labels = np.asarray(method.labels(state.discovery["encoder"], batch))
    assert len(np.unique(labels[np.broadcast_to(np.asarray(batch.acting()), labels.shape) > 0])) > 1
    # the action decoder learns in discovery, then is frozen (no gradient in phase 2)
    same = lambda a, b: all(jax.tree.leaves(jax.tree.map(np.array_equal, a, b)))
    assert not same(decoders[0], decoders[2])
    assert all(same(decoders[2], later) for later in decoders[3:])


def test_bc_overfits_a_fixed_policys_actions():
    """BC regresses onto a fixed (randomly initialised) MLP policy's actions: after 400
    updates on 2 episodes of 25 steps its squared error on the acting agents is below
    3e-4, 0.3 % of the actions' variance (0.1)."""
    from hissd.mamujoco.collect import collect_mujoco_episodes
    from hissd.mamujoco.env import get_mujoco_task, policy_features
    from hissd.mamujoco.policy import MLPPolicy

    spec = get_mujoco_task("halfcheetah-back-foot")
    teacher = MLPPolicy(hidden=(16,))
    data = collect_mujoco_episodes(teacher, teacher.init(jax.random.PRNGKey(7), spec),
                                   spec.with_episode_limit(25), episodes=2)  # fmt: skip
    acting = spec.action_mask() > 0
    variance = float(np.var(data.actions[:, :25][..., acting]))
    assert variance > 0.05
    sampler = TransitionSampler([(spec, data)], 50)
    method, _ = build("bc", "tiny", ["hidden=[64,64]", "lr=0.003"])
    key = jax.random.PRNGKey(0)
    init, step = compiled_programs(method, sampler, "fast")
    state = init(sampler.data, key)
    for i in range(400):
        state, metrics = step(state, sampler.data, key, i)
    assert float(metrics["bc_loss"]) < 3e-4
    # on every transition of the data, not only the last batch
    features = jnp.asarray(policy_features(spec, data.obs[:, :25]))
    predicted = method.policy.act(method.policy_params(state), features.reshape(50, 6, 15),
                                  jnp.asarray(spec.feature_mask()), key)  # fmt: skip
    error = (np.asarray(predicted).reshape(2, 25, 6, 1) - data.actions[:, :25]) ** 2
    assert float(error[..., acting].mean()) < 3e-4


def test_an_action_size_other_than_the_datas_is_refused():
    sampler = TransitionSampler(two_tasks()[:1], 4)
    batch = sampler.sample_tasks(sampler.data, jax.random.PRNGKey(0))
    for name in CONTINUOUS:
        method, _ = build(name, "tiny", ["action_dim=2"])
        with pytest.raises(ConfigError) as error:
            method.init(jax.random.PRNGKey(0), batch)
        text = str(error.value)
        assert "\n" not in text and "'action_dim' is 2" in text and "1 dimensions" in text


def test_a_method_and_a_task_set_of_different_kinds_are_refused(tmp_path):
    from hissd.methods.bc import BehaviourCloning
    from hissd.training import TrainConfig, train

    for name, task_set in (("bc", "marine-hard"), ("bc-t", "halfcheetah")):
        with pytest.raises(ConfigError) as error:
            build(name, "tiny", task_set=task_set)
        assert "\n" not in str(error.value) and "expected one of" in str(error.value)
    with pytest.raises(ConfigError, match="unknown config 'demo' for the mamujoco method"):
        build("iql", "demo")
    # the trainer too, before anything is compiled
    with pytest.raises(ConfigError, match="'bc-t' trains on smax task sets"):
        train(BehaviourCloning(), TrainConfig(task_set="halfcheetah"), tmp_path, two_tasks(),
              progress=False)  # fmt: skip


def shifted_update_terms(name: str, overrides: tuple[str, ...] = ()) -> list:
    """The metrics of one update (ODIS: one of each phase) on :func:`two_tasks` and on the
    same data with every feature and state shifted by a constant and every reward times
    10, from the same key."""
    import dataclasses

    shifted = [(spec, dataclasses.replace(data, obs=data.obs + 5.0, state=data.state - 3.0,
                                          reward=data.reward * 10.0))
               for spec, data in two_tasks()]  # fmt: skip
    method, _ = build(name, "tiny", overrides)
    key = jax.random.PRNGKey(0)
    init, update = jax.jit(method.init), jax.jit(method.update)
    steps = [0, method.config.pretrain_updates] if name == "odis-mujoco" else [0]
    terms = []
    for datasets in (two_tasks(), shifted):
        sampler = TransitionSampler(datasets, 32)
        batch = sampler.sample_tasks(sampler.data, key)
        state = init(key, batch, sampler.statistics(sampler.data))
        terms.append([jax.device_get(update(state.replace(step=jnp.full_like(state.step, i)),
                                            batch, key)[1]) for i in steps])  # fmt: skip
    return terms


@pytest.mark.parametrize("name", CONTINUOUS)
def test_losses_see_the_data_only_through_its_normalisation(name):
    """Every method standardises observations and states and scales rewards by 1000 over
    the return range by default (the one input pipeline, :func:`hissd.methods.
    mujoco_common.input_normaliser`): shifting every feature and state by a constant and
    multiplying every reward by 10 leaves each loss term of an update as it was (ODIS:
    both phases), on one scale whatever the data's units."""
    terms = shifted_update_terms(name)
    for before, after in zip(*terms, strict=True):
        for term in before:
            if term == "reward_scale":  # the one number that must move: 10x smaller
                np.testing.assert_allclose(after[term], before[term] / 10, rtol=1e-5)
                continue
            np.testing.assert_allclose(after[term], before[term], rtol=2e-3, atol=1e-5,
                                       err_msg=term)  # fmt: skip


def test_every_method_learns_from_one_input_pipeline():
    """The normalisation is one switch for all five methods: on, every method's state holds
    the same numbers (the source data's statistics); off (``normalise=false``), every one
    holds the identity, and the data's units reach the losses (the shifted data of
    :func:`shifted_update_terms` move BC's loss)."""
    sampler = TransitionSampler(two_tasks(), 32)
    key = jax.random.PRNGKey(0)
    batch, statistics = sampler.sample_tasks(sampler.data, key), sampler.statistics(sampler.data)
    pipelines = {}
    for normalise in ("true", "false"):
        for name in CONTINUOUS:
            method, _ = build(name, "tiny", (f"normalise={normalise}",))
            assert method.uses_data_statistics
            pipelines[name, normalise] = method.init(key, batch, statistics).normaliser
    for normalise in ("true", "false"):
        first = jax.tree.leaves(pipelines[CONTINUOUS[0], normalise])
        for name in CONTINUOUS[1:]:
            for got, want in zip(jax.tree.leaves(pipelines[name, normalise]), first,
                                 strict=True):  # fmt: skip
                np.testing.assert_array_equal(got, want)
    on, off = pipelines["bc", "true"], pipelines["bc", "false"]
    assert float(jnp.abs(on.feature_mean).max()) > 0.01 and float(on.reward_scale) != 1.0
    np.testing.assert_array_equal(off.feature_mean, 0.0)
    np.testing.assert_array_equal(off.feature_std, 1.0)
    np.testing.assert_array_equal(off.state_std, 1.0)
    assert float(off.reward_scale) == 1.0
    before, after = shifted_update_terms("bc", ("normalise=false",))
    assert abs(float(after[0]["bc_loss"]) - float(before[0]["bc_loss"])) > 1e-3
