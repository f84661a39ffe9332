"""Behaviour families: what each committed policy's history is, what the independent family
refuses, and where the records name the family."""

import itertools
import json
import shutil

import pytest

from hissd.behavior.families import (
    DEFAULT_FAMILY,
    FAMILIES,
    describe_initialisation,
    family_of,
    family_policy_dir,
    initialisation_of,
    is_from_scratch,
    require_family_policies,
    run_step,
)
from hissd.behavior.policies import EXPERT_TARGETS
from hissd.errors import HissdError

SOURCE_MAPS = sorted(EXPERT_TARGETS)


def committed(family):
    return {path.parent.name: json.loads(path.read_text())
            for path in sorted(family_policy_dir(family).glob("*/behavior.json"))}


def test_every_independent_policy_was_learnt_on_its_map_from_random_weights():
    maps = committed("independent")
    assert {"10m", "2s3z", "5m_vs_6m"} <= set(maps)  # from scratch in the earlier records
    for name, meta in maps.items():
        assert meta["family"] == "independent"
        for quality in ("expert", "medium"):
            history = initialisation_of(meta, quality)
            assert is_from_scratch(history, name), (name, quality, history)
            # and the checkpoint's own record agrees: it started from no other policy
            ckpt = json.loads((family_policy_dir("independent") / name / f"{quality}.json")
                              .read_text())  # fmt: skip
            assert ckpt.get("config", {}).get("init_from") is None, (name, quality)


def test_the_shared_family_records_which_policies_were_fine_tuned_from_which():
    maps = committed("shared")
    assert set(maps) == set(SOURCE_MAPS)
    chain = {name: [step["map"] for step in initialisation_of(meta, "expert")]
             for name, meta in maps.items()}  # fmt: skip
    assert chain["3m"] == ["5m_vs_6m", "3m"] and chain["5m"] == ["5m_vs_6m", "5m"]
    assert chain["9m_vs_10m"] == ["5m_vs_6m", "9m_vs_10m"]
    assert chain["3s5z"] == ["2s3z", "2s4z", "3s5z"] and chain["2s4z"] == ["2s3z", "2s4z"]
    assert chain["5m_vs_6m"] == ["5m_vs_6m"] and chain["10m"] == ["10m"]
    # every step after the first started from the previous run's checkpoint
    for meta in maps.values():
        history = initialisation_of(meta, "expert")
        for before, step in itertools.pairwise(history):
            assert step["init_from"].split("/")[0] == before["run"]


def test_the_default_family_is_independent_once_it_holds_every_source_map():
    complete = all((family_policy_dir("independent") / m / "expert.msgpack").exists()
                   for m in SOURCE_MAPS)  # fmt: skip
    assert ("independent" if complete else "shared") == DEFAULT_FAMILY
    assert DEFAULT_FAMILY in FAMILIES


def test_a_family_without_a_map_is_a_one_line_error_naming_what_makes_it(tmp_path):
    (tmp_path / "independent" / "3m").mkdir(parents=True)
    with pytest.raises(HissdError, match=r"independent/3m/expert\.msgpack: the 'independent' "
                       r"behaviour family has no policy for 3m yet; make it with") as error:
        require_family_policies("independent", ["3m"], root=tmp_path)
    assert "\n" not in str(error.value)
    with pytest.raises(HissdError, match=r"unknown behaviour family 'mixed': expected one of "
                       r"independent, shared"):
        family_policy_dir("mixed")


def test_initialisation_in_words():
    scratch = run_step("5m_vs_6m", "ppo_5m_vs_6m_mava", "PPO, MAT", 9_961_472, None)
    tuned = run_step("3m", "ppo_3m_mat", "PPO, MAT", 1_048_576,
                     "ppo_5m_vs_6m_mava/ckpt_00608.msgpack")  # fmt: skip
    assert describe_initialisation([scratch]) == (
        "from scratch (ppo_5m_vs_6m_mava: PPO, MAT, 9.96 M steps)")
    assert describe_initialisation([scratch, tuned]) == (
        "from scratch on 5m_vs_6m (ppo_5m_vs_6m_mava: PPO, MAT, 9.96 M steps), then on 3m "
        "from ppo_5m_vs_6m_mava/ckpt_00608.msgpack (ppo_3m_mat: PPO, MAT, 1.05 M steps)")
    assert describe_initialisation([tuned]).startswith(
        "on 3m from ppo_5m_vs_6m_mava/ckpt_00608.msgpack")
    assert describe_initialisation([]) == "not recorded"
    assert is_from_scratch([scratch], "5m_vs_6m") and not is_from_scratch([scratch], "3m")
    assert not is_from_scratch([scratch, tuned], "3m")


