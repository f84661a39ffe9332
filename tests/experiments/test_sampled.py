"""Greedy against sampled play: ``hissd evaluate --checkpoint RUN [--sample]`` and the
experiment that plays a directory of runs both ways beside their data's own score
(:mod:`hissd.experiments.sampled`)."""

import json
import shutil

import numpy as np
import pytest

from hissd.cli import main
from hissd.data import DatasetInfo
from hissd.data.cards import DataLevel, write_card
from hissd.errors import HissdError
from hissd.experiments import sampled
from hissd.methods import build
from hissd.runs import CHECKPOINT, SUMMARY
from hissd.training import train

# one trained run shared by this file's tests (its evaluators compile once per worker)
pytestmark = pytest.mark.xdist_group("sampled-play")


@pytest.fixture(scope="module")
def run(tmp_path_factory, random_dataset):
    """A finished tiny BC-t run on 3m's random episodes, evaluated at the end at seed 3."""
    method, config = build("bc-t", "tiny", ["updates=2", "eval_episodes=16", "seed=3"])
    out = tmp_path_factory.mktemp("results") / "bc-t" / "marine-hard" / "expert" / "seed3"
    train(method, config, out, [random_dataset("3m")], progress=False, evaluate_tasks=["3m"])
    return out


def test_a_checkpoint_plays_greedy_as_its_run_did_and_sampled_on_request(run, tmp_path,
                                                                         capsys):  # fmt: skip
    """The greedy replay at the run's seed and episode count is the trainer's final
    evaluation; ``--sample`` plays the same policy with its actions drawn from it."""
    final = json.loads((run / SUMMARY).read_text())["final"]["3m"]

    def play(*flags: str) -> dict:
        out = tmp_path / "-".join(("ev", *flags))
        assert main(["evaluate", "--checkpoint", str(run), "--maps", "3m", "--episodes", "16",
                     "--seed", "3", "--out", str(out), *flags]) == 0  # fmt: skip
        return json.loads((out / "evaluation.json").read_text())

    greedy = play()
    assert greedy["greedy"] is True and greedy["seed"] == 3 and greedy["episodes"] == 16
    scalars = greedy["tasks"]["3m"]  # the run's record also keeps per-episode outcomes
    assert scalars == {name: final[name] for name in scalars}
    drawn = play("--sample")
    assert drawn["greedy"] is False and drawn["tasks"]["3m"]["episodes"] == 16
    played = lambda r: (r["mean_return"], r["mean_length"])
    assert played(drawn["tasks"]["3m"]) != played(final)
    # the title says how it played (the file's: the terminal's table wraps long paths)
    assert "sampled actions" in (tmp_path / "ev---sample" / "evaluation.md").read_text()
    capsys.readouterr()
    # a reference policy has no sampling mode to switch to
    assert main(["evaluate", "--maps", "3m", "--sample"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("hissd: error: evaluate --sample") and "--checkpoint" in err


def test_the_experiment_plays_each_run_once_and_reports_it_beside_its_data(
    run, tmp_path, random_dataset
):
    """Each run's record holds its recorded greedy evaluation and the sampled one (the
    same as ``hissd evaluate --sample`` gives); a second pass plays nothing again; the
    report sets both beside the data's own win rate, read from the data's card."""
    results, out = run.parents[3], tmp_path / "sampled"
    [path] = sampled.measure([results], out, progress=False)
    assert path == out / "runs" / "bc-t" / "marine-hard" / "expert" / "seed3.json"
    record = json.loads(path.read_text())
    summary = json.loads((run / SUMMARY).read_text())
    assert record["greedy"]["3m"]["win_rate"] == summary["final"]["3m"]["win_rate"]
    assert record["episodes"] == 16 and record["eval_seed"] == 3
    assert record["datasets"] == summary["datasets"] and "provenance" in record
    assert sampled.measure([results], out, progress=False) == []  # resumed: nothing left
    assert main(["evaluate", "--checkpoint", str(run), "--maps", "3m", "--episodes", "16",
                 "--seed", "3", "--sample", "--out", str(tmp_path / "ev")]) == 0  # fmt: skip
    by_hand = json.loads((tmp_path / "ev" / "evaluation.json").read_text())["tasks"]["3m"]
    assert record["sampled"]["3m"] == {k: by_hand[k] for k in record["sampled"]["3m"]}

    _, data = random_dataset("3m")
    cards = tmp_path / "cards"
    info = DatasetInfo(task="3m", quality="expert", behaviour_policy="random",
                       checksum=summary["datasets"]["3m"])  # fmt: skip
    write_card(data, info, cards / "3m" / "expert.h5")
    written = sampled.write_report(out, [str(cards)])
    assert [p.name for p in written] == ["report.json", "report.md", "sampled.png"]
    report = json.loads((out / "report.json").read_text())
    [row] = report["rows"]
    assert report["table"] in (out / "report.md").read_text()
    assert row["seeds"] == [3] and row["data"] == pytest.approx(100 * float(data.won.mean()))
    assert row["greedy"][0] == pytest.approx(100 * record["greedy"]["3m"]["win_rate"])
    assert row["sampled"][0] == pytest.approx(100 * record["sampled"]["3m"]["win_rate"])
    assert "| marine-hard | expert | bc-t | 1 |" in (out / "report.md").read_text()
    with pytest.raises(HissdError, match="no finished training run to play of odis"):
        sampled.measure([results], out, methods=["odis"], progress=False)


def _record(seed: int, greedy: list[float], drawn: list[float], sha: str = "a") -> dict:
    tasks = ["3m", "5m"]
    rates = lambda xs: {t: {"win_rate": x} for t, x in zip(tasks, xs, strict=True)}
    return {"run": f"r{seed}", "method": "hissd", "task_set": "marine-easy",
            "quality": "medium", "seed": seed, "datasets": {t: f"{sha}-{t}" for t in tasks},
            "greedy": rates(greedy), "sampled": rates(drawn)}  # fmt: skip


def test_a_row_averages_the_seeds_and_pairs_each_run_with_itself():
    """Hand-computed: source averages per run (greedy 50, 70; sampled 40, 75), their mean
    and std, the per-run differences (-10, +5) and the data's own average."""
    records = [_record(0, [0.4, 0.6], [0.3, 0.5]), _record(1, [0.6, 0.8], [0.7, 0.8])]
    levels = {f"a-{t}": DataLevel(t, "medium", f"a-{t}", 1.0, w)
              for t, w in (("3m", 0.2), ("5m", 0.3))}  # fmt: skip
    [row] = sampled.summarise(records, levels)
    np.testing.assert_allclose(row["greedy"], [60.0, 10.0])
    np.testing.assert_allclose(row["sampled"], [57.5, 17.5])
    np.testing.assert_allclose(row["difference"], [-2.5, -10.0, 5.0])
    assert row["sampled_higher"] == 1 and row["seeds"] == [0, 1]
    assert row["data"] == pytest.approx(25.0)
    # runs on two versions of a task's data have no one level to be set beside
    mixed = [records[0], _record(1, [0.6, 0.8], [0.7, 0.8], sha="b")]
    assert sampled.summarise(mixed, levels)[0]["data"] is None
    assert sampled.summarise(records, None)[0]["data"] is None


def test_a_run_is_played_from_the_copy_that_keeps_its_checkpoint(run, tmp_path):
    """A grid's records copied from another sweep lack checkpoints: the run is played from
    the sweep's own directory; a run with no checkpoint anywhere is left out and named."""
    copy = tmp_path / "copy" / "bc-t" / "marine-hard" / "expert" / "seed3"
    shutil.copytree(run, copy)
    (copy / CHECKPOINT).unlink()
    playable, missing = sampled.playable_runs([tmp_path / "copy", run.parents[3]])
    assert [r.path for r in playable] == [str(run)] and missing == []
    playable, missing = sampled.playable_runs([tmp_path / "copy"])
    assert playable == [] and [r.path for r in missing] == [str(copy)]


def _cell(rng: np.random.Generator) -> tuple[list, list[dict]]:
    """Marine-Easy medium runs of HiSSD, BC-t and BC-r (3 seeds): their greedy final win
    rates as runs and, beside them, the records of their sampled play (other rates)."""
    from hissd.envs import get_task_set
    from hissd.runs import RunResult

    source = get_task_set("marine-easy").source
    runs, records = [], []
    for method in ("hissd", "bc-t", "bc-r"):
        for seed in range(3):
            greedy, drawn = (rng.integers(0, 33, len(source)) / 32 for _ in range(2))
            runs.append(RunResult(path=f"{method}{seed}", method=method,
                                  task_set="marine-easy", quality="medium", seed=seed,
                                  final=dict(zip(source, greedy, strict=True)), best={},
                                  best_step=None, updates=600))  # fmt: skip
            rates = lambda xs: {t: {"win_rate": float(x)} for t, x in zip(source, xs,
                                                                          strict=True)}
            records.append({"run": f"{method}{seed}", "method": method,
                            "task_set": "marine-easy", "quality": "medium", "seed": seed,
                            "updates": 600, "greedy": rates(greedy), "sampled": rates(drawn)})
    return runs, records


def test_the_greedy_statistics_are_the_grid_reports_and_the_sampled_ones_its_method():
    """On the same runs, the greedy IQMs and P(HiSSD > BC-best) are exactly the grid
    report's source numbers (one bootstrap); the sampled ones are the same statistics of
    the sampled rates: P(HiSSD > BC-t) by hand over every pair of runs, and BC-best chosen
    per task by the sampled means."""
    from hissd.envs import get_task_set
    from hissd.experiments.report import statistics_table, with_bc_best

    runs, records = _cell(np.random.default_rng(0))
    task_set = get_task_set("marine-easy")
    _, report = statistics_table(with_bc_best(runs, task_set), task_set, reps=200)
    rows = {r["method"]: r for r in sampled.statistics(records, reps=200)}
    assert sorted(rows) == ["bc-best", "bc-r", "bc-t", "hissd"]
    for method, row in rows.items():
        assert row["greedy_iqm"] == pytest.approx(report["source"]["iqm"][method])
        assert row["seeds"] == 3
    assert rows["bc-best"]["greedy_hissd_over"] == pytest.approx(
        report["source"]["improvement"]["hissd"])
    for method in ("bc-best", "bc-r", "bc-t"):  # the report's own column, interval included
        assert rows[method]["greedy_hissd_over"] == report["source"]["hissd_over"][method]
    assert "greedy_hissd_over" not in rows["hissd"]

    source = task_set.source
    drawn = {m: np.array([[r["sampled"][t]["win_rate"] for t in source] for r in records
                          if r["method"] == m]) for m in ("hissd", "bc-t", "bc-r")}  # fmt: skip
    x, y = drawn["hissd"][:, None, :], drawn["bc-t"][None, :, :]
    by_hand = float(np.mean((x > y).mean((0, 1)) + 0.5 * (x == y).mean((0, 1))))
    point, low, high = rows["bc-t"]["sampled_hissd_over"]
    assert point == pytest.approx(by_hand) and low <= point <= high
    r_better = drawn["bc-r"].mean(0) > drawn["bc-t"].mean(0)  # per task, over the seeds
    assert 0 < r_better.sum() < len(source)  # (this draw mixes the two)
    best = np.where(r_better[None, :], drawn["bc-r"], drawn["bc-t"])
    x, y = drawn["hissd"][:, None, :], best[None, :, :]
    by_hand = float(np.mean((x > y).mean((0, 1)) + 0.5 * (x == y).mean((0, 1))))
    assert rows["bc-best"]["sampled_hissd_over"][0] == pytest.approx(by_hand)
    verdicts = {"HiSSD better", "HiSSD worse", "not separated"}
    assert {rows[m]["sampled_verdict"] for m in ("bc-t", "bc-r", "bc-best")} <= verdicts


def test_the_report_holds_both_tables_and_one_seed_claims_no_interval(tmp_path):
    """``report.md`` quotes the statistics table as ``report.json`` holds it; a method
    with one seed shows its IQM without an interval and no probability of improvement."""
    _, records = _cell(np.random.default_rng(1))
    records = [r for r in records if r["method"] != "bc-r" or r["seed"] == 0]
    out = tmp_path / "sampled"
    for r in records:
        path = out / "runs" / r["method"] / r["task_set"] / r["quality"] / f"seed{r['seed']}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({**r, "datasets": {}}))
    sampled.write_report(out, reps=50)
    report = json.loads((out / "report.json").read_text())
    assert report["statistics_table"] in (out / "report.md").read_text()
    rows = {r["method"]: r for r in report["statistics"]}
    assert rows["bc-r"]["seeds"] == 1 and rows["bc-r"]["sampled_iqm"][1] is None
    assert "one seed: no interval" in report["statistics_table"]
    # the per-run table: a row of one seed shows its value, no spread of zero
    row = next(line for line in report["table"].splitlines() if "| bc-r | 1 |" in line)
    assert "±" not in row and "[" not in row
    # BC-best needs both behaviour clonings on a seed: it exists on seed 0 alone
    assert rows["bc-best"]["seeds"] == 1 and rows["bc-best"]["sampled_hissd_over"] is None
    assert rows["bc-t"]["sampled_verdict"] in {"HiSSD better", "HiSSD worse", "not separated"}


def test_a_pass_with_nothing_new_names_no_played_run_and_keeps_the_report(run, tmp_path,
                                                                           capsys):  # fmt: skip
    """Once a run is played, a later pass over a copy of it without its checkpoint (a
    fresh clone's restored records) neither calls it missing nor rewrites the report."""
    out = tmp_path / "sampled"
    argv = ["--out", str(out)]
    assert sampled.main([str(run.parents[3]), *argv]) == 0
    report = (out / "report.json").read_bytes()
    copy = tmp_path / "copy" / "bc-t" / "marine-hard" / "expert" / "seed3"
    shutil.copytree(run, copy)
    (copy / CHECKPOINT).unlink()
    capsys.readouterr()
    assert sampled.main([str(tmp_path / "copy"), *argv]) == 0
    printed = capsys.readouterr()
    assert "no checkpoint" not in printed.err and "no run left to play" in printed.out
    assert (out / "report.json").read_bytes() == report
