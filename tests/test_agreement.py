"""The greedy-action agreement of behaviour policies with expert data
(:mod:`hissd.behavior.agreement`): a policy agrees fully with its own greedy play, the
counts are exact where the recorded actions are set by hand, dead agents and padded steps
never count, other maps' policies of both learners act on the data, and the matrix's files
are strict JSON and a Markdown table."""

import dataclasses
import functools
import json

import jax
import numpy as np
import pytest

from hissd.behavior.agreement import (
    agreement_matrix,
    checkpoint_agreement,
    greedy_step_actions,
    policy_agreement_counts,
    write_agreement,
)
from hissd.behavior.collect import episodes_to_data
from hissd.behavior.families import family_policy_dir
from hissd.behavior.policies import checkpoint_name, load_actor
from hissd.data import DatasetInfo, DatasetNotFoundError, write_dataset
from hissd.envs import SmaxTask, get_map
from hissd.envs.maps import OWN_FEATURES, STOP_ACTION
from hissd.errors import HissdError
from hissd.rollout import make_episode_rollout

# the committed policies of the "shared" family, which has every source map
POLICIES = family_policy_dir("shared")
EXPERTS = {m: POLICIES / m / "expert.msgpack" for m in ("3m", "5m", "10m", "2s3z")}


@functools.cache
def greedy_3m(episodes: int = 8):
    """The committed 3m expert (MAT) and its own greedy play on 3m."""
    policy, params = load_actor(EXPERTS["3m"])
    task = SmaxTask("3m")
    rollout = jax.jit(make_episode_rollout(policy, task, episodes, greedy=True))
    data = episodes_to_data(jax.device_get(rollout(params, jax.random.PRNGKey(0))))
    return policy, params, data


def living_mask(data, spec) -> np.ndarray:
    """``[N, T, K]`` living agent-steps computed directly: a filled step and the agent's own
    health (the first own feature, at the end of its observation) above zero."""
    health = data.obs[..., spec.obs_size - OWN_FEATURES]
    return (data.filled[..., 0] > 0)[..., None] & (health > 0)


def test_a_policy_agrees_with_its_own_greedy_play_on_every_living_agent_step():
    policy, params, data = greedy_3m()
    spec = get_map("3m")
    counts = policy_agreement_counts(policy, params, data, spec, chunk=128, compile_mode="fast")
    assert counts.living == int(living_mask(data, spec).sum()) > 0
    assert counts.agreeing == counts.living and counts.share == 1.0


def test_hand_set_actions_give_the_hand_count_and_dead_agents_and_padding_never_count():
    """Recorded actions changed where the change cannot alter what the policy sees at a
    counted step: living agents at each episode's last step (the next step is not
    recorded), dead agents at every step (MAT's dead agents neither attend nor are
    attended to, and always stop), and every padded step."""
    policy, params, data = greedy_3m()
    spec = get_map("3m")
    living = living_mask(data, spec)
    n, t, k = living.shape
    actions = data.actions[..., 0].copy()
    avail = data.avail_actions > 0
    steps = np.arange(t)[None, :]
    last = steps == (data.episode_length - 1)[:, None]  # [N, T]
    changed = 0
    for e, s in zip(*np.nonzero(last), strict=True):
        for i in range(k):
            if not living[e, s, i]:
                continue
            others = [a for a in np.nonzero(avail[e, s, i])[0] if a != actions[e, s, i]]
            if others:  # another available action: this agent-step now disagrees
                actions[e, s, i] = others[-1]
                changed += 1
    dead = (data.filled[..., 0] > 0)[..., None] & ~living
    assert dead.any(), "no ally died in the greedy 3m episodes: nothing to check"
    assert (actions[dead] == STOP_ACTION).all()  # the collector records stop for them
    actions[dead] = 0  # a move: it would disagree with the dead agent's greedy stop
    padded = steps >= data.episode_length[:, None]
    actions[padded] = 1
    # the final observation (t = len) shows living agents: counting it would change the count
    assert (data.obs[np.arange(n), data.episode_length][..., spec.obs_size - OWN_FEATURES]
            > 0).any()  # fmt: skip
    marked = dataclasses.replace(data, actions=actions[..., None])
    assert changed >= n  # at least one change per episode

    counts = policy_agreement_counts(policy, params, marked, spec, chunk=96, compile_mode="fast")
    assert counts.living == int(living.sum())
    assert counts.agreeing == counts.living - changed
    assert counts.share == pytest.approx(1 - changed / living.sum())


