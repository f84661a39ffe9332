"""MaMuJoCo HalfCheetah tasks: the spec against the installed environment, disabling,
observation padding, a shared policy on every task."""

import numpy as np
import pytest

from hissd.envs import get_task_set
from hissd.mamujoco.env import (
    MUJOCO_TASKS,
    MaMuJoCoEnv,
    UnknownMujocoTaskError,
    features_to_observations,
    get_mujoco_task,
    pad_observations,
    policy_features,
    unpad_observations,
)

STEPS = 20  # short episodes: every test here runs in well under a second of physics


def test_task_set_matches_the_spec():
    task_set = get_task_set("halfcheetah")
    assert task_set.benchmark == "mamujoco"
    disabled = {t.name: t.disabled_name for t in task_set.mujoco_tasks()}
    assert [disabled[n] for n in task_set.source] == [None, "bthigh", "bfoot", "fthigh", "fshin"]
    assert [disabled[n] for n in task_set.unseen] == ["bshin", "ffoot"]
    assert len(MUJOCO_TASKS) == 7
    with pytest.raises(UnknownMujocoTaskError, match="unknown MaMuJoCo task 'halfcheetah-tail'"):
        get_mujoco_task("halfcheetah-tail")
    with pytest.raises(ValueError, match="not SMAX maps"):
        task_set.maps()


def test_spec_sizes_match_the_installed_environment():
    spec = get_mujoco_task("halfcheetah-complete")
    env = MaMuJoCoEnv(spec).parallel_env  # mamujoco_v1.parallel_env("HalfCheetah", "6x1", 1)
    assert tuple(env.observation_space(a).shape[0] for a in env.possible_agents) == (
        9, 9, 8, 9, 9, 8) == spec.obs_sizes  # fmt: skip
    assert all(env.action_space(a).shape == (1,) for a in env.possible_agents)
    assert env.state().shape == (spec.state_size,)
    assert spec.feature_size == 9 + 6


def test_fast_path_equals_the_parallel_environment():
    """Our index maps give what MaMuJoCo's own per-agent functions give."""
    spec = get_mujoco_task("halfcheetah-complete").with_episode_limit(STEPS)
    ours = MaMuJoCoEnv(spec)
    theirs = MaMuJoCoEnv(spec).parallel_env  # an independent MaMuJoCo parallel environment
    obs, info = ours.reset(seed=3)
    ref, _ = theirs.reset(seed=3)
    rng = np.random.default_rng(0)
    for t in range(STEPS):
        expected = pad_observations(spec, [ref[a] for a in theirs.possible_agents])
        np.testing.assert_allclose(obs, expected, rtol=1e-6, atol=1e-6)
        actions = rng.uniform(-1, 1, (6, 1)).astype(np.float32)
        obs, reward, terminated, truncated, info = ours.step(actions)
        ref, ref_reward, *_ = theirs.step({a: actions[k] for k, a in
                                           enumerate(theirs.possible_agents)})  # fmt: skip
        assert reward == pytest.approx(ref_reward["agent_0"], rel=1e-6)
        assert not terminated and truncated == (t == STEPS - 1)
    np.testing.assert_allclose(info["state"], theirs.state(), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("name", ["halfcheetah-back-shin", "halfcheetah-front-foot"])
def test_disabled_joint_gets_zero_and_is_still_observed(name):
    spec = get_mujoco_task(name).with_episode_limit(STEPS)
    env = MaMuJoCoEnv(spec)
    k = spec.disabled_agent
    act_id = int(env.action_index[k, 0])
    qpos_id = int(env.mujoco_env.model.jnt_qposadr[env.mujoco_env.model.actuator_trnid[act_id, 0]])
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    moved = []
    for _ in range(STEPS):
        actions = rng.uniform(-1, 1, (6, 1))
        actions[k] = 1.0  # the policy insists on driving the disabled joint
        obs, _, _, _, info = env.step(actions)
        assert env.data.ctrl[act_id] == 0.0  # what MuJoCo applied
        assert info["applied_action"][k, 0] == 0.0
        others = np.delete(np.arange(6), k)
        np.testing.assert_allclose(env.data.ctrl[env.action_index[others, 0]],
                                   np.clip(actions[others, 0], -1, 1))  # fmt: skip
        moved.append(env.data.qpos[qpos_id])
    # the joint still moves (it is dragged by the others) and its neighbours see it
    assert np.ptp(moved) > 0
    neighbours = [j for j in range(6) if j != k and qpos_id - 1 in env.observation_index[j]]
    assert neighbours, "some agent observes the disabled joint"
    for j in neighbours:
        column = list(env.observation_index[j]).index(qpos_id - 1)
        assert obs[j, column] == pytest.approx(env.data.qpos[qpos_id], abs=1e-6)
    assert np.any(obs[k] != 0)  # the disabled agent itself still observes


def test_observation_padding_round_trips():
    spec = get_mujoco_task("halfcheetah-complete")
    rng = np.random.default_rng(0)
    local = [rng.normal(size=n).astype(np.float32) for n in spec.obs_sizes]
    padded = pad_observations(spec, local)
    assert padded.shape == (6, 9) and padded[2, 8] == 0 and padded[5, 8] == 0
    for a, b in zip(unpad_observations(spec, padded), local, strict=True):
        np.testing.assert_array_equal(a, b)
    features = policy_features(spec, padded[None])
    assert features.shape == (1, 6, 15)
    np.testing.assert_array_equal(features[0, :, 9:], np.eye(6))
    np.testing.assert_array_equal(features_to_observations(spec, features)[0], padded)
    np.testing.assert_array_equal(spec.feature_mask()[:, :9], spec.obs_mask())
    assert spec.obs_mask().sum() == sum(spec.obs_sizes)
    with pytest.raises(ValueError, match="agent 2 observation has 9 features, expected 8"):
        pad_observations(spec, [np.zeros(9)] * 6)


def test_shared_policy_acts_on_every_task():
    """One MLP, one set of parameters, every task of the set: same input and output shapes."""
    import jax

    from hissd.mamujoco.policy import MLPPolicy

    policy = MLPPolicy(hidden=(16,))
    spec0 = get_mujoco_task("halfcheetah-complete")
    params = policy.init(jax.random.PRNGKey(0), spec0)
    act = jax.jit(policy.act)
    for spec in get_task_set("halfcheetah").mujoco_tasks():
        env = MaMuJoCoEnv(spec.with_episode_limit(3))
        obs, _ = env.reset(seed=0)
        features = policy_features(spec, obs[None])
        actions = np.asarray(act(params, features, spec.feature_mask(), jax.random.PRNGKey(1)))
        assert actions.shape == (1, 6, 1) and np.all(np.abs(actions) <= 1)
        env.step(actions[0])
        if spec.disabled_agent is not None:
            assert env.data.ctrl[env.action_index[spec.disabled_agent, 0]] == 0
