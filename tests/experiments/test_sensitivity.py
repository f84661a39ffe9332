"""HiSSD's sensitivity studies in a report: one row per value of the paper's epsilon,
alpha and beta, each beside the paper's averages at the same value (hand-computed from its
appendix tables) and compared run by run with the defaults."""

import pytest
from test_report import TASK_SET, write_run

from hissd.errors import HissdError
from hissd.experiments import build_report, load_runs
from hissd.experiments.paper import paper_sensitivity


def test_the_papers_averages_are_the_means_of_its_per_task_means():
    epsilon = paper_sensitivity("epsilon")
    assert sorted(epsilon) == [0.1, 0.3, 0.5, 0.7, 0.9]
    # tab:epsilon_sensitity, epsilon 0.1: 3m 99.6, 5m_vs_6m 73.5, 9m_vs_10m 98.3
    assert epsilon[0.1]["source"] == pytest.approx((99.6 + 73.5 + 98.3) / 3)
    assert epsilon[0.1]["unseen"] == pytest.approx(
        (97.7 + 99.8 + 99.2 + 69.0 + 29.2 + 46.0 + 82.1 + 11.5 + 0.2) / 9)
    assert [v for v, cell in epsilon.items() if cell["default"]] == [0.9]
    assert [v for v, cell in paper_sensitivity("alpha").items() if cell["default"]] == [10.0]
    # every table's default column is the main table's HiSSD expert column
    defaults = {p: next(c for c in paper_sensitivity(p).values() if c["default"])
                for p in ("epsilon", "alpha", "beta")}  # fmt: skip
    assert defaults["alpha"] == defaults["beta"] == defaults["epsilon"]
    with pytest.raises(HissdError, match=r"sensitivity parameter.*'gamma'.*epsilon"):
        paper_sensitivity("gamma")


def _hissd(root, seed, rate, where, **config):
    write_run(root, "hissd", seed, {t: rate for t in TASK_SET.tasks},
              method_config={"expectile": 0.9, "alpha": 10.0, "beta": 0.05, **config},
              where=f"{where}/hissd")  # fmt: skip


def test_each_value_gets_a_row_beside_the_papers_and_the_defaults(tmp_path):
    """Defaults win 0.8 on every task; epsilon 0.1 wins 0.2 (every pair lost: P = 0);
    alpha 5 wins 0.9 (every pair won: P = 1); two seeds each."""
    for seed in range(2):
        _hissd(tmp_path, seed, 0.8, "default")
        _hissd(tmp_path, seed, 0.2, "eps", expectile=0.1)
        _hissd(tmp_path, seed, 0.9, "alpha", alpha=5.0)
    write_run(tmp_path, "bc-t", 0, {"3m": 0.5})
    markdown, data = build_report(load_runs(tmp_path), reps=100)
    rows = data["marine-hard/expert"]["sensitivity"]["rows"]
    assert [(r["parameter"], r["value"]) for r in rows] == [
        (None, None), ("epsilon", 0.1), ("alpha", 5.0)]
    assert [r["unseen"][0] for r in rows] == pytest.approx([80.0, 20.0, 90.0])
    assert rows[1]["over_defaults"]["unseen"] == pytest.approx((0.0, 0.0, 0.0))
    assert rows[2]["over_defaults"]["source"] == pytest.approx((1.0, 1.0, 1.0))
    assert rows[1]["paper"]["source"] == pytest.approx(paper_sensitivity("epsilon")[0.1]["source"])
    assert rows[2]["paper"]["unseen"] == pytest.approx(paper_sensitivity("alpha")[5.0]["unseen"])
    assert "HiSSD's sensitivity beside the paper's" in markdown
    assert ("| defaults | epsilon 0.9, alpha 10, beta 0.05 | 0, 1 | 80.0 ± 0.0 | 80.0 ± 0.0 "
            "| (reference) | (reference) | 87.0 | 61.9 |") in markdown
    assert ("| epsilon (`expectile`) | 0.1 | 0, 1 | 20.0 ± 0.0 | 20.0 ± 0.0 | 0.00 [0.00, "
            "0.00] | 0.00 [0.00, 0.00] | 90.5 | 59.4 |") in markdown
    assert "| alpha (`alpha`) | 5 | 0, 1 | 90.0 ± 0.0 | 90.0 ± 0.0 | 1.00 [1.00, 1.00]" in markdown


def test_a_run_off_its_defaults_in_two_parameters_or_another_field_is_no_row(tmp_path):
    for seed in range(2):
        _hissd(tmp_path, seed, 0.8, "default")
        _hissd(tmp_path, seed, 0.5, "both", expectile=0.1, alpha=5.0)
        _hissd(tmp_path, seed, 0.5, "lr", lr=0.5)
    _, data = build_report(load_runs(tmp_path), reps=50)
    # neither setting is one of the paper's values alone: no sensitivity table at all
    assert data["marine-hard/expert"]["sensitivity"] is None
    _hissd(tmp_path, 0, 0.6, "beta", beta=1.0)
    _, data = build_report(load_runs(tmp_path), reps=50)
    rows = data["marine-hard/expert"]["sensitivity"]["rows"]
    assert [(r["parameter"], r["value"]) for r in rows] == [(None, None), ("beta", 1.0)]
    assert rows[1]["over_defaults"]["unseen"] is None  # one seed at beta 1: not compared


def test_no_sensitivity_table_for_runs_at_one_setting(tmp_path):
    for seed in range(2):
        _hissd(tmp_path, seed, 0.8, "default")
    _, data = build_report(load_runs(tmp_path), reps=50)
    assert data["marine-hard/expert"]["sensitivity"] is None
