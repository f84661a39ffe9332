"""The SAC behaviour learner of the MaMuJoCo tasks: its losses against hand-computed values,
the disabled joint kept out of acting and of the entropy, the decentralised actor's
agents acting on their own features only, resume bit-identical to an uninterrupted run
(decentralised, the default), checkpoints that refuse another network, and centralised
checkpoints and configs from before the actor option that still load and act."""

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import serialization

from hissd.errors import HissdError
from hissd.mamujoco.env import MaMuJoCoEnv, get_mujoco_task
from hissd.mamujoco.evaluation import evaluate_mujoco
from hissd.mamujoco.sac import _check_same_run, train
from hissd.mamujoco.sac_checkpoints import load_policy, save_checkpoint
from hissd.mamujoco.sac_config import SACConfig, config_from_record
from hissd.mamujoco.sac_networks import policy_for, squashed_sample
from hissd.mamujoco.sac_update import (
    TaskGeometry,
    _fresh_networks,
    actor_loss,
    critic_loss,
    init_state,
    make_explore,
    soft_target,
    temperature_loss,
)

# 3 rounds of 2 environments x 20 steps; no updates until 40 random steps are in
TINY = SACConfig(task="halfcheetah-back-thigh", num_envs=2, total_env_steps=120,
                 random_steps=40, buffer_size=200, batch_size=8, hidden=16, update_every=10,
                 episode_limit=20, eval_every_steps=40, eval_episodes=2)  # fmt: skip


def test_squashed_log_density_by_hand():
    mean, log_std = jnp.array([[0.3, -0.2]]), jnp.array([[-0.5, 0.1]])
    key = jax.random.PRNGKey(3)
    action, log_prob = squashed_sample(mean, log_std, key, jnp.array([1.0, 0.0]))
    u = np.asarray(mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape))[0, 0]
    std = math.exp(-0.5)
    expected = (-0.5 * ((u - 0.3) / std) ** 2 - math.log(std) - 0.5 * math.log(2 * math.pi)
                - math.log(1 - math.tanh(u) ** 2))  # fmt: skip
    assert float(log_prob[0]) == pytest.approx(expected, rel=1e-5)  # the inactive dim is out
    assert float(action[0, 0]) == pytest.approx(math.tanh(u), rel=1e-6)


def test_joint_log_density_sums_the_enabled_agents_only():
    # three one-joint agents, the middle one disabled: log pi(a) = sum over agents 0 and 2
    mean, log_std = jnp.array([[0.3, 5.0, -0.2]]), jnp.array([[-0.5, 1.5, 0.1]])
    key, active = jax.random.PRNGKey(5), jnp.array([1.0, 0.0, 1.0])
    _, log_prob = squashed_sample(mean, log_std, key, active)
    eps = np.asarray(jax.random.normal(key, mean.shape))[0]
    expected = 0.0
    for k in (0, 2):
        m, ls = float(mean[0, k]), float(log_std[0, k])
        u = m + math.exp(ls) * eps[k]
        expected += (-0.5 * eps[k] ** 2 - ls - 0.5 * math.log(2 * math.pi)
                     - math.log(1 - math.tanh(u) ** 2))  # fmt: skip
    assert float(log_prob[0]) == pytest.approx(expected, rel=1e-5)
    # whatever the disabled agent's Gaussian, the joint density does not move
    _, other = squashed_sample(mean.at[0, 1].set(-3.0), log_std.at[0, 1].set(-4.0), key, active)
    assert float(other[0]) == float(log_prob[0])


def test_the_first_networks_compiled_in_one_program_equal_the_op_by_op_ones():
    """init_state initialises the networks in one compiled program (kept by the
    compilation cache between a killed run and its restart); they are the op-by-op ones
    bit for bit, and the target critic is a copy in buffers of its own (the update call
    donates the state)."""
    spec = get_mujoco_task(TINY.task)
    config = dataclasses.replace(TINY, seed=5)
    state = init_state(config, TaskGeometry.of(spec))
    key, actor, critic = _fresh_networks(config, spec, jax.random.PRNGKey(5))
    for compiled, op_by_op in ((state.key, key), (state.actor, actor), (state.critic, critic),
                               (state.target_critic, critic)):  # fmt: skip
        for a, b in zip(jax.tree.leaves(compiled), jax.tree.leaves(op_by_op), strict=True):
            assert (a.dtype, a.weak_type) == (b.dtype, b.weak_type)
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    pointers = lambda tree: {x.unsafe_buffer_pointer() for x in jax.tree.leaves(tree)}
    assert not pointers(state.critic) & pointers(state.target_critic)


