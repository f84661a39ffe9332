"""The report of a small synthetic results directory: hand-computed means, standard
deviations (ddof 0), averages and bold entries."""

import json

import pytest

from hissd.envs import get_task_set
from hissd.errors import HissdError
from hissd.experiments import aggregate, build_report, load_runs, per_task_table

TASK_SET = get_task_set("marine-hard")


def write_run(root, method, seed, rates, evaluations=(), method_config=None, where=None,
              datasets=None, wall_s=None, train=None):
    run = root / (where or method) / f"seed{seed}"
    run.mkdir(parents=True)
    final = {t: {"task": t, "win_rate": rates.get(t, 0.0)} for t in TASK_SET.tasks}
    (run / "summary.json").write_text(json.dumps({
        "method": method, "updates": 10, "final": final,
        "train_config": {"task_set": "marine-hard", "quality": "expert", "seed": seed,
                         **(train or {})},
        **({"method_config": method_config} if method_config is not None else {}),
        **({"datasets": datasets} if datasets is not None else {}),
        **({"wall_s": wall_s} if wall_s is not None else {}),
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


def test_rliable_aggregates_match_hand_computed_values(results):
    from hissd.experiments.statistics import improvement_intervals, iqm_intervals, score_matrices

    matrices = score_matrices(load_runs(results), TASK_SET.source)
    assert matrices["hissd"].seeds == (0, 1)
    # hissd source scores [0.8, 0, 0, 0.6, 0, 0]: the IQM drops one value at each end
    # of the sorted six, mean(0, 0, 0, 0.6) = 0.15
    iqm = iqm_intervals(matrices, reps=200)
    point, low, high = iqm["hissd"]
    assert point == pytest.approx(0.15)
    assert low <= point <= high
    # P(hissd > bc-t): 3m 0.8|0.6 vs 0.5|0.7 wins 3 of 4 pairs; the two all-zero tasks
    # are ties (1/2): (0.75 + 0.5 + 0.5) / 3
    poi = improvement_intervals(matrices, "bc-t", reps=200)
    assert poi["hissd"][0] == pytest.approx((0.75 + 0.5 + 0.5) / 3)
    assert "bc-t" not in poi


def test_bootstrap_intervals_are_the_same_every_time_and_leave_numpy_alone(results):
    """rliable resamples with NumPy's global generator whatever random_state it is given:
    the intervals must still repeat exactly, whatever state the caller's generator is in,
    and the caller's generator must be where it was."""
    import numpy as np

    from hissd.experiments.statistics import improvement_intervals, iqm_intervals, score_matrices

    matrices = score_matrices(load_runs(results), TASK_SET.source)
    first = iqm_intervals(matrices, reps=200), improvement_intervals(matrices, "bc-t", reps=200)
    np.random.seed(12345)
    expected_next = np.random.random()
    np.random.seed(12345)
    again = iqm_intervals(matrices, reps=200), improvement_intervals(matrices, "bc-t", reps=200)
    assert again == first
    assert np.random.random() == expected_next


def test_write_report_writes_tables_curves_and_marl_eval_json(results, tmp_path):
    from hissd.experiments import write_report

    # one run with per-episode records, as the trainer writes them
    run = results / "hissd" / "seed0"
    summary = json.loads((run / "summary.json").read_text())
    summary["final"]["3m"].update(episode_won=[True, True, False, True, True],
                                  episode_return=[1.0, 1.0, 0.2, 1.0, 1.0])  # fmt: skip
    (run / "summary.json").write_text(json.dumps(summary))

    paths = write_report(load_runs(results), tmp_path / "report", reps=100)
    assert paths["curves marine-hard/expert"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert paths["task curves marine-hard/expert"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    markdown = paths["markdown"].read_text()
    assert "curves_tasks_marine-hard_expert.png" in markdown
    assert "IQM" in markdown and "P(> bc-t)" in markdown
    assert "curves_marine-hard_expert.png" in markdown
    marl = json.loads(paths["marl-eval"].read_text())
    hissd = marl["smax_marine-hard_expert"]["3m"]["hissd"]
    assert set(hissd) == {"run_0", "run_1"}
    assert hissd["run_0"]["absolute_metrics"]["win_rate"] == [1.0, 1.0, 0.0, 1.0, 1.0]
    assert hissd["run_0"]["step_0"]["step_count"] == 10
    # seed 1 evaluated at steps 5 and 10 and kept only means
    assert [hissd["run_1"][f"step_{i}"]["step_count"] for i in (0, 1)] == [5, 10]
    assert hissd["run_1"]["absolute_metrics"]["win_rate"] == [0.6]


def test_ablation_table_says_which_orderings_the_intervals_support(tmp_path):
    unseen = TASK_SET.unseen
    for seed in (0, 1, 2):
        write_run(tmp_path, "hissd", seed, {t: 0.6 + 0.01 * seed for t in unseen})
        write_run(tmp_path, "hissd-no-planning", seed, {t: 0.1 + 0.01 * seed for t in unseen})
        # as good as HiSSD on two seeds, worse on one: the intervals overlap
        write_run(tmp_path, "hissd-l2-loss", seed, {t: (0.615, 0.63, 0.2)[seed] for t in unseen})
        write_run(tmp_path, "bc-t", seed, {t: 0.3 for t in unseen})
    markdown, data = build_report(load_runs(tmp_path), reps=200)
    rows = data["marine-hard/expert"]["ablations"]
    assert list(rows) == ["hissd", "hissd-no-planning", "hissd-l2-loss"]  # bc-t is no ablation
    assert rows["hissd-no-planning"]["vs_hissd"] == "below, intervals apart"
    assert rows["hissd-l2-loss"]["vs_hissd"] == "intervals overlap"
    # run by run on every task: no-planning never beats a HiSSD run; L2-loss's runs (61.5,
    # 63, 20) against HiSSD's (60, 61, 62) win 2 + 3 + 0 of the 9 pairs
    assert rows["hissd-no-planning"]["improvement_over_hissd"] == pytest.approx((0.0, 0.0, 0.0))
    point, low, high = rows["hissd-l2-loss"]["improvement_over_hissd"]
    assert point == pytest.approx(5 / 9) and low < point < high
    assert rows["hissd"]["improvement_over_hissd"] is None
    assert "| below, intervals apart | 0.00 [0.00, 0.00] | 45.8 |" in markdown
    assert rows["hissd-no-planning"]["unseen"][0] == pytest.approx(11.0)
    assert rows["hissd-no-planning"]["paper_unseen"] == 45.8
    assert rows["hissd"]["paper_unseen"] == 61.2
    assert "| w/o planning (`hissd-no-planning`) | the planner's objective" in markdown
    assert rows["hissd-no-planning"]["seeds"] == rows["hissd"]["seeds"] == [0, 1, 2]
    assert "| variant | removes | seeds | source |" in markdown


def test_a_method_with_one_seed_gets_no_interval_and_no_ordering(tmp_path):
    unseen = TASK_SET.unseen
    for seed in (0, 1, 2):
        write_run(tmp_path, "hissd", seed, {t: 0.6 + 0.01 * seed for t in unseen})
    # far below HiSSD, but one seed: resampling it gives it back, a zero-width interval
    write_run(tmp_path, "hissd-no-planning", 0, {t: 0.1 for t in unseen})
    markdown, data = build_report(load_runs(tmp_path), reps=200)
    group = data["marine-hard/expert"]
    point, low, high = group["statistics"]["unseen"]["iqm"]["hissd-no-planning"]
    assert (point, low, high) == (pytest.approx(0.1), None, None)
    assert group["ablations"]["hissd-no-planning"]["vs_hissd"] == "one seed: not compared"
    assert group["ablations"]["hissd-no-planning"]["improvement_over_hissd"] is None
    assert "| one seed: not compared | fewer than 2 shared seeds | 45.8 |" in markdown
    # each row says its seeds: one for the variant beside HiSSD's three
    assert group["ablations"]["hissd-no-planning"]["seeds"] == [0]
    assert group["ablations"]["hissd"]["seeds"] == [0, 1, 2]
    row = "| hissd-no-planning | 0.0 (one seed: no interval) | 10.0 (one seed: no interval) |"
    assert row in markdown
    # and its means without a spread of "± 0.0", which would read as seeds that agree
    unseen_row = next(r for r in markdown.splitlines() if r.startswith("| *unseen average*"))
    assert unseen_row.endswith("| **61.0 ± 0.8** | 10.0 |")
    _, hissd_low, hissd_high = group["statistics"]["unseen"]["iqm"]["hissd"]
    assert hissd_low < hissd_high


def test_no_ablation_table_without_hissd_and_an_ablation(results):
    _, data = build_report(load_runs(results), reps=200)
    assert data["marine-hard/expert"]["ablations"] is None


def test_mamujoco_runs_are_reported_as_average_returns(tmp_path, monkeypatch):
    cheetah = get_task_set("halfcheetah")
    for seed, offset in ((0, 0.0), (1, 100.0)):
        run = tmp_path / "bc" / f"seed{seed}"
        run.mkdir(parents=True)
        final = {t: {"task": t, "metric": "return", "mean_return": 3000.0 + offset,
                     "win_rate": 0.0} for t in cheetah.tasks}  # fmt: skip
        (run / "summary.json").write_text(json.dumps({
            "method": "bc", "updates": 10, "final": final,
            "train_config": {"task_set": "halfcheetah", "quality": "expert", "seed": seed},
        }))  # fmt: skip
        (run / "evaluations.jsonl").write_text("")
    markdown, data = build_report(load_runs(tmp_path), reps=200)
    final = data["halfcheetah/expert"]["final"]["bc"]
    assert final["unseen"][:2] == pytest.approx((3050.0, 50.0))  # not x100, not a percent
    assert "score: average return" in markdown and "3050.0 ± 50.0" in markdown
    assert "Paper (its tables, `hissd.experiments.paper`), average return: bc source" in markdown
    # the summary's paper columns: HiSSD and the paper's MaMuJoCo baseline, BC
    from hissd.experiments.paper import paper_averages

    header, _, *rows = data["summary"].splitlines()
    assert header == "| task set | data | tasks | bc | paper: hissd | paper: bc |"
    for split, row in zip(("source", "unseen"), rows, strict=True):
        paper = paper_averages("halfcheetah", "expert", split)
        assert row.endswith(f"| {paper['hissd']:.1f} | {paper['bc']:.1f} |")
    assert "average score over all tasks (win rate, or return on MaMuJoCo" in markdown
    from hissd.experiments import report, write_report

    titles, draw = [], report.learning_curves
    monkeypatch.setattr(report, "learning_curves",
                        lambda *a: titles.append(a[3]) or draw(*a))  # fmt: skip
    paths = write_report(load_runs(tmp_path), tmp_path / "report", reps=200)
    assert paths["curves halfcheetah/expert"].stat().st_size > 0
    assert titles == ["halfcheetah, expert data: greedy average return during training"]


def test_runs_of_one_method_at_other_settings_get_rows_of_their_own(tmp_path):
    """ODIS at two settings with the same seeds must not be pooled as four seeds of one
    row; a field missing from an older record counts as its default (freeze_decoder=True
    is ODIS's), so it does not split runs that agree."""
    write_run(tmp_path, "odis", 0, {"3m": 0.8}, method_config={"skills": 3})
    write_run(tmp_path, "odis", 1, {"3m": 0.6},
              method_config={"skills": 3, "freeze_decoder": True})  # fmt: skip
    for seed, rate in ((0, 0.2), (1, 0.4)):
        write_run(tmp_path, "odis", seed, {"3m": rate}, where="earlier/odis",
                  method_config={"skills": 4, "freeze_decoder": False})  # fmt: skip
    write_run(tmp_path, "bc-t", 0, {"3m": 0.5})
    _, data = build_report(load_runs(tmp_path), reps=50)
    final = data["marine-hard/expert"]["final"]
    authors = "odis (freeze_decoder=True, skills=3)"
    earlier = "odis (freeze_decoder=False, skills=4)"
    assert set(final) == {"bc-t", authors, earlier}
    assert final[authors]["seeds"] == [0, 1] and final[earlier]["seeds"] == [0, 1]
    assert final[authors]["tasks"]["3m"][:2] == pytest.approx((70.0, 10.0))
    assert final[earlier]["tasks"]["3m"][:2] == pytest.approx((30.0, 10.0))


def test_how_an_update_is_computed_does_not_split_a_setting(tmp_path):
    """Micro-batches and rematerialisation change the cost of HiSSD's update, not its
    gradient: runs differing only in them are seeds of one row."""
    write_run(tmp_path, "hissd", 0, {"3m": 0.8}, method_config={"microbatches": 1})
    write_run(tmp_path, "hissd", 1, {"3m": 0.6},
              method_config={"microbatches": 4, "remat": False})  # fmt: skip
    _, data = build_report(load_runs(tmp_path), reps=50)
    final = data["marine-hard/expert"]["final"]
    assert set(final) == {"hissd"} and final["hissd"]["seeds"] == [0, 1]


def test_a_setting_is_compared_with_its_methods_defaults_run_by_run(tmp_path):
    """HiSSD at epsilon 0.1 and 0.5 beside its default 0.9 (a sensitivity study): each
    setting's P(> defaults) per split, hand-computed, and what the seeds support. At 0.1
    every run loses every task to every default run: P = 0, the defaults better. At 0.5
    a task's three runs score 0.7, 0.9, 0.8 against the defaults' 0.8: of the 9 pairs 3
    lose, 3 win, 3 tie (one half each), P = 0.5, not separated."""
    for seed in range(3):
        for epsilon, rate in ((0.9, 0.8), (0.1, 0.2), (0.5, (0.7, 0.9, 0.8)[seed])):
            write_run(tmp_path, "hissd", seed, {t: rate for t in TASK_SET.tasks},
                      method_config={"expectile": epsilon}, where=f"eps{epsilon}/hissd")
    write_run(tmp_path, "bc-t", 0, {"3m": 0.5})
    markdown, data = build_report(load_runs(tmp_path), reps=200)
    statistics = data["marine-hard/expert"]["statistics"]
    defaults = "hissd (expectile=0.9)"
    assert statistics["defaults_of"] == {"hissd (expectile=0.1)": defaults,
                                         "hissd (expectile=0.5)": defaults}  # fmt: skip
    for split in ("source", "unseen"):
        assert statistics[split]["vs_defaults"]["hissd (expectile=0.1)"] == pytest.approx(
            (0.0, 0.0, 0.0))
        point, low, high = statistics[split]["vs_defaults"]["hissd (expectile=0.5)"]
        assert point == pytest.approx(0.5) and low < 0.5 < high
    assert ("| hissd (expectile=0.1) | hissd (expectile=0.9) | 0.00 [0.00, 0.00] | 0.00 "
            "[0.00, 0.00] | the defaults better | the defaults better |") in markdown
    assert "| hissd (expectile=0.5) | hissd (expectile=0.9) | 0.50 [" in markdown
    assert markdown.count("not separated | not separated |") == 1


def test_settings_without_a_row_at_the_defaults_get_no_comparison(tmp_path):
    for epsilon in (0.1, 0.5):
        for seed in range(2):
            write_run(tmp_path, "hissd", seed, {"3m": epsilon}, method_config={
                "expectile": epsilon}, where=f"eps{epsilon}/hissd")  # fmt: skip
    markdown, data = build_report(load_runs(tmp_path), reps=50)
    assert data["marine-hard/expert"]["statistics"]["defaults_of"] == {}
    assert "settings against each method's defaults" not in markdown


def test_a_reference_directory_stands_in_for_each_methods_defaults(tmp_path):
    """``hissd report LONG --against SMALL``: every method's runs at 200 updates against
    its runs at 20 in the other directory, run by run. HiSSD's long runs win every task of
    every pair (P = 1); BC-t's tie every task (P = 0.5). ODIS ran only in the reference:
    no row. Neither directory's runs are at the trainer's default budget (30000)."""
    from hissd.experiments.report import Reference

    long, small = tmp_path / "long", tmp_path / "small"
    for seed in (0, 1):
        write_run(long, "hissd", seed, {t: 0.8 for t in TASK_SET.tasks}, train={"updates": 200})
        write_run(small, "hissd", seed, {t: 0.2 for t in TASK_SET.tasks}, train={"updates": 20})
        for root, updates in ((long, 200), (small, 20)):
            write_run(root, "bc-t", seed, {t: 0.5 for t in TASK_SET.tasks},
                      train={"updates": updates})  # fmt: skip
        write_run(small, "odis", seed, {"3m": 0.1}, train={"updates": 20})
    against = Reference("results/small", tuple(load_runs(small)))
    markdown, data = build_report(load_runs(long), reps=200, against=against)
    statistics = data["marine-hard/expert"]["statistics"]
    assert statistics["defaults_of"] == {"bc-t (updates=200)": "bc-t (updates=20)",
                                         "hissd (updates=200)": "hissd (updates=20)"}
    assert set(data["marine-hard/expert"]["final"]) == {
        "bc-t (updates=200)", "bc-t (updates=20)", "hissd (updates=200)", "hissd (updates=20)"}
    for split in ("source", "unseen"):
        vs = statistics[split]["vs_defaults"]
        assert vs["hissd (updates=200)"] == pytest.approx((1.0, 1.0, 1.0))
        assert vs["bc-t (updates=200)"] == pytest.approx((0.5, 0.5, 0.5))
    assert "### marine-hard, expert: settings against its runs in results/small" in markdown
    assert ("| hissd (updates=200) | hissd (updates=20) | 1.00 [1.00, 1.00] | 1.00 [1.00, "
            "1.00] | the setting better | the setting better |") in markdown
    assert "| P(> reference) source |" in markdown and data["against"] == "results/small"
    assert "regenerate with `hissd report RESULTS --against results/small`" in markdown
    # without the reference, the same runs have nothing to be compared with
    _, alone = build_report(load_runs(long), reps=50)
    assert alone["marine-hard/expert"]["statistics"]["defaults_of"] == {}


def test_a_reference_must_hold_one_setting_per_method_other_than_the_runs(tmp_path):
    from hissd.experiments.report import Reference

    here, there = tmp_path / "here", tmp_path / "there"
    write_run(here, "hissd", 0, {"3m": 0.8}, train={"updates": 200})
    write_run(there, "hissd", 0, {"3m": 0.8}, train={"updates": 200})
    same = Reference("there", tuple(load_runs(there)))
    with pytest.raises(HissdError, match="at the setting of hissd's runs in there; nothing"):
        build_report(load_runs(here), reps=50, against=same)
    write_run(there, "hissd", 1, {"3m": 0.8}, train={"updates": 20})
    mixed = Reference("there", tuple(load_runs(there)))
    with pytest.raises(HissdError, match="there: its runs of hissd are at more than one"):
        build_report(load_runs(here), reps=50, against=mixed)


def test_the_report_says_whether_its_runs_trained_on_the_same_data(tmp_path):
    same = {"3m": "a" * 64, "5m_vs_6m": "b" * 64, "9m_vs_10m": "c" * 64}
    write_run(tmp_path, "hissd", 0, {"3m": 0.8}, datasets=same)
    write_run(tmp_path, "bc-t", 0, {"3m": 0.5}, datasets=same)
    write_run(tmp_path, "bc-t", 1, {"3m": 0.7})  # recorded before runs named their data
    markdown, data = build_report(load_runs(tmp_path), reps=50)
    assert ("data: every run that records it trained on the same episodes (1 of 3 runs "
            "predate the record) (sha256 3m aaaaaaaaaaaa, 5m_vs_6m bbbbbbbbbbbb, "
            "9m_vs_10m cccccccccccc)") in markdown
    ((checksum, paths),) = data["marine-hard/expert"]["datasets"]["3m"].items()
    assert checksum == "a" * 64
    assert sorted(paths) == sorted(str(tmp_path / m / "seed0") for m in ("hissd", "bc-t"))

    # one run on other 5m_vs_6m episodes: the table says it mixes datasets, and how
    write_run(tmp_path, "hissd", 1, {"3m": 0.6}, datasets={**same, "5m_vs_6m": "d" * 64})
    markdown, data = build_report(load_runs(tmp_path), reps=50)
    assert ("**data differ between these runs** (1 of 4 runs predate the record): 5m_vs_6m: "
            "bbbbbbbbbbbb (2 runs), dddddddddddd (1 run).") in markdown
    assert set(data["marine-hard/expert"]["datasets"]["5m_vs_6m"]) == {"b" * 64, "d" * 64}


def test_each_source_task_is_set_beside_its_training_datas_own_score(tmp_path):
    """The cards of the data the runs recorded give the tables a *data* column (percent,
    as the methods' win rates) and its source average; a task whose runs trained on two
    versions of its data, or whose card is absent, has none."""
    from hissd.data.cards import DataLevel

    same = {"3m": "a" * 64, "5m_vs_6m": "b" * 64, "9m_vs_10m": "c" * 64}
    write_run(tmp_path, "hissd", 0, {"3m": 0.8}, datasets=same)
    write_run(tmp_path, "bc-t", 0, {"3m": 0.5}, datasets=same)
    levels = {c: DataLevel(t, "expert", c, 1.0, w)
              for t, c, w in (("3m", "a" * 64, 0.9), ("5m_vs_6m", "b" * 64, 0.3),
                              ("9m_vs_10m", "c" * 64, 0.6))}  # fmt: skip
    markdown, data = build_report(load_runs(tmp_path), reps=50, levels=levels)
    assert data["marine-hard/expert"]["data_scores"] == pytest.approx(
        {"3m": 90.0, "5m_vs_6m": 30.0, "9m_vs_10m": 60.0})
    rows = {line.split(" | ")[0].strip("| "): line for line in markdown.splitlines()
            if line.startswith("| ") and line.count("|") == 6}  # fmt: skip
    assert rows["3m"].endswith("| **80.0** | 90.0 |")  # the data is not bolded against
    assert rows["*source average*"].endswith("| 60.0 |")
    assert rows["4m"].endswith("| - |")  # an unseen task has no data
    assert "from their dataset cards (matched by sha256)" in markdown
    # the summary: the data's source average ((90 + 30 + 60) / 3) beside the methods'
    # (HiSSD 80 / 3, BC-t 50 / 3), before the paper's columns; none for the unseen tasks
    assert "| bc-t | the data itself | paper: hissd | paper: bc-best |" in data["summary"]
    rows = ("| marine-hard | expert | source | 26.7 (1) | 16.7 (1) | 60.0 | 84.5 | 81.1 |\n"
            "| marine-hard | expert | unseen | 0.0 (1) | 0.0 (1) | - | 61.2 | 46.8 |")
    assert rows in data["summary"]

    write_run(tmp_path, "hissd", 1, {"3m": 0.6}, datasets={**same, "3m": "d" * 64})
    del levels["c" * 64]
    markdown, data = build_report(load_runs(tmp_path), reps=50, levels=levels)
    assert data["marine-hard/expert"]["data_scores"] == pytest.approx({"5m_vs_6m": 30.0})
    assert "none for 3m, 9m_vs_10m (no card among those given, or the runs" in markdown
    # a card of another task under the recorded sha256 is refused, not drawn
    levels["b" * 64] = DataLevel("3m", "expert", "b" * 64, 1.0, 0.3)
    with pytest.raises(HissdError, match="sha256 bbbbbbbbbbbb is 3m's, the runs trained on "
                       "it as 5m_vs_6m's"):  # fmt: skip
        build_report(load_runs(tmp_path), reps=50, levels=levels)


def test_runs_without_a_data_record_say_so(results):
    markdown, _ = build_report(load_runs(results), reps=50)
    assert "data: not recorded (runs written before runs named their data's sha256)" in markdown


def test_bc_best_is_the_better_behaviour_cloning_per_task_and_the_baseline(tmp_path):
    """The paper's BC-best: per task the better of BC-t and BC-r by its mean over seeds;
    the report's probabilities of improvement are then over BC-best, and HiSSD's over
    every other method is shown beside them."""
    from hissd.experiments.report import with_bc_best

    # bc-t better on 3m (0.5, 0.7 vs 0.2, 0.2), bc-r better on 4m (0.9, 0.7 vs 0.4, 0.4)
    for seed, (t3, t4, r3, r4) in enumerate([(0.5, 0.4, 0.2, 0.9), (0.7, 0.4, 0.2, 0.7)]):
        write_run(tmp_path, "bc-t", seed, {"3m": t3, "4m": t4})
        write_run(tmp_path, "bc-r", seed, {"3m": r3, "4m": r4})
        write_run(tmp_path, "hissd", seed, {"3m": 0.8, "4m": 0.8})
    runs = load_runs(tmp_path)
    best = [r for r in with_bc_best(runs, TASK_SET) if r.method == "bc-best"]
    assert [r.seed for r in best] == [0, 1]
    assert [(r.final["3m"], r.final["4m"]) for r in best] == [(0.5, 0.9), (0.7, 0.7)]
    agg = aggregate(with_bc_best(runs, TASK_SET), TASK_SET)
    assert agg["bc-best"]["tasks"]["4m"] == pytest.approx((80.0, 10.0, 2))
    markdown, data = build_report(runs, reps=50)
    assert "P(> bc-best) unseen" in markdown and "P(hissd > it) unseen" in markdown
    stats = data["marine-hard/expert"]["statistics"]
    assert stats["baseline"] == "bc-best"
    # unseen: 4m and eight tasks at 0 for everyone (ties: one half). HiSSD's 0.8 beats
    # bc-t's 0.4 in all four pairs: (1 + 8 / 2) / 9; against bc-best's 0.9 and 0.7 it wins
    # two pairs of four: (0.5 + 8 / 2) / 9
    over = stats["unseen"]["hissd_over"]
    assert set(over) == {"bc-best", "bc-r", "bc-t"}
    assert over["bc-t"][0] == pytest.approx(5 / 9) and over["bc-best"][0] == pytest.approx(0.5)
    # one probability, one number: the P(hissd > it) column's BC-best row is the P(>
    # bc-best) column's HiSSD row, interval included, on both splits
    for split in ("source", "unseen"):
        assert stats[split]["hissd_over"]["bc-best"] == stats[split]["improvement"]["hissd"]
    # which orderings the seeds support: on the source tasks HiSSD's 0.8 beats bc-r's 0.2
    # on 3m in every pair (two ties elsewhere): P = (1 + 2 / 2) / 3 in every resample, its
    # interval above 0.5; against bc-best on the unseen ones P is 0.5 itself
    verdicts = stats["orderings"]
    assert verdicts["source"]["bc-r"] == "HiSSD better"
    assert verdicts["unseen"]["bc-best"] == "not separated"
    assert "Orderings on the source tasks" in markdown
    # without BC-r there is no BC-best: BC-t is the baseline, as before
    only_t = [r for r in runs if r.method != "bc-r"]
    assert all(r.method != "bc-best" for r in with_bc_best(only_t, TASK_SET))


def test_each_table_says_what_its_runs_cost_in_core_hours(tmp_path):
    write_run(tmp_path, "hissd", 0, {"3m": 0.8}, wall_s=1800.0)
    write_run(tmp_path, "hissd", 1, {"3m": 0.6}, wall_s=3600.0)
    write_run(tmp_path, "bc-t", 0, {"3m": 0.5}, wall_s=360.0)
    markdown, _ = build_report(load_runs(tmp_path), reps=20)
    assert ("cost (core-hours, one core per run): bc-t 0.10 (1 run), hissd 1.50 (2 runs); "
            "1.60 in all") in markdown


def test_the_summary_table_heads_the_report_with_every_cells_averages(tmp_path):
    """One table before the sections: a row per (task set, quality, split), a column per
    method with mean ± std (seed count), BC-best where BC-t and BC-r both ran, the paper's
    HiSSD and BC-best for the cell; ablation variants are left to their own table."""
    for seed, (h, t, r) in enumerate([(0.8, 0.5, 0.2), (0.6, 0.7, 0.4)]):
        write_run(tmp_path, "hissd", seed, {"3m": h, "4m": h})
        write_run(tmp_path, "bc-t", seed, {"3m": t})
        write_run(tmp_path, "bc-r", seed, {"3m": r, "4m": 0.3})
    write_run(tmp_path, "hissd-no-planning", 0, {"3m": 0.1})
    markdown, data = build_report(load_runs(tmp_path), reps=20)
    summary = data["summary"]
    assert markdown.index("## Summary") < markdown.index("## marine-hard, expert: final policy")
    assert summary in markdown
    lines = summary.splitlines()
    assert lines[0] == ("| task set | data | tasks | hissd | bc-best | bc-t | bc-r "
                        "| paper: hissd | paper: bc-best |")  # fmt: skip
    # source (3m, 5m_vs_6m, 9m_vs_10m): hissd (80 + 0 + 0) / 3 and (60 + 0 + 0) / 3
    # bc-best takes bc-t on 3m (60 against 30 on average), bc-r on 4m (30 against 0)
    assert lines[2] == ("| marine-hard | expert | source | 23.3 ± 3.3 (2) | 20.0 ± 3.3 (2) "
                        "| 20.0 ± 3.3 (2) | 10.0 ± 3.3 (2) | 84.5 | 81.1 |")  # fmt: skip
    # unseen (9 tasks): hissd 4m 80 / 60 -> 80/9 ± 10/9; bc-best 4m 30 -> 30/9
    assert lines[3] == ("| marine-hard | expert | unseen | 7.8 ± 1.1 (2) | 3.3 ± 0.0 (2) "
                        "| 0.0 ± 0.0 (2) | 3.3 ± 0.0 (2) | 61.2 | 46.8 |")  # fmt: skip
    assert "no-planning" not in summary


def test_probability_of_improvement_is_rliables_number_for_number():
    """The vectorised P(X > Y) of the reports' bootstraps equals rliable's own on random
    scores, on scores with ties (win rates repeat), on equal columns and on run counts
    that differ."""
    import numpy as np
    from rliable import metrics

    from hissd.experiments.statistics import probability_of_improvement

    rng = np.random.default_rng(0)
    cases = [(rng.random((5, 9)), rng.random((5, 9))),
             (rng.integers(0, 4, (5, 12)) / 4, rng.integers(0, 4, (3, 12)) / 4),
             (np.ones((2, 3)), np.ones((2, 3))),
             (rng.random((1, 7)), rng.random((4, 7)))]  # fmt: skip
    same = rng.random((4, 5))
    cases.append((same, same.copy()))
    for x, y in cases:
        assert probability_of_improvement(x, y) == pytest.approx(
            metrics.probability_of_improvement(x, y), abs=1e-12)
