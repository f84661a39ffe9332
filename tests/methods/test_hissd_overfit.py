"""HiSSD's behaviour-cloning path overfits a tiny dataset (a learning sanity check)."""

import functools

import jax
import pytest

from hissd.behavior.collect import episodes_to_data
from hissd.behavior.policies import DEFAULT_POLICY_DIR, load_actor
from hissd.data.sampler import MultiTaskSampler
from hissd.envs import SmaxTask
from hissd.methods.hissd import Hissd, HissdConfig
from hissd.rollout import make_episode_rollout
from hissd.training import compiled_programs

# The committed 3m medium policy: a decentralised MAPPO-size actor, so its greedy action is
# a function of each agent's own observation, which a decentralised learner can match
# (3m's expert is a MAT, whose actions also depend on the other agents' observations and
# actions: a decentralised policy cannot copy those exactly).
EXPERT = DEFAULT_POLICY_DIR / "shared" / "3m" / "medium.msgpack"


@functools.cache
def greedy_expert_data(name: str, episodes: int = 4):
    """Greedy actions of a committed decentralised 3m behaviour policy: a learnable target."""
    policy, params = load_actor(EXPERT)
    task = SmaxTask(name)
    rollout = jax.jit(make_episode_rollout(policy, task, episodes, greedy=True))
    return task.spec, episodes_to_data(jax.device_get(rollout(params, jax.random.PRNGKey(0))))


@pytest.mark.skipif(not EXPERT.exists(), reason="behaviour policy for 3m not present")
def test_behaviour_cloning_overfits_a_tiny_dataset():
    sampler = MultiTaskSampler([greedy_expert_data("3m"), greedy_expert_data("4m")], 2)
    # beta = 0: the controller loss is behaviour cloning only (value and planner steps
    # still run, as in every HiSSD update)
    method = Hissd(HissdConfig(dim=16, mlp_dim=32, contrastive_samples=8, beta=0.0, lr=3e-3))
    key = jax.random.PRNGKey(0)
    init, step = compiled_programs(method, sampler)
    state = init(sampler.data, key)
    accuracies = []
    for i in range(90):
        state, metrics = step(state, sampler.data, key, i)
        accuracies.append(float(metrics["action_accuracy"]))
    assert accuracies[0] < 0.5
    assert min(accuracies[-5:]) > 0.9