@pytest.mark.parametrize("actor", ["decentralised", "centralised"])
def test_decentralised_agents_act_on_their_own_features_only(actor):
    spec = get_mujoco_task("halfcheetah-back-foot")
    config = dataclasses.replace(TINY, task=spec.name, actor=actor)
    params = init_state(config, TaskGeometry.of(spec)).actor
    mask = jnp.asarray(spec.feature_mask())
    rng = np.random.default_rng(0)
    obs = jnp.asarray(rng.normal(size=(3, 6, spec.feature_size)), jnp.float32) * mask
    perturbed = obs.at[:, 4].add(jnp.asarray(rng.normal(size=(3, spec.feature_size))) * mask[4])
    key = jax.random.PRNGKey(2)
    for stochastic in (True, False):  # the sample (same key) and the mean, tanh(mean)
        policy = policy_for(config, spec, stochastic)
        a, b = (np.asarray(policy.act(params, x, mask, key)) for x in (obs, perturbed))
        others = [0, 1, 2, 3, 5]
        if actor == "decentralised":  # agent 4's features reach agent 4's action only
            np.testing.assert_array_equal(a[:, others], b[:, others])
            assert np.all(a[:, 4] != b[:, 4])
        else:  # the centralised actor's every joint reads every agent (the test's power)
            assert np.all(a[:, others] != b[:, others])


def test_losses_by_hand():
    q = jnp.array([[1.0, 2.0], [3.0, 0.0]])  # [twins, batch]
    target = jnp.array([2.0, 1.0])
    # 0.5 * (mean((1-2)^2, (2-1)^2) + mean((3-2)^2, (0-1)^2)) = 0.5 * (1 + 1)
    assert float(critic_loss(q, target)) == pytest.approx(1.0)
    y = soft_target(jnp.array([1.0, 1.0]), jnp.array([0.0, 1.0]), q, jnp.array([0.5, 0.5]),
                    jnp.float32(0.2), 0.9)  # fmt: skip
    # min over twins (1, 0); 1 + 0.9 (1 - 0.1); a terminal step keeps its reward only
    np.testing.assert_allclose(y, [1.0 + 0.9 * 0.9, 1.0], rtol=1e-6)
    # mean(0.2 * [0.5, -1] - [1, 0]) = mean([-0.9, -0.2])
    assert float(actor_loss(q, jnp.array([0.5, -1.0]), jnp.float32(0.2))) == pytest.approx(-0.55)
    # -log_alpha * mean(log_prob + target) = -(-1) * mean([0.5 - 2, -1 - 2]) = -2.25
    assert float(temperature_loss(jnp.float32(-1.0), jnp.array([0.5, -1.0]), -2.0)) == \
        pytest.approx(-2.25)  # fmt: skip


def test_features_from_the_state_are_the_environments_observations():
    spec = get_mujoco_task("halfcheetah-front-shin")
    geometry = TaskGeometry.of(spec)
    env = MaMuJoCoEnv(spec)
    obs, info = env.reset(seed=4)
    obs, _, _, _, info = env.step(np.full((6, 1), 0.3))
    features = np.asarray(geometry.features(jnp.asarray(info["state"])))
    expected = np.concatenate([obs * spec.obs_mask(), np.eye(6, dtype=np.float32)], 1)
    np.testing.assert_allclose(features.reshape(6, -1), expected, rtol=1e-6)


