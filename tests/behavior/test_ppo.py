"""The PPO behaviour learner: GAE over auto-reset chunks, restarts, resume, learning, MAT."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hissd.behavior.agents import MatAgent
from hissd.behavior.ppo import train
from hissd.behavior.ppo_config import PPOConfig, agent_for
from hissd.behavior.ppo_update import _fresh_state, gae, init_state, make_train
from hissd.envs import SmaxTask, observation_tokens, state_tokens
from hissd.envs.tokens import pad_avail_actions
from hissd.errors import HissdError
from hissd.evaluation import make_evaluator
from hissd.policy import RandomPolicy

TINY = dict(num_envs=4, rollout_steps=8, hidden=16, entity_width=8, epochs=2, minibatches=2,
            eval_episodes=4, replay_episodes=2, compile="fast")  # fmt: skip


def test_gae_restarts_at_episode_ends_and_bootstraps_cut_episodes():
    # one environment, one agent, gamma 0.9, lambda 0.8; an episode ends in a battle's end
    # at t = 1, the next is cut by the step limit at t = 3 (value of the cut obs: 2.0)
    reward = jnp.array([1.0, 2.0, 3.0, 4.0])[:, None]
    value = jnp.array([0.5, 0.6, 0.7, 0.8])[:, None, None]
    done = jnp.array([False, True, False, True])[:, None]
    terminal = jnp.array([False, True, False, False])[:, None]
    cut = jnp.zeros((4, 1, 1)).at[3].set(2.0)
    last = jnp.full((1, 1), 9.0)  # the next chunk's first value: never used after an end
    adv = gae(reward, value, done, terminal, cut, last, 0.9, 0.8)[:, 0, 0]
    a3 = 4 + 0.9 * 2.0 - 0.8
    a2 = (3 + 0.9 * 0.8 - 0.7) + 0.72 * a3
    a1 = 2 - 0.6  # no bootstrap after a terminal, no continuation into the next episode
    a0 = (1 + 0.9 * 0.6 - 0.5) + 0.72 * a1
    np.testing.assert_allclose(adv, [a0, a1, a2, a3], rtol=1e-6)
    running = gae(reward, value, jnp.zeros_like(done), jnp.zeros_like(done), cut, last, 0.9, 0.8)
    np.testing.assert_allclose(running[3, 0, 0], 4 + 0.9 * 9.0 - 0.8, rtol=1e-6)


def test_environments_restart_inside_a_chunk():
    config = PPOConfig(map="3m", agent="mappo", **{**TINY, "rollout_steps": 64})
    task = SmaxTask("3m")
    agent = agent_for(config)
    state = init_state(config, task, agent)
    state, metrics = make_train(config, task, agent)(state, 1)
    # random play ends a 3m battle in ~20-30 steps: every environment finished at least one
    # episode in 64 steps and is running a fresh one, not stepping a finished battle
    assert int(metrics["episodes"][0]) > config.num_envs
    assert not bool(state.transition.done.any())
    assert int(state.env_steps) == config.num_envs * 64


@pytest.mark.parametrize("agent_name", ["mappo", "mat"])
def test_the_first_state_compiled_in_one_program_equals_the_op_by_op_one(agent_name):
    """init_state compiles the fresh state as one program (kept by the compilation cache,
    so a restarted run does not compile ~200 small ones again); the state, every
    parameter, optimiser moment and reset environment, is the op-by-op one bit for bit
    (MAT's start token too, whose draw XLA would otherwise fold into its scale)."""
    config = PPOConfig(map="3m", agent=agent_name, seed=3, **TINY)
    task = SmaxTask("3m")
    agent = agent_for(config)
    compiled = init_state(config, task, agent)
    op_by_op = _fresh_state(config, task, agent, jax.random.PRNGKey(3))
    leaves = jax.tree.leaves(compiled)
    assert jax.tree.structure(compiled) == jax.tree.structure(op_by_op)
    for a, b in zip(leaves, jax.tree.leaves(op_by_op), strict=True):
        assert (a.dtype, a.weak_type) == (b.dtype, b.weak_type)
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def _signature(tree):
    return jax.tree.map(lambda x: (jnp.shape(x), jnp.asarray(x).dtype), tree)


def test_training_state_keeps_its_types_across_calls():
    # a type change (weak vs strong) would compile the training call a second time
    config = PPOConfig(map="3m", agent="mappo", **TINY)
    task = SmaxTask("3m")
    agent = agent_for(config)
    state = init_state(config, task, agent)
    before = jax.tree.map(lambda x: getattr(x, "weak_type", False), state)
    after_state, _ = make_train(config, task, agent)(state, 1)
    assert jax.tree.map(lambda x: getattr(x, "weak_type", False), after_state) == before


def test_resumed_training_equals_uninterrupted_training(tmp_path):
    config = PPOConfig(map="3m", agent="mappo", eval_every_steps=32, **TINY)
    full = train(dataclasses.replace(config, total_env_steps=64), tmp_path / "full",
                 progress=False)  # fmt: skip
    train(dataclasses.replace(config, total_env_steps=32), tmp_path / "cut", progress=False)
    resumed = train(dataclasses.replace(config, total_env_steps=64), tmp_path / "cut",
                    progress=False)  # fmt: skip
    assert full["updates"] == resumed["updates"] == 2
    assert (tmp_path / "full/resume.msgpack").read_bytes() == (
        tmp_path / "cut/resume.msgpack"
    ).read_bytes()
    metrics = [
        [json.loads(line) for line in (tmp_path / run / "metrics.jsonl").read_text().splitlines()]
        for run in ("full", "cut")
    ]
    assert [m["policy_loss"] for m in metrics[0]] == [m["policy_loss"] for m in metrics[1]]
    assert sorted(p.name for p in (tmp_path / "cut/replay").glob("*.h5")) == [
        "chunk_00001.h5", "chunk_00002.h5"
    ]  # fmt: skip
    # a run resumes only under its own config (the step budget may grow)
    with pytest.raises(HissdError, match=r"config.json: field 'hidden' is 16"):
        train(dataclasses.replace(config, hidden=32), tmp_path / "cut", progress=False)
    # its checkpoints export, load and summarise like the episode learner's
    from hissd.behavior.export import export_behavior
    from hissd.behavior.policies import load_actor
    from hissd.behavior.summary import summarise_policies

    out = export_behavior(tmp_path / "cut", tmp_path / "policies" / "3m", expert_only=True)
    meta = json.loads((out / "behavior.json").read_text())
    assert meta["learner"] == "PPO, MAPPO" and len(meta["selection"]["candidates"]) == 2
    policy, _ = load_actor(out / "expert.msgpack")
    assert type(policy).__name__ == "EntityPolicy"
    table = summarise_policies(tmp_path / "policies")
    assert "| 3m | PPO, MAPPO | from scratch | 0.95" in table
    assert (out / "curve.png").stat().st_size > 1000


@pytest.mark.xdist_group("ppo_learns")
def test_a_few_hundred_updates_beat_random_play_on_3m():
    config = PPOConfig(map="3m", agent="mappo", seed=0, num_envs=16, rollout_steps=16,
                       hidden=32, entity_width=16, lr=2e-3, entropy_coef=0.0, epochs=4,
                       minibatches=2, max_grad_norm=0.5, compile="fast")  # fmt: skip
    task = SmaxTask("3m")
    agent = agent_for(config)
    state, _ = make_train(config, task, agent)(init_state(config, task, agent), 300)
    key = jax.random.PRNGKey(7)
    trained = make_evaluator(agent.policy(), task, 256, greedy=False)
    won = float(np.mean(trained(agent.policy_params(state.params), key)["won"]))
    random_won = float(np.mean(make_evaluator(RandomPolicy(), task, 256)(None, key)["won"]))
    assert random_won < 0.1
    assert won >= 0.4, f"sampled win rate {won:.3f} after 300 updates (random play {random_won})"


def _tokens(name):
    task = SmaxTask(name)
    _, tr = task.reset(jax.random.PRNGKey(3))
    layout = task.layout()
    tokens = observation_tokens(layout, tr.obs, jnp.full((task.num_agents,), -1))
    return tokens, pad_avail_actions(layout, tr.avail_actions), state_tokens(layout,
                                                                             tr.world_state)


def test_mat_decodes_agents_in_order_and_acts_on_any_map():
    agent = MatAgent(hidden=16, entity_width=8)
    tokens, avail, states = _tokens("5m_vs_6m")
    params = agent.init(jax.random.PRNGKey(0), tokens, states)
    net = agent.network
    rep, enemies, _ = net.apply(params, tokens, method=net.encode)
    actions = jnp.array([4, 5, 6, 1, 2])

    def logits(a):
        return net.apply(params, rep, enemies, a, method=net.decode)

    base = logits(actions)
    later = logits(actions.at[3].set(7))  # agent 3's action: rows 0-3 must not change
    np.testing.assert_array_equal(base[:4], later[:4])
    assert not np.allclose(base[4], later[4])
    # sampling, one agent after another, and teacher forcing give the same probabilities
    sampled, log_prob, value = agent.sample(params, tokens, avail, states, jax.random.PRNGKey(1))
    forced, _, forced_value = agent.evaluate(params, tokens, avail, states, sampled)
    np.testing.assert_allclose(log_prob, forced, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(value, forced_value, rtol=1e-6)
    assert bool(jnp.take_along_axis(avail, sampled[:, None], 1).all())
    # the same parameters act on a map with other numbers of agents and enemies
    small, small_avail, small_states = _tokens("3m")
    acted, _, v = agent.sample(params, small, small_avail, small_states, jax.random.PRNGKey(2))
    assert acted.shape == (3,) and v.shape == (3,)
