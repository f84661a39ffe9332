"""``hissd demo --tiny``: the README's main job end to end at test size."""

import json

import pytest

from hissd.behavior.families import DEFAULT_FAMILY
from hissd.cli import main
from hissd.envs import get_task_set

pytestmark = pytest.mark.xdist_group("demo")


def test_tiny_demo_trains_both_methods_and_reports_all_12_tasks(tmp_path, capsys):
    assert main(["demo", "--tiny", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    report = (tmp_path / "report.md").read_text()
    tasks = get_task_set("marine-hard").tasks
    assert len(tasks) == 12
    for task in tasks:
        assert f"| {task} | " in report and f"| {task} | " in out
    # each source task beside its collected data's own win rate, from the data's cards
    assert "| task | split | bc-t | hissd | data |" in report
    assert "| task | split | bc-t | hissd | data |" in out
    assert (tmp_path / "curves_marine-hard_expert.png").stat().st_size > 0
    manifest = json.loads((tmp_path / "runs" / "manifest.json").read_text())
    assert manifest["counts"] == {"finished": 2}
    for method in ("hissd", "bc-t"):
        summary = json.loads((tmp_path / "runs" / method / "marine-hard/expert/seed0/summary.json")
                             .read_text())  # fmt: skip
        assert set(summary["final"]) == set(tasks)
        assert all(r["invalid_actions"] == 0 for r in summary["final"].values())
        # the record names the behaviour family and each policy's history
        for source in get_task_set("marine-hard").source:
            made_by = summary["data_provenance"][source]
            assert made_by["family"] == DEFAULT_FAMILY
            assert made_by["initialisation"] not in ("", "not recorded")