def test_the_disabled_joint_is_never_acted_and_has_no_entropy_target():
    spec = get_mujoco_task("halfcheetah-back-foot")  # agent 2 disabled
    geometry = TaskGeometry.of(spec)
    assert np.asarray(geometry.action_mask).tolist() == [1, 1, 0, 1, 1, 1]
    config = dataclasses.replace(TINY, task=spec.name)
    state = init_state(config, geometry)
    explore = make_explore(config, geometry)
    states = jnp.asarray(np.random.default_rng(0).normal(size=(5, spec.state_size)), jnp.float32)
    for uniform in (True, False):
        actions = np.asarray(explore(state.actor, states, jax.random.PRNGKey(1), uniform))
        assert np.all(actions[:, 2] == 0.0) and np.all(np.abs(actions[:, [0, 1, 3, 4, 5]]) > 0)


def _params(run_dir):
    files = sorted(run_dir.glob("ckpt_*.msgpack"))
    return files[-1], serialization.msgpack_restore(files[-1].read_bytes())


def test_resume_is_bit_identical_and_checkpoints_load(tmp_path):
    whole = train(TINY, tmp_path / "whole", progress=False)
    assert whole["env_steps"] == 120 and whole["updates"] == 120 - 20  # one call skipped
    train(dataclasses.replace(TINY, total_env_steps=40), tmp_path / "cut", progress=False)
    resumed = train(TINY, tmp_path / "cut", progress=False)  # continues from round 1
    assert resumed["curve"] == [{**e, "wall_s": r["wall_s"]}
                                for e, r in zip(whole["curve"], resumed["curve"], strict=True)]
    (path_a, a), (_, b) = _params(tmp_path / "whole"), _params(tmp_path / "cut")
    jax.tree.map(np.testing.assert_array_equal, a, b)
    metrics = [json.loads(line) for line in (tmp_path / "cut" / "metrics.jsonl").open()]
    assert [m["round"] for m in metrics] == [1, 2, 3]  # the cut run's log has no duplicates

    # the checkpoint acts through the evaluator, sampled and greedy
    spec = get_mujoco_task(TINY.task).with_episode_limit(5)
    for stochastic in (True, False):
        policy, actor = load_policy(path_a, stochastic)
        result = evaluate_mujoco(policy, actor, spec, episodes=2)
        assert result.metric == "return" and result.lengths.tolist() == [5, 5]

    # another network size, another learner's file, another run's config: one-line errors
    bigger = dataclasses.replace(TINY, hidden=32, init_from=str(path_a))
    with pytest.raises(HissdError, match=r"ckpt_00000120.msgpack: a parameter has shape"):
        train(bigger, tmp_path / "bigger", progress=False)
    with pytest.raises(HissdError, match=r"field 'format' is None"):
        path_a.with_suffix(".json").write_text("{}")
        load_policy(path_a)
    with pytest.raises(HissdError, match=r"field 'batch_size' is 8, the resumed run asks for 9"):
        train(dataclasses.replace(TINY, batch_size=9), tmp_path / "whole", progress=False)


def test_a_centralised_checkpoint_from_before_the_actor_option_loads_and_acts(tmp_path):
    # a checkpoint as the committed policies before the option: its config has no "actor"
    config = dataclasses.replace(TINY, actor="centralised")
    spec = get_mujoco_task(config.task)
    state = init_state(config, TaskGeometry.of(spec))
    path = save_checkpoint(tmp_path, state, config, 40, {})
    meta = json.loads(path.with_suffix(".json").read_text())
    del meta["config"]["actor"]
    path.with_suffix(".json").write_text(json.dumps(meta))
    assert config_from_record(meta["config"]).actor == "centralised"
    assert SACConfig().actor == "decentralised"  # while new runs are decentralised
    policy, actor = load_policy(path, stochastic=False)
    assert policy.actor == "centralised"
    result = evaluate_mujoco(policy, actor, spec.with_episode_limit(4), episodes=2)
    assert result.lengths.tolist() == [4, 4]
    # its run resumes as centralised only: under the new default, a one-line refusal
    recorded = {k: v for k, v in dataclasses.asdict(config).items() if k != "actor"}
    _check_same_run(recorded, config, tmp_path)
    with pytest.raises(HissdError, match=r"field 'actor' is 'centralised', the resumed run "
                                         r"asks for 'decentralised'"):  # fmt: skip
        _check_same_run(recorded, TINY, tmp_path)


