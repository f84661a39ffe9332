"""Choosing the expert and medium behaviour checkpoints from a learning curve."""

import json

import pytest

from hissd.behavior.policies import select_checkpoints
from hissd.errors import HissdError


def write_run(directory, rates, map_name="3m"):
    directory.mkdir(parents=True)
    lines = [json.dumps({"update": 2 * i + 2, "sampled_win_rate": r}) for i, r in enumerate(rates)]
    (directory / "evaluations.jsonl").write_text("\n".join(lines) + "\n")
    (directory / "config.json").write_text(json.dumps({"config": {"map": map_name}}))
    for i in range(len(rates)):
        (directory / f"ckpt_{2 * i + 2:05d}.msgpack").touch()
    return directory


def test_expert_is_the_best_and_medium_the_closest_to_half_of_it(tmp_path):
    run = write_run(tmp_path / "run", [0.0, 0.2, 0.46, 0.7, 0.9, 0.85, 0.95])
    chosen = select_checkpoints(run)
    assert chosen.expert.name == "ckpt_00014.msgpack" and chosen.expert_win_rate == 0.95
    assert chosen.medium.name == "ckpt_00006.msgpack" and chosen.medium_win_rate == 0.46
    assert chosen.medium_update == 6 and chosen.replay == run / "replay"


def test_no_checkpoint_in_the_band_is_refused_and_a_scratch_run_can_supply_it(tmp_path):
    curriculum = write_run(tmp_path / "2s4z", [0.97, 0.99, 0.98], "2s4z")
    with pytest.raises(HissdError, match=r"within 0\.4-0\.6 of the expert's 0\.990"):
        select_checkpoints(curriculum)
    scratch = write_run(tmp_path / "2s4z_scratch", [0.0, 0.1, 0.52, 0.7], "2s4z")
    chosen = select_checkpoints(curriculum, medium_run=scratch)
    assert chosen.expert == curriculum / "ckpt_00004.msgpack"
    assert chosen.medium == scratch / "ckpt_00006.msgpack"
    assert chosen.replay == scratch / "replay"


def test_expert_only_selection_has_no_medium(tmp_path):
    curriculum = write_run(tmp_path / "3s5z", [0.98, 0.95], "3s5z")
    chosen = select_checkpoints(curriculum, expert_only=True)
    assert chosen.expert == curriculum / "ckpt_00002.msgpack"
    assert chosen.medium is None and chosen.replay is None
    with pytest.raises(HissdError, match="no medium behaviour policy for 3s5z"):
        chosen.require_medium()


def test_expert_is_chosen_by_reevaluation_not_by_the_noisy_curve(tmp_path):
    """The curve says the 3m medium policy (~0.36 on 3m) is the best checkpoint; 1024
    fresh episodes say the stronger one is, and the selection follows them. The stronger
    one is 10m's expert, which plays 3m at ~0.77: a run's checkpoints share one network,
    and 10m's expert is the committed MAPPO-size actor of the 3m medium's architecture
    (3m's own expert is a MAT)."""
    import shutil

    from hissd.behavior.policies import DEFAULT_POLICY_DIR, reevaluate_expert

    sources = {"medium": DEFAULT_POLICY_DIR / "shared" / "3m" / "medium",
               "expert": DEFAULT_POLICY_DIR / "shared" / "10m" / "expert"}
    run = write_run(tmp_path / "run", [0.95, 0.80, 0.10])  # updates 2, 4, 6
    for update, quality in ((2, "medium"), (4, "expert"), (6, "medium")):
        for suffix in (".msgpack", ".json"):
            shutil.copy(sources[quality].with_suffix(suffix), run / f"ckpt_{update:05d}{suffix}")
    record = reevaluate_expert(run, candidates=2, episodes=1024, progress=False)
    rates = {r["update"]: r["reevaluated_win_rate"] for r in record["candidates"]}
    assert set(rates) == {2, 4}  # the two best of the curve, re-evaluated
    assert rates[4] > rates[2] + 0.2
    assert record["chosen"]["update"] == 4
    chosen = select_checkpoints(run, expert_only=True)
    assert chosen.expert == run / "ckpt_00004.msgpack"
    assert chosen.expert_win_rate == rates[4]


