"""The command line: task listing, evaluation output files, one-line errors."""

import json

from hissd.cli import main


def test_tasks_lists_every_map_with_sizes(capsys):
    assert main(["tasks"]) == 0
    out = capsys.readouterr().out
    for name in ("3m", "13m_vs_15m", "4s6z", "marine-easy", "stalker-zealot"):
        assert name in out
    assert "obs size" in out and "actions" in out


def test_unknown_names_exit_2_with_one_line(capsys):
    assert main(["evaluate", "--maps", "3m,7x"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "unknown map '7x'" in err
    assert main(["evaluate", "--task-set", "marine-medium"]) == 2
    err = capsys.readouterr().err.strip()
    assert "unknown task set 'marine-medium'" in err


def test_evaluate_writes_json_and_markdown(tmp_path, capsys):
    code = main(["evaluate", "--policy", "random", "--maps", "3m", "--episodes", "4",
                 "--out", str(tmp_path)])  # fmt: skip
    assert code == 0
    record = json.loads((tmp_path / "evaluation.json").read_text())
    assert record["tasks"]["3m"]["episodes"] == 4
    assert record["tasks"]["3m"]["win_rate"] == 0.0
    assert "git_revision" in record["provenance"] and "jax" in record["provenance"]["versions"]
    assert "| 3m |" in (tmp_path / "evaluation.md").read_text()


def test_sweep_seeds_are_a_count_or_a_list_and_zero_is_refused(capsys, tmp_path):
    from hissd.cli.common import seeds as _seeds

    assert _seeds("3") == [0, 1, 2] and _seeds("0,3,7") == [0, 3, 7] and _seeds("4,") == [4]
    for text in ("0", "2,-1", "x"):
        assert main(["sweep", "--seeds", text, "--results", str(tmp_path)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and f"--seeds {text!r}" in err


def test_mamujoco_reference_policy_evaluation_and_collection(tmp_path, capsys):
    args = ["--task-set", "halfcheetah", "--episodes", "2", "--episode-limit", "3"]
    assert main(["evaluate", *args, "--policy", "zero", "--out", str(tmp_path / "ev")]) == 0
    record = json.loads((tmp_path / "ev" / "evaluation.json").read_text())
    assert record["tasks"]["halfcheetah-back-shin"]["metric"] == "return"
    assert "unseen_return" in record
    assert main(["data", "collect", *args, "--quality", "random", "--maps",
                 "halfcheetah-front-shin", "--out", str(tmp_path / "data")]) == 0  # fmt: skip
    assert (tmp_path / "data" / "halfcheetah-front-shin" / "random.h5").exists()
    # --maps of MaMuJoCo tasks alone finds their task set; SMAX maps with them are refused
    assert main(["data", "collect", *args[2:], "--quality", "random", "--maps",
                 "halfcheetah-back-shin", "--out", str(tmp_path / "data")]) == 0  # fmt: skip
    assert (tmp_path / "data" / "halfcheetah-back-shin" / "random.h5").exists()
    capsys.readouterr()
    assert main(["data", "collect", "--quality", "random", "--maps",
                 "3m,halfcheetah-back-shin", "--out", str(tmp_path / "data")]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "3m (SMAX) and halfcheetah-back-shin (MaMuJoCo" in err
    assert "different benchmarks" in err
    assert main(["data", "collect", "--task-set", "halfcheetah", "--quality", "expert",
                 "--policies", str(tmp_path / "none")]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no expert behaviour policy for halfcheetah-complete" in err
    assert main(["data", "collect", "--task-set", "halfcheetah", "--quality", "medium-replay"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no medium-replay for MaMuJoCo" in err


def test_behavior_train_of_an_unknown_task_is_a_one_line_error(capsys, tmp_path):
    assert main(["behavior", "train", "--map", "7x_vs_2q", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "7x_vs_2q" in err
    assert not any(tmp_path.iterdir())  # nothing written


def _one_finished_run(results):
    """A results directory holding one finished BC-t run's summary (all a report reads)."""
    run = results / "bc-t" / "seed0"
    run.mkdir(parents=True)
    (run / "summary.json").write_text(json.dumps({
        "method": "bc-t", "updates": 10, "final": {"3m": {"win_rate": 0.5}},
        "train_config": {"task_set": "marine-hard", "quality": "expert", "seed": 0}}))


def test_report_against_a_directory_without_runs_is_one_line(tmp_path, capsys):
    _one_finished_run(tmp_path / "long")
    (tmp_path / "small").mkdir()
    code = main(["report", str(tmp_path / "long"), "--against", str(tmp_path / "small")])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "small: no finished runs (no summary.json) under it" in err


def test_report_with_a_directory_without_dataset_cards_is_one_line(tmp_path, capsys):
    _one_finished_run(tmp_path / "runs")
    (tmp_path / "cards").mkdir()
    (tmp_path / "cards" / "notes.md").write_text("# Notes\n")
    code = main(["report", str(tmp_path / "runs"), "--data-cards", str(tmp_path / "cards")])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "cards: holds no dataset card" in err
    assert not (tmp_path / "runs" / "report.md").exists()  # refused before anything is written
