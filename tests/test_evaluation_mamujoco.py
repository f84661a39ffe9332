"""The MaMuJoCo evaluator: the result record the reports read, the same episodes whichever
vectorisation plays them, and a run of such records read back with the return as metric."""

import json

import jax
import numpy as np
import pytest

from hissd.envs import get_task_set
from hissd.evaluation import EvalResult, summarise
from hissd.experiments.marl_eval import to_marl_eval
from hissd.mamujoco.env import get_mujoco_task
from hissd.mamujoco.evaluation import evaluate_mujoco, evaluate_mujoco_tasks, run_episodes
from hissd.mamujoco.policy import MLPPolicy, UniformRandomPolicy, ZeroPolicy
from hissd.runs import load_run

STEPS = 20


def spec(name="halfcheetah-back-shin"):
    return get_mujoco_task(name).with_episode_limit(STEPS)


def test_result_is_the_record_the_reports_read():
    result = evaluate_mujoco(UniformRandomPolicy(), None, spec(), episodes=3, seed=0)
    assert isinstance(result, EvalResult)
    assert result.metric == "return" and result.score == result.mean_return
    assert result.episodes == 3 and result.lengths.tolist() == [STEPS] * 3
    assert result.mean_return == pytest.approx(float(np.mean(result.returns)))
    assert result.win_rate == 0.0 and result.invalid_actions == 0
    summary = result.summary()
    assert summary["metric"] == "return" and summary["episodes"] == 3
    json.dumps(summary)  # JSON-ready
    # the same seed gives the same episodes; another seed other ones
    again = evaluate_mujoco(UniformRandomPolicy(), None, spec(), episodes=3, seed=0)
    np.testing.assert_array_equal(again.returns, result.returns)
    other = evaluate_mujoco(UniformRandomPolicy(), None, spec(), episodes=3, seed=1)
    assert not np.allclose(other.returns, result.returns)


def test_workers_play_the_same_episodes_as_the_sync_list():
    # one worker: each costs a fresh interpreter's import of hissd.envs (~6 s here)
    policy = MLPPolicy(hidden=(8,))
    params = policy.init(jax.random.PRNGKey(0), spec())
    short = get_mujoco_task("halfcheetah-front-foot").with_episode_limit(5)
    sync = run_episodes(policy, params, short, episodes=3, seed=2, vector="sync", record=True)
    workers = run_episodes(policy, params, short, episodes=3, seed=2, vector="workers",
                           workers=1, record=True)  # fmt: skip
    for name in ("returns", "lengths", "obs", "actions", "state"):
        np.testing.assert_array_equal(sync[name], workers[name])
    assert np.all(sync["actions"][:, :, short.disabled_agent] == 0)  # the applied actions


def test_every_task_of_the_set_with_source_and_unseen_averages():
    task_set = get_task_set("halfcheetah")
    results = evaluate_mujoco_tasks(ZeroPolicy(), None, task_set.tasks, episodes=2,
                                    episode_limit=5, progress=False)  # fmt: skip
    assert list(results) == list(task_set.tasks)
    summary = summarise(task_set, results)
    expected = np.mean([results[n].mean_return for n in task_set.unseen])
    assert summary["unseen_return"] == pytest.approx(expected)
    assert "source_return" in summary and summary["tasks"]["halfcheetah-complete"]["metric"]


def test_a_run_of_mamujoco_records_reads_back_with_the_return(tmp_path):
    """What the trainer writes (summary + evaluations) loads with the return as the score,
    and exports to marl-eval with per-episode returns."""
    result = evaluate_mujoco(ZeroPolicy(), None, spec(), episodes=2)
    record = {**result.summary(), "episode_won": result.won.tolist(),
              "episode_return": result.returns.tolist()}  # fmt: skip
    run = tmp_path / "bc" / "seed0"
    run.mkdir(parents=True)
    (run / "summary.json").write_text(json.dumps({
        "method": "bc", "updates": 10, "final": {result.task: record},
        "train_config": {"task_set": "halfcheetah", "quality": "random", "seed": 0},
    }))  # fmt: skip
    (run / "evaluations.jsonl").write_text(json.dumps({"step": 10, "tasks": {result.task: record}})
                                           + "\n")  # fmt: skip
    loaded = load_run(run)
    assert loaded.final == {result.task: pytest.approx(result.mean_return)}
    assert loaded.curve[-1][1][result.task] == pytest.approx(result.mean_return)
    exported = to_marl_eval([loaded])
    assert list(exported) == ["mamujoco_halfcheetah_random"]
    entry = exported["mamujoco_halfcheetah_random"][result.task]["bc"]["run_0"]
    assert entry["absolute_metrics"] == {"return": pytest.approx(result.returns.tolist())}
    # no win in MaMuJoCo: a return is never exported as a win rate
    assert all("win_rate" not in step for step in entry.values())