def test_medium_is_chosen_against_the_expert_datas_win_rate_when_search_lifts_it(tmp_path):
    """An expert policy of 0.5 collected with rollout search wins 0.7: the medium is half
    of the data's 0.7 (0.35), not of the policy's 0.5, and the band follows the data."""
    run = write_run(tmp_path / "run", [0.1, 0.25, 0.36, 0.5])
    assert select_checkpoints(run).medium_win_rate == 0.25
    chosen = select_checkpoints(run, data_win_rate=0.7)
    assert chosen.medium.name == "ckpt_00006.msgpack" and chosen.medium_win_rate == 0.36
    assert chosen.expert.name == "ckpt_00008.msgpack" and chosen.expert_win_rate == 0.5
    steep = write_run(tmp_path / "steep", [0.1, 0.15, 0.5])
    with pytest.raises(HissdError, match=r"within 0\.4-0\.6 of the expert's 0\.800"):
        select_checkpoints(steep, data_win_rate=0.8)


def test_an_exported_policy_reports_its_reevaluated_win_rate_not_the_curves(tmp_path):
    """The exported 5m_vs_6m expert was 0.902 on its curve's 256 episodes and 0.861 on
    1024 fresh ones: what the dataset cards and the collection state is the latter."""
    exported = tmp_path / "5m_vs_6m"
    exported.mkdir()
    chosen = {"update": 608, "curve_win_rate": 0.902, "reevaluated_win_rate": 0.861}
    meta = {"map": "5m_vs_6m", "expert": {"update": 608, "sampled_win_rate": 0.902},
            "medium": {"update": 544, "sampled_win_rate": 0.422},
            "selection": {"candidates": [chosen], "chosen": chosen}}
    (exported / "behavior.json").write_text(json.dumps(meta))
    picked = select_checkpoints(exported)
    assert picked.expert_win_rate == 0.861 and picked.medium_win_rate == 0.422
    del meta["selection"]  # exported before re-evaluation existed: the curve's is all there is
    (exported / "behavior.json").write_text(json.dumps(meta))
    assert select_checkpoints(exported).expert_win_rate == 0.902


def test_the_medium_is_chosen_among_the_checkpoints_that_were_kept(tmp_path):
    """A long run keeps only some checkpoints: the closest to half that still exists."""
    run = write_run(tmp_path / "run", [0.1, 0.45, 0.4, 0.9])
    (run / "ckpt_00004.msgpack").unlink()  # the 0.45 one
    assert select_checkpoints(run).medium.name == "ckpt_00006.msgpack"
    scratch = write_run(tmp_path / "scratch", [0.2, 0.45])
    for update in (2, 4):
        (scratch / f"ckpt_{update:05d}.msgpack").unlink()
    with pytest.raises(HissdError, match="scratch: no checkpoint file"):
        select_checkpoints(run, medium_run=scratch)


def test_the_card_says_when_a_policy_was_fine_tuned_from_another_maps(tmp_path):
    from hissd.behavior.policies import describe_behaviour_policy

    checkpoint = tmp_path / "expert.msgpack"
    meta = {"format": "hissd-ppo-v1", "agent": "mat", "centralised": True,
            "config": {"init_from": "runs/behavior/ppo_5m_vs_6m/ckpt_00608.msgpack"}}
    checkpoint.with_suffix(".json").write_text(json.dumps(meta))
    text = describe_behaviour_policy(checkpoint)
    assert "MAT (hissd.behavior.ppo, fine-tuned from ppo_5m_vs_6m/ckpt_00608.msgpack)" in text
    assert "centralised" in text
    meta["config"]["init_from"] = None
    checkpoint.with_suffix(".json").write_text(json.dumps(meta))
    assert "fine-tuned" not in describe_behaviour_policy(checkpoint)


