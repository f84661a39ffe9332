"""Episode-batch rollouts and collection: format conventions, agreement with the evaluator."""

import functools

import jax
import numpy as np
import pytest

from hissd.behavior.collect import episodes_to_data
from hissd.data import DatasetInfo, read_dataset, write_dataset
from hissd.envs import SmaxTask, TokenLayout, get_map
from hissd.envs.tokens import episode_tokens
from hissd.evaluation import evaluate
from hissd.policy import HeuristicPolicy
from hissd.rollout import make_episode_rollout


@functools.cache
def heuristic_episodes(episodes: int = 256, seed: int = 3):
    task = SmaxTask("3m")
    rollout = jax.jit(make_episode_rollout(HeuristicPolicy(task.spec), task, episodes))
    return jax.device_get(rollout(None, jax.random.PRNGKey(seed)))


def test_rollout_follows_the_pymarl_episode_convention():
    out = heuristic_episodes()
    lengths, filled = out["length"], out["filled"]
    n, t = filled.shape
    assert t == 101
    np.testing.assert_array_equal(filled.sum(1), lengths)
    steps = np.arange(t)[None, :]
    np.testing.assert_array_equal(filled, steps < lengths[:, None])
    # the observation after the last step is stored at index len, nothing after it
    final = out["obs"][np.arange(n), lengths]
    assert (np.abs(final).sum((-1, -2)) > 0).any()
    assert not out["obs"][steps > lengths[:, None]].any()
    # a win ends the battle: terminated on the last step; time-outs are not terminated
    last = out["terminated"][np.arange(n), lengths - 1]
    assert last[out["won"]].all()
    assert (out["terminated"].sum(1) <= 1).all()
    assert not out["reward"][~filled].any()


def test_stored_steps_rebuild_the_tokens_the_policy_saw():
    out = heuristic_episodes()
    layout = TokenLayout.for_map(get_map("3m"))
    actions = out["actions"]
    tokens, _, _ = episode_tokens(layout, out["obs"], out["state"], actions, out["avail_actions"])
    assert tokens.own.shape[:3] == (256, 101, 3)
    # dead agents' stored action is stop
    dead = out["filled"][..., None] & ~np.asarray(tokens.agent_alive)
    assert (actions[dead] == 4).all()


def test_collected_win_rate_agrees_with_the_evaluator(tmp_path):
    data = episodes_to_data(heuristic_episodes())
    path = tmp_path / "3m" / "expert.h5"
    write_dataset(path, data, DatasetInfo(task="3m", quality="expert", seed=3))
    loaded, info = read_dataset(path, get_map("3m"))
    evaluated = evaluate(HeuristicPolicy(get_map("3m")), None, "3m", episodes=256, seed=0,
                         greedy=False)  # fmt: skip
    # two independent samples of 256 battles: 3.5 standard errors of the difference
    tolerance = 3.5 * np.sqrt(2 * 0.25 / 256)
    assert abs(info.summary.win_rate - evaluated.win_rate) < tolerance
    assert abs(float(loaded.episode_return.mean()) - evaluated.mean_return) < 0.25
    assert info.summary.num_episodes == 256


@pytest.mark.parametrize("quality", ["expert", "medium"])
def test_missing_behaviour_policy_is_refused(tmp_path, quality):
    from hissd.behavior.collect import collect_quality
    from hissd.errors import HissdError

    with pytest.raises(HissdError, match=r"none.*no behaviour evaluations"):
        collect_quality("3m", quality, tmp_path / "data", policy_dir=tmp_path / "none")


def test_rollout_search_improves_its_base_policy_and_the_card_says_how(tmp_path):
    """One-step lookahead over simulated futures wins more 3m battles than the committed
    3m medium policy it searches with, and the dataset's card names the search."""
    import json
    import shutil

    from hissd.behavior.collect import (
        DEFAULT_CHUNK,
        SEARCH_CHUNK,
        collect_episodes,
        collect_quality,
    )
    from hissd.behavior.policies import DEFAULT_POLICY_DIR

    source = DEFAULT_POLICY_DIR / "shared" / "3m"
    policies = tmp_path / "policies" / "3m"
    policies.mkdir(parents=True)
    for suffix in (".msgpack", ".json"):  # the medium policy plays the searching expert
        shutil.copy(source / f"medium{suffix}", policies / f"expert{suffix}")
    meta = json.loads((source / "behavior.json").read_text())
    meta["search"] = {"candidates": 8, "horizon": 16}
    (policies / "behavior.json").write_text(json.dumps(meta))

    base = collect_episodes(source / "medium.msgpack", get_map("3m"), 64, seed=0, chunk=64,
                            progress=False, compile_mode="fast")  # fmt: skip
    path = collect_quality("3m", "expert", tmp_path / "data", tmp_path / "policies",
                           episodes=64, progress=False, compile_mode="fast")  # fmt: skip
    data, info = read_dataset(path, get_map("3m"))
    won, base_won = float(np.mean(data.won)), float(np.mean(base.won))
    assert won >= base_won + 0.2, (won, base_won)
    assert "rollout search (8 candidate joint actions" in info.behaviour_policy
    assert "centralised and privileged" in path.with_suffix(".md").read_text()
    # searched episodes are played in small chunks (faster), and the card records how many
    assert info.extras["chunk"] == SEARCH_CHUNK < DEFAULT_CHUNK
    # and where the episodes were played (they reproduce bit for bit on the same CPU only)
    from hissd.io import cpu_model

    assert info.extras["collected_on"].startswith(cpu_model() + ", ")
    assert "jaxlib " in info.extras["collected_on"]
    assert cpu_model() in path.with_suffix(".md").read_text()


def test_chunks_played_in_parallel_are_the_episodes_played_one_after_another(monkeypatch):
    """collect_episodes runs a chunk per core; the chunks' keys are drawn in order, so one
    core and two give the same episodes, in the same order."""
    from hissd.behavior.collect import collect_episodes
    from hissd.behavior.policies import DEFAULT_POLICY_DIR

    def collect(cores):
        monkeypatch.setattr("os.sched_getaffinity", lambda _: set(range(cores)))
        medium = DEFAULT_POLICY_DIR / "shared" / "3m" / "medium.msgpack"
        return collect_episodes(medium, get_map("3m"), 10,
                                seed=3, chunk=4, progress=False, compile_mode="fast")  # fmt: skip

    one, two = collect(1), collect(2)
    assert one.actions.shape[0] == 10  # chunks of 4, 4 and the first 2 of the last
    for field in ("obs", "actions", "reward", "filled", "won"):
        np.testing.assert_array_equal(getattr(one, field), getattr(two, field), err_msg=field)
