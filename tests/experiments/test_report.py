"""The report of a small synthetic results directory: hand-computed means, standard
deviations (ddof 0), averages and bold entries."""

import json

import pytest

from hissd.envs import get_task_set
from hissd.errors import HissdError
from hissd.experiments import aggregate, build_report, load_runs, per_task_table

TASK_SET = get_task_set("marine-hard")


def write_run(root, method, seed, rates, evaluations=()):
    run = root / method / f"seed{seed}"
    run.mkdir(parents=True)
    final = {t: {"task": t, "win_rate": rates.get(t, 0.0)} for t in TASK_SET.tasks}
    (run / "summary.json").write_text(json.dumps({
        "method": method, "updates": 10, "final": final,
        "train_config": {"task_set": "marine-hard", "quality": "expert", "seed": seed},
    }))  # fmt: skip
    lines = [json.dumps({"step": s, "tasks": {t: {"win_rate": r} for t, r in e.items()}})
             for s, e in evaluations]  # fmt: skip
    (run / "evaluations.jsonl").write_text("".join(line + "\n" for line in lines))


@pytest.fixture
def results(tmp_path):
    # hissd: 3m 0.8 / 0.6 -> 70 +- 10; bc-t: 3m 0.5 / 0.7 -> 60 +- 10
    write_run(tmp_path, "hissd", 0, {"3m": 0.8, "4m": 0.4})
    write_run(tmp_path, "hissd", 1, {"3m": 0.6, "4m": 0.2},
              evaluations=[(5, {t: 0.9 for t in TASK_SET.tasks}), (10, {"3m": 0.6})])
    write_run(tmp_path, "bc-t", 0, {"3m": 0.5, "4m": 0.4})
    write_run(tmp_path, "bc-t", 1, {"3m": 0.7, "4m": 0.4})
    return tmp_path


def test_means_stds_and_averages_are_hand_computed(results):
    runs = load_runs(results)
    assert len(runs) == 4
    agg = aggregate(runs, TASK_SET)
    assert agg["hissd"]["tasks"]["3m"] == pytest.approx((70.0, 10.0, 2))
    assert agg["bc-t"]["tasks"]["3m"] == pytest.approx((60.0, 10.0, 2))
    assert agg["hissd"]["tasks"]["4m"] == pytest.approx((30.0, 10.0, 2))
    # source average per seed: (80 + 0 + 0) / 3 and (60 + 0 + 0) / 3 -> 23.33 +- 3.33
    assert agg["hissd"]["source"] == pytest.approx((70 / 3, 10 / 3, 2))
    # unseen (9 tasks): hissd seed 0 has 4m 40 -> 40/9, seed 1 20/9
    assert agg["hissd"]["unseen"] == pytest.approx((30 / 9, 10 / 9, 2))


def test_best_of_each_row_is_bold_ties_too(results):
    agg = aggregate(load_runs(results), TASK_SET)
    table = per_task_table(agg, TASK_SET)
    rows = {line.split(" | ")[0].strip("| "): line for line in table.splitlines()[2:]}
    assert "| **60.0 ± 10.0** | 70.0" not in rows["3m"]
    assert rows["3m"].endswith("| 60.0 ± 10.0 | **70.0 ± 10.0** |")  # columns: bc-t, hissd
    assert rows["4m"].endswith("| **40.0 ± 0.0** | 30.0 ± 10.0 |")
    assert rows["5m"].endswith("| **0.0 ± 0.0** | **0.0 ± 0.0** |")


def test_best_during_training_is_labelled_and_uses_the_best_evaluation(results):
    markdown, data = build_report(load_runs(results))
    assert "best during training" in markdown and "final policy" in markdown
    best = data["marine-hard/expert"]["best"]["hissd"]["tasks"]["3m"]
    # seed 1's best evaluation (step 5, all tasks 0.9), seed 0 has none: its final
    assert best == pytest.approx((85.0, 5.0, 2))
    assert data["marine-hard/expert"]["paper"]["hissd"] == (84.5, 61.2)


def test_a_broken_summary_names_the_file(tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "summary.json").write_text("{not json")
    with pytest.raises(HissdError, match=r"summary\.json"):
        load_runs(tmp_path)