def _fake_run(directory, source, update, reevaluated):
    """A behaviour run holding one checkpoint (a copy of ``source``) already re-evaluated."""
    import shutil

    directory.mkdir(parents=True)
    for suffix in (".msgpack", ".json"):
        shutil.copy(source.with_suffix(suffix), directory / f"ckpt_{update:05d}{suffix}")
    entry = {"update": update, "env_steps": 1000, "wall_s": 5.0, "sampled_win_rate": 0.9}
    (directory / "evaluations.jsonl").write_text(json.dumps(entry) + "\n")
    (directory / "config.json").write_text(json.dumps(
        {"config": {"map": "3m", "agent": "mat", "init_from": "runs/x/ckpt_00608.msgpack"}}))
    chosen = {"update": update, "curve_win_rate": 0.9, "reevaluated_win_rate": reevaluated}
    (directory / "selection.json").write_text(json.dumps(
        {"rule": "test", "episodes": 1024, "candidates": [chosen], "chosen": chosen}))
    return directory


def test_keep_medium_replaces_the_expert_and_keeps_the_exported_medium(tmp_path):
    import shutil

    from hissd.behavior.export import export_behavior
    from hissd.behavior.policies import DEFAULT_POLICY_DIR

    out = tmp_path / "policies" / "3m"
    shutil.copytree(DEFAULT_POLICY_DIR / "shared" / "3m", out)
    before = json.loads((out / "behavior.json").read_text())
    medium_bytes = (out / "medium.msgpack").read_bytes()
    replay = sorted(p.name for p in (out / "replay").iterdir())
    expert = DEFAULT_POLICY_DIR / "shared" / "3m" / "medium"  # any checkpoint of the map will do
    update = json.loads(expert.with_suffix(".json").read_text())["update"]
    run = _fake_run(tmp_path / "run", expert, update, reevaluated=0.96)
    export_behavior(run, out, keep_medium=True)
    after = json.loads((out / "behavior.json").read_text())
    assert (out / "medium.msgpack").read_bytes() == medium_bytes
    assert (out / "expert.msgpack").read_bytes() == expert.with_suffix(".msgpack").read_bytes()
    assert sorted(p.name for p in (out / "replay").iterdir()) == replay
    assert after["medium"] == before["medium"] and after["replay"] == before["replay"]
    assert after["medium_run"] == before.get("medium_run", before["run"])
    assert "search" not in after  # the new expert was exported without search
    assert after["run"]["init_from"] == "x/ckpt_00608.msgpack"
    picked = select_checkpoints(out)
    assert picked.expert_win_rate == 0.96 and picked.medium_win_rate == before["medium"][
        "sampled_win_rate"]
    # a kept medium that is not about half of the new expert is refused, and nothing changes
    weak = _fake_run(tmp_path / "weak", expert, update, reevaluated=0.5)
    with pytest.raises(HissdError, match=r"kept medium's win rate 0\.40\d is not within"):
        export_behavior(weak, out, keep_medium=True)
    assert json.loads((out / "behavior.json").read_text()) == after


def test_a_corrupt_behaviour_record_is_refused_by_name(tmp_path):
    """Behaviour policies are shared files: a truncated record beside one is a one-line error
    naming the file, wherever it is read (the card, the search settings, the selection)."""
    from hissd.behavior.policies import describe_behaviour_policy, expert_search

    checkpoint = tmp_path / "expert.msgpack"
    checkpoint.with_suffix(".json").write_text('{"format": "hissd-ppo-v1", "ag')
    with pytest.raises(HissdError, match=r"expert\.json: cannot read the behaviour checkpoint"):
        describe_behaviour_policy(checkpoint)
    (tmp_path / "behavior.json").write_text("{")
    with pytest.raises(HissdError, match=r"behavior\.json: cannot read the exported behaviour"):
        expert_search(tmp_path)
    run = write_run(tmp_path / "run", [0.2, 0.5, 0.9])
    (run / "selection.json").write_text('{"chosen": ')
    with pytest.raises(HissdError, match=r"selection\.json: cannot read the expert selection"):
        select_checkpoints(run)