def test_config_errors_name_the_field():
    with pytest.raises(HissdError, match="field 'update_every' is 7"):
        SACConfig(update_every=7).check()
    with pytest.raises(HissdError, match="field 'random_steps' is 500"):
        SACConfig(random_steps=500, buffer_size=100).check()
    with pytest.raises(HissdError, match="field 'actor' is 'central'"):
        SACConfig(actor="central").check()


def test_export_chooses_on_reevaluation_and_the_data_follow(tmp_path, monkeypatch):
    from hissd.mamujoco import export as export_sac
    from hissd.mamujoco.collect import collect_behaviour_dataset
    from hissd.mamujoco.data import read_continuous_dataset

    run = tmp_path / "run"
    train(TINY, run, progress=False)  # checkpoints at 40, 80, 120 steps (compiled once above)
    # fake the learning curve and the re-evaluations: the rules, not SAC, are under test
    curve_returns = {40: 1500.0, 80: 3400.0, 120: 3100.0}
    fresh_returns = {40: 1450.0, 80: 3200.0, 120: 2950.0}
    lines = [json.loads(x) for x in (run / "evaluations.jsonl").read_text().splitlines()]
    (run / "evaluations.jsonl").write_text("".join(
        json.dumps({**e, "sampled_return": curve_returns[e["env_steps"]]}) + "\n"
        for e in lines))  # fmt: skip
    monkeypatch.setattr(export_sac, "reevaluate", lambda ckpt, episodes: {
        "episodes": episodes, "return": fresh_returns[int(ckpt.stem.split("_")[1])],
        "return_std": 1.0})  # fmt: skip

    # capped at the paper's 3,050: 120 (2,950 re-evaluated), not the curve's best 80
    out = export_sac.export_sac_run(run, tmp_path / "policies" / TINY.task)
    meta = json.loads((out / "behavior.json").read_text())
    assert meta["expert"]["env_steps"] == 120 and meta["expert"]["reevaluated_return"] == 2950
    assert meta["medium"]["env_steps"] == 40  # 1,450 of 2,950: within 0.4-0.6
    assert (out / "curve.png").stat().st_size > 0
    uncapped = export_sac.select_sac_checkpoints(run, max_return=None)
    assert uncapped["expert"]["env_steps"] == 80 and uncapped["medium"]["env_steps"] == 40

    from hissd.behavior.summary import summarise_policies

    table = summarise_policies(tmp_path / "policies")
    assert "## MaMuJoCo (returns)" in table
    assert (f"| {TINY.task} | SAC, decentralised actor, centralised critic | 2,950 (0) "
            "| 1,450 (0) | 120 |") in table  # fmt: skip

    fresh_returns[40] = 2000.0  # 0.68 of the expert: no medium in the band
    with pytest.raises(HissdError, match=r"no medium checkpoint with a return in \[1,180, 1,770\]"):
        export_sac.export_sac_run(run, tmp_path / "other")

    spec = get_mujoco_task(TINY.task).with_episode_limit(6)
    path = collect_behaviour_dataset(spec, "medium-expert", tmp_path / "data",
                                     tmp_path / "policies", episodes=3)  # fmt: skip
    data, info = read_continuous_dataset(path, spec)
    assert data.num_episodes == 6 and info.quality == "medium-expert"
    assert np.all(data.actions[..., 0, :] == 0.0)  # the back thigh is disabled
    expert, expert_info = read_continuous_dataset(tmp_path / "data" / TINY.task / "expert.h5",
                                                  spec)  # fmt: skip
    assert "SAC (decentralised actor" in expert_info.behaviour_policy
    assert expert.num_episodes == 3
    assert (tmp_path / "data" / TINY.task / "expert.md").exists()
    with pytest.raises(HissdError, match=r"no expert behaviour policy for halfcheetah-front-shin"):
        collect_behaviour_dataset("halfcheetah-front-shin", "expert", tmp_path / "data",
                                  tmp_path / "policies")  # fmt: skip