def _run(directory, source, map_name, init_from):
    """A behaviour run holding one checkpoint (a copy of ``source``), already re-evaluated."""
    directory.mkdir(parents=True)
    update = json.loads(source.with_suffix(".json").read_text())["update"]
    for suffix in (".msgpack", ".json"):
        shutil.copy(source.with_suffix(suffix), directory / f"ckpt_{update:05d}{suffix}")
    entry = {"update": update, "env_steps": 1000, "wall_s": 5.0, "sampled_win_rate": 0.9}
    (directory / "evaluations.jsonl").write_text(json.dumps(entry) + "\n")
    (directory / "config.json").write_text(json.dumps(
        {"config": {"map": map_name, "agent": "mappo", "init_from": init_from}}))
    chosen = {"update": update, "curve_win_rate": 0.9, "reevaluated_win_rate": 0.95}
    (directory / "selection.json").write_text(json.dumps(
        {"rule": "test", "episodes": 1024, "candidates": [chosen], "chosen": chosen}))
    return directory


def test_export_refuses_a_fine_tuned_run_into_the_independent_family(tmp_path):
    from hissd.behavior.export import export_behavior

    source = family_policy_dir("shared") / "10m" / "expert"  # a MAPPO-size actor
    tuned = _run(tmp_path / "ppo_3m_tuned", source, "3m",
                 "runs/behavior/ppo_10m/ckpt_00306.msgpack")
    out = tmp_path / "policies" / "independent" / "3m"
    with pytest.raises(HissdError, match=r"the independent family takes only policies learnt "
                       r"on 3m from random weights; the expert checkpoint's history is "
                       r"from scratch on 10m \(ppo_10m"):
        export_behavior(tuned, out, expert_only=True)
    assert not out.exists()  # refused before anything was written
    # into the shared family it goes, with the parent run's history (ppo_10m is the
    # committed 10m expert's run) in front of its own
    shared = tmp_path / "policies" / "shared" / "3m"
    export_behavior(tuned, shared, expert_only=True)
    meta = json.loads((shared / "behavior.json").read_text())
    assert meta["family"] == "shared"
    assert [s["run"] for s in initialisation_of(meta, "expert")] == ["ppo_10m", "ppo_3m_tuned"]
    # a run from random weights is taken, and its record says so
    scratch = _run(tmp_path / "ppo_3m_scratch", source, "3m", None)
    export_behavior(scratch, out, expert_only=True)
    meta = json.loads((out / "behavior.json").read_text())
    assert family_of(out) == meta["family"] == "independent"
    assert is_from_scratch(initialisation_of(meta, "expert"), "3m")


def test_cards_and_run_records_name_the_family_and_the_history(tmp_path):
    """A tiny collection from the independent family's 2s3z policy and its card, then the
    run record of a trainer reading it."""
    from hissd.behavior.collect import collect_quality
    from hissd.data import read_dataset
    from hissd.data.cards import card_path
    from hissd.envs import get_map
    from hissd.training import TrainConfig, data_provenance

    path = collect_quality("2s3z", "expert", tmp_path, family_policy_dir("independent"),
                           episodes=8, progress=False, compile_mode="fast")  # fmt: skip
    _, info = read_dataset(path, get_map("2s3z"))
    assert info.behaviour_family == "independent"
    assert info.behaviour_initialisation.startswith("from scratch (2s3z: MAPPO")
    card = card_path(path).read_text()
    assert "| Behaviour family | independent |" in card
    assert "| Won labels vs final states | 8 of 8 (all agree) |" in card
    config = TrainConfig(task_set="stalker-zealot", quality="expert", data_dir=str(tmp_path))
    record = data_provenance(config, ["2s3z"])
    assert record["2s3z"]["family"] == "independent"
    assert record["2s3z"]["initialisation"] == info.behaviour_initialisation


def test_the_committed_behaviour_summary_is_current():
    """``behavior_policies/README.md`` is what ``hissd behavior summary`` writes from the
    committed records (rerun it after an export)."""
    from hissd.behavior.policies import DEFAULT_POLICY_DIR
    from hissd.behavior.summary import summarise_policies

    assert (DEFAULT_POLICY_DIR / "README.md").read_text() == summarise_policies(plot=False)


def test_behavior_export_on_the_command_line_goes_through_the_runs_benchmark(tmp_path, capsys):
    from hissd.cli import main

    source = family_policy_dir("shared") / "10m" / "expert"
    tuned = _run(tmp_path / "ppo_3m_tuned", source, "3m",
                 "runs/behavior/ppo_10m/ckpt_00306.msgpack")
    out = tmp_path / "policies" / "independent" / "3m"
    assert main(["behavior", "export", "--run", str(tuned), "--out", str(out),
                 "--expert-only"]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "takes only policies learnt on 3m from random" in err
    scratch = _run(tmp_path / "ppo_3m_scratch", source, "3m", None)
    assert main(["behavior", "export", "--run", str(scratch), "--out", str(out),
                 "--expert-only"]) == 0  # fmt: skip
    assert "3m: expert expert.msgpack (win 0.950), no medium" in capsys.readouterr().out
    assert (out / "expert.msgpack").exists()
    assert main(["behavior", "export", "--run", str(tmp_path / "absent")]) == 2
    assert "config.json" in capsys.readouterr().err  # one line naming the missing record
