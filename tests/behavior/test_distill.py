"""Distillation (the imitation step of expert iteration): behaviour cloning of a PPO-learner
checkpoint on a dataset's actions learns them, writes a checkpoint PPO continues from and
the evaluator plays, and refuses a dataset of another map."""

import dataclasses

import jax
import numpy as np
import pytest

from hissd.behavior.collect import episodes_to_data
from hissd.behavior.distill import (
    DistillConfig,
    distill,
    greedy_actions,
    recorded_steps,
    step_weights,
)
from hissd.behavior.policies import DEFAULT_POLICY_DIR, load_actor
from hissd.behavior.ppo_checkpoints import checkpoint_config, load_policy
from hissd.behavior.ppo_config import PPOConfig, agent_for
from hissd.behavior.ppo_update import init_state
from hissd.data import DatasetInfo, write_dataset
from hissd.envs import SmaxTask
from hissd.errors import HissdError
from hissd.rollout import make_episode_rollout

POLICIES = DEFAULT_POLICY_DIR / "shared" / "3m"
pytestmark = pytest.mark.skipif(not (POLICIES / "medium.msgpack").exists(),
                                reason="the committed 3m behaviour policies are not present")


def _greedy_dataset(path, map_name="3m", episodes=6):
    """The committed 3m expert's greedy play: deterministic actions, a learnable target."""
    policy, params = load_actor(POLICIES / "expert.msgpack")
    task = SmaxTask(map_name)
    rollout = jax.jit(make_episode_rollout(policy, task, episodes, greedy=True))
    data = episodes_to_data(jax.device_get(rollout(params, jax.random.PRNGKey(0))))
    write_dataset(path, data, DatasetInfo(task=map_name, quality="expert", seed=0))
    return path


def test_distilled_medium_policy_takes_the_experts_actions_and_ppo_continues_from_it(tmp_path):
    data_path = _greedy_dataset(tmp_path / "expert.h5")
    config = DistillConfig(epochs=40, minibatch=64, lr=3e-3, eval_episodes=0, compile="fast")
    record = distill(POLICIES / "medium.msgpack", [data_path], tmp_path / "out", config,
                     progress=False)  # fmt: skip
    curve = [e["nll"] for e in record["distilled"]["curve"]]
    assert len(curve) == 40 and curve[-1] < 0.3 * curve[0], curve

    # the distilled policy's greedy actions are the expert's on the recorded steps
    policy, params = load_policy(tmp_path / "out" / "distilled.msgpack")
    steps = recorded_steps([data_path], "3m")
    task = SmaxTask("3m")
    actions, alive = greedy_actions(policy, params, task, steps)
    agree = float(np.mean(actions[alive] == steps["actions"][alive]))
    assert agree > 0.9, agree

    # PPO starts from it: the learner's actor is the distilled one
    ppo = PPOConfig(map="3m", agent="mappo", hidden=128, entity_width=32, num_envs=2,
                    init_from=str(tmp_path / "out" / "distilled.msgpack"))  # fmt: skip
    state = init_state(ppo, task, agent_for(ppo))
    same = jax.tree.map(np.array_equal, state.params["actor"], params)  # MAPPO: the actor
    assert all(jax.tree.leaves(same))


def test_a_dataset_of_another_map_is_refused(tmp_path):
    other = _greedy_dataset(tmp_path / "4m.h5", "4m", episodes=2)
    with pytest.raises(HissdError, match=r"4m\.h5: field 'obs': expected shape .* task '3m'"):
        distill(POLICIES / "medium.msgpack", [other], tmp_path / "out",
                DistillConfig(epochs=1, eval_episodes=0), progress=False)  # fmt: skip
    assert not (tmp_path / "out").exists()


def test_changed_decisions_are_weighted_where_the_data_leave_the_starting_policy(tmp_path):
    """The expert's own greedy play: nothing changed for the expert, some of it for the
    medium policy, and exactly those agent-steps carry the weight."""
    steps = recorded_steps([_greedy_dataset(tmp_path / "expert.h5", episodes=2)], "3m")
    task = SmaxTask("3m")
    for name, expect_changed in (("expert", False), ("medium", True)):
        # each checkpoint's own architecture (the 3m expert is a MAT, the medium MAPPO-size)
        _, ppo = checkpoint_config(POLICIES / f"{name}.msgpack")
        ppo = dataclasses.replace(ppo, num_envs=1, init_from=str(POLICIES / f"{name}.msgpack"))
        agent = agent_for(ppo)
        params = init_state(ppo, task, agent).params
        weight = step_weights(agent, task, params, steps, 10.0)
        assert weight.shape == steps["actions"].shape
        assert set(np.unique(weight)) <= {1.0, 10.0}
        assert bool((weight == 10.0).any()) == expect_changed
        np.testing.assert_array_equal(step_weights(agent, task, params, steps, 1.0), 1.0)