@pytest.mark.parametrize("home", ["5m", "10m", "2s3z"])  # MAT; MAPPO hissd-ppo-v2; mappo-v1
def test_other_maps_policies_act_on_the_data_with_the_datas_living_agent_steps(home):
    _, _, data = greedy_3m()
    spec = get_map("3m")
    counts = checkpoint_agreement(EXPERTS[home], data, spec, chunk=128, compile_mode="fast")
    assert counts.living == int(living_mask(data, spec).sum())
    assert 0 <= counts.agreeing <= counts.living and 0.0 <= counts.share <= 1.0
    if home == "10m":  # chunked and padded: the same greedy actions as distill's one batch
        from hissd.behavior.distill import greedy_actions

        policy, params = load_actor(EXPERTS[home])
        greedy, alive, recorded = greedy_step_actions(policy, params, data, spec, chunk=100,
                                                      compile_mode="fast")  # fmt: skip
        real = data.filled[..., 0] > 0
        acts = data.actions[..., 0].astype(np.int32)
        last = np.concatenate([np.full_like(acts[:, :1], -1), acts[:, :-1]], axis=1)
        steps = dict(obs=data.obs[real], last=last[real], avail=data.avail_actions[real])
        reference, reference_alive = greedy_actions(policy, params, SmaxTask(spec), steps)
        np.testing.assert_array_equal(alive, reference_alive)
        np.testing.assert_array_equal(greedy[alive], reference[alive])
        np.testing.assert_array_equal(recorded, acts[real])


def _reject_constant(name):
    raise ValueError(f"not strict JSON: {name}")


def test_matrix_files_are_strict_json_and_a_markdown_table(tmp_path, random_dataset):
    _, _, data = greedy_3m()
    write_dataset(tmp_path / "data" / "3m" / "expert.h5", data,
                  DatasetInfo(task="3m", quality="expert", seed=0))  # fmt: skip
    _, data5 = random_dataset("5m")
    write_dataset(tmp_path / "data" / "5m" / "expert.h5", data5,
                  DatasetInfo(task="5m", quality="expert", seed=0))  # fmt: skip
    result = agreement_matrix(["3m", "5m"], POLICIES, tmp_path / "data", episodes=4,
                              chunk=256, compile_mode="fast")  # fmt: skip
    assert result["episodes"] == {"3m": 4, "5m": 4} and result["episodes_limit"] == 4
    assert result["living_agent_steps"]["3m"] == int(living_mask(data.select(slice(0, 4)),
                                                                 get_map("3m")).sum())
    assert result["matrix"]["3m"]["3m"] == 1.0  # greedy data of the 3m expert itself
    assert result["policies"]["5m"]["checkpoint"] == checkpoint_name(EXPERTS["5m"])
    assert result["policies"]["5m"]["checkpoint"].startswith("behavior_policies/")
    paths = write_agreement(result, tmp_path / "out", title="tiny agreement")

    text = paths["json"].read_text()
    loaded = json.loads(text, parse_constant=_reject_constant)
    assert loaded["matrix"] == result["matrix"] and loaded["title"] == "tiny agreement"
    assert len(loaded["datasets"]["5m"]["sha256"]) == 64
    for a in ("3m", "5m"):
        for b in ("3m", "5m"):
            share = loaded["matrix"][a][b]
            assert share == loaded["agreeing_agent_steps"][a][b] / loaded["living_agent_steps"][b]
    markdown = paths["markdown"].read_text()
    assert "| policy A \\ data B | 3m | 5m |" in markdown
    assert "| 3m | 1.000 | " in markdown
    assert f"| 5m | {result['matrix']['5m']['3m']:.3f} | " in markdown
    assert paths["plot"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list((tmp_path / "out").glob(".*"))  # no temporary file left behind


def test_a_missing_dataset_or_checkpoint_is_one_line_naming_the_file(tmp_path):
    (tmp_path / "data").mkdir()
    with pytest.raises(DatasetNotFoundError) as error:
        agreement_matrix(["3m"], POLICIES, tmp_path / "data")
    message = str(error.value)
    assert "\n" not in message
    assert str(tmp_path / "data" / "3m" / "expert.h5") in message
    assert "hissd data collect --maps 3m --quality expert" in message
    with pytest.raises(HissdError, match=r"none/3m/expert.msgpack: no expert behaviour "
                                         r"checkpoint.*hissd behavior train --map 3m"):
        agreement_matrix(["3m"], tmp_path / "none", tmp_path / "data")


def test_the_command_reports_a_missing_dataset_in_one_line(tmp_path, capsys):
    from hissd.cli import main

    code = main(["behavior", "agreement", "--maps", "3m", "--policies", str(POLICIES),
                 "--data", str(tmp_path / "data"), "--out", str(tmp_path / "out")])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"{tmp_path / 'data' / '3m' / 'expert.h5'}: no expert" in err
    assert not (tmp_path / "out").exists()
