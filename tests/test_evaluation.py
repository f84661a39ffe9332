"""The vectorised evaluator: scripted baselines' win rates, determinism, action masking."""

import jax.numpy as jnp
import numpy as np
import pytest

from hissd.envs import get_map, get_task_set
from hissd.evaluation import evaluate, evaluate_tasks, summarise
from hissd.policy import HeuristicPolicy, RandomPolicy


@pytest.fixture(scope="module")
def heuristic_3m():
    return HeuristicPolicy(get_map("3m"))


def test_random_policy_never_wins_3m():
    result = evaluate(RandomPolicy(), None, "3m", episodes=256, seed=0)
    assert result.win_rate == 0.0
    assert result.invalid_actions == 0
    assert result.won.shape == result.returns.shape == result.lengths.shape == (256,)
    assert (result.lengths >= 1).all() and (result.lengths <= 100).all()


def test_heuristic_wins_3m_about_half_and_is_deterministic(heuristic_3m):
    first = evaluate(heuristic_3m, None, "3m", episodes=256, seed=0)
    assert 0.35 <= first.win_rate <= 0.65
    assert first.invalid_actions == 0
    again = evaluate(heuristic_3m, None, "3m", episodes=256, seed=0)
    np.testing.assert_array_equal(first.won, again.won)
    np.testing.assert_array_equal(first.returns, again.returns)
    np.testing.assert_array_equal(first.lengths, again.lengths)
    other = evaluate(heuristic_3m, None, "3m", episodes=256, seed=1)
    assert not np.array_equal(first.returns, other.returns)
    # a won battle pays the +1 bonus on top of the enemy health taken (at most 1)
    assert (first.returns[first.won] > 1.0).all()
    assert (first.returns[~first.won] <= 1.0 + 1e-5).all()


class AlwaysAttackFirstEnemy:
    """A buggy policy: attacks enemy 0 whether or not it is in range."""

    def initial_carry(self, layout):
        return ()

    def act(self, params, carry, tokens, avail_actions, key, greedy):
        return jnp.full((tokens.own.shape[0],), 5, jnp.int32), carry


def test_unavailable_actions_are_replaced_and_counted():
    result = evaluate(AlwaysAttackFirstEnemy(), None, "3m", episodes=16, seed=0)
    # at the start nobody is in range, so every alive agent's choice is refused
    assert result.invalid_actions >= 16 * 3
    assert result.win_rate == 0.0


def test_padded_layout_and_task_list_summary():
    results = evaluate_tasks(RandomPolicy(), None, ["3m", "4m"], episodes=8, pad_to=(13, 15),
                             progress=False)  # fmt: skip
    assert list(results) == ["3m", "4m"]
    assert all(r.invalid_actions == 0 for r in results.values())
    summary = summarise(get_task_set("marine-hard"), results)
    assert summary["source_win_rate"] == results["3m"].win_rate
    assert summary["unseen_win_rate"] == results["4m"].win_rate
    assert set(summary["tasks"]["3m"]) >= {"win_rate", "mean_return", "mean_length", "episodes"}


def test_evaluation_and_collection_play_the_same_episodes(heuristic_3m):
    """One episode loop: for the same policy and key the evaluator's outcomes are the
    recorded episodes' (wins, lengths, returns = summed rewards), and an unavailable
    action is replaced by stop in the data as in the evaluation."""
    import jax

    from hissd.envs.smax import SmaxTask
    from hissd.evaluation import make_evaluator
    from hissd.rollout import make_episode_rollout

    task = SmaxTask("3m")
    key = jax.random.PRNGKey(3)
    for policy in (heuristic_3m, AlwaysAttackFirstEnemy()):
        outcome = jax.device_get(make_evaluator(policy, task, 16)(None, key))
        played = jax.device_get(jax.jit(make_episode_rollout(policy, task, 16, greedy=True))(
            None, key))  # fmt: skip
        np.testing.assert_array_equal(outcome["won"], played["won"])
        np.testing.assert_array_equal(outcome["lengths"], played["length"])
        np.testing.assert_allclose(outcome["returns"], played["reward"].sum(1), rtol=1e-5)
        steps = played["filled"]
        chosen = np.take_along_axis(played["avail_actions"], played["actions"][..., None],
                                    axis=-1)[..., 0]  # fmt: skip
        assert chosen[steps].all()  # every recorded action was available
