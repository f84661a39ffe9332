"""The paper's tables as the package ships them (hissd.experiments.paper): the number of
cells of each table, values checked by hand against the paper's tables, the splits against
the repository's task sets, the paper's averages and the errors of unknown names."""

import importlib.util
import json
import math
import tomllib
from importlib import resources
from pathlib import Path

import pytest

from hissd.envs import get_task_set
from hissd.errors import HissdError
from hissd.experiments.paper import (
    paper_averages,
    paper_labels,
    paper_notes,
    paper_score,
    paper_table,
)

ROOT = Path(__file__).resolve().parents[2]
TRANSCRIPTION = ROOT.parent / "shared" / "PAPER-TABLES.md"  # the maintainers' copy only
QUALITIES = ("expert", "medium", "medium-expert", "medium-replay")

# what each table covers, as the transcription's summary index says
COUNTS = {
    "tab:mainresults": 4 * 4 * (3 + 9),  # qualities x methods x Marine-Hard tasks
    "tab:mamujoco_results": 5 * (5 + 2),  # methods x HalfCheetah tasks
    "tab:model-ablation1": 6 * 4 * 2,  # variants x qualities x splits
    "tab:marine-easy": 3 + 7,
    "tab:marine-hard": 3 + 9,
    "tab:stalker-zealot": 3 + 9,
    "tab:smac_dataset": 8 * 4,  # source tasks x qualities
    "tab:mamujoco_dataset_return": 5,
    "tab:smac_hyperparameters": 13,
    "tab:mamujoco_hyperparameters": 13,
    "tab:mainresults2": 4 * 4 * (3 + 7),
    "tab:mainresults3": 4 * 4 * (3 + 10),
    "app:stalker_mean": 4 * 4 * 2,
    "tab:epsilon_sensitity": 5 * (3 + 9),  # values x tasks
    "tab:alpha_sensitity": 4 * (3 + 9),
    "tab:model_sensitity": 5 * (3 + 9),
    "app:compare_hygen": 2 * 3 * (3 + 9),
    "app:addition_ablation": 3 * 4 * 2,
}
RESULT_KINDS = ("per-task", "average", "sensitivity")


def cell(label, **fields):
    (found,) = [c for c in paper_table(label)["cells"]
                if all(c.get(k) == v for k, v in fields.items())]  # fmt: skip
    return found


def test_the_file_is_strict_json_and_ships_with_the_package():
    def refuse(name):
        raise ValueError(f"not strict JSON: {name}")

    text = resources.files("hissd.experiments").joinpath("paper_tables.json").read_text("utf-8")
    document = json.loads(text, parse_constant=refuse)
    assert list(document["tables"]) == list(paper_labels()) == list(COUNTS)
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "experiments/paper_tables.json" in pyproject["tool"]["setuptools"]["package-data"][
        "hissd"]


def test_every_table_has_its_cells_and_fields():
    for label, count in COUNTS.items():
        table = paper_table(label)
        assert table["label"] == label and table["title"], label
        first, last = table["source_lines"]
        assert 0 < first < last, label
        assert len(table["cells"]) == count, label
    results = sum(len(paper_table(label)["cells"]) for label in COUNTS
                  if paper_table(label)["kind"] in RESULT_KINDS)  # fmt: skip
    assert results == 939  # "In all: 939 mean ± std cells"


def test_each_result_cell_is_printed_once():
    for label in COUNTS:
        table = paper_table(label)
        if table["kind"] not in RESULT_KINDS:
            continue
        keys = [tuple((k, v) for k, v in c.items() if k not in ("mean", "std"))
                for c in table["cells"]]  # fmt: skip
        assert len(set(keys)) == len(keys), label
        for c in table["cells"]:
            assert c["quality"] in QUALITIES and c["split"] in ("source", "unseen"), label
            assert math.isfinite(c["mean"]) and c["std"] >= 0, label


def test_values_checked_by_hand_against_the_paper():
    # tab:mainresults (Marine-Hard)
    assert paper_score("marine-hard", "expert", "hissd", "3m") == (99.5, 0.3)
    assert paper_score("marine-hard", "medium-replay", "bc-best", "10m_vs_11m") == (46.8, 6.6)
    assert paper_score("marine-hard", "medium-expert", "updet-m", "8m_vs_9m") == (9.5, 8.6)
    assert paper_score("marine-hard", "medium", "odis", "13m_vs_15m", "unseen") == (1.6, 1.6)
    # tab:mainresults2 (Marine-Easy), its odd std and its odd LaTeX
    assert paper_score("marine-easy", "expert", "hissd", "3m") == (99.5, 8.1)
    assert paper_score("marine-easy", "expert", "hissd", "12m") == (99.7, 1.1)
    assert paper_score("marine-easy", "medium-replay", "hissd", "6m") == (99.8, 0.3)
    # tab:mainresults3 (Stalker-Zealot), 4s6z included
    assert paper_score("stalker-zealot", "expert", "odis", "4s6z") == (88.3, 8.4)
    assert paper_score("stalker-zealot", "medium-replay", "updet-m", "4s5z") == (10.6, 19.7)
    # tab:mamujoco_results (returns), under the paper's and the registry's names
    assert paper_score("halfcheetah", "expert", "bc", "halfcheetah-complete") == (3188.16,
                                                                                   566.68)
    assert paper_score("halfcheetah", "expert", "hissd-mujoco", "halfcheetah-front-foot") == (
        4175.29, 338.96)
    assert paper_score("halfcheetah", "expert", "td3-bc", "halfcheetah-back-foot") == (
        paper_score("halfcheetah", "expert", "itd3-bc", "halfcheetah-back-foot")) == (
        4119.48, 61.0)  # fmt: skip
    # the paper's averages: tab:model-ablation1, app:addition_ablation, app:stalker_mean
    assert paper_score("marine-hard", "medium", "hissd-l2-loss", split="source") == (42.3, 21.8)
    assert paper_score("marine-hard", "expert", "hissd", split="unseen") == (61.2, 37.4)
    assert paper_score("marine-hard", "medium-replay", "hissd-half-negative",
                       split="unseen") == (48.1, 37.6)  # fmt: skip
    assert paper_score("marine-hard", "medium", "hissd-no-specific", split="unseen") == (
        37.6, 34.2)
    assert paper_score("stalker-zealot", "medium-expert", "bc-best", split="source") == (
        52.9, 17.9)
    assert paper_score("stalker-zealot", "medium-replay", "bc-best", split="unseen") == (
        13.6, 7.6)
    # app:compare_hygen
    assert paper_score("marine-hard", "medium", "hygen", "10m_vs_11m") == (47.2, 13.0)
    assert paper_score("marine-hard", "expert", "hygen", "13m_vs_15m") == (9.5, 5.0)


def test_sensitivity_tables_name_their_parameter_values_and_default():
    eps = "tab:epsilon_sensitity"
    assert cell(eps, value=0.7, task="12m")["mean"] == 87.5
    default = cell(eps, default=True, task="12m")
    assert (default["parameter"], default["value"], default["std"]) == ("epsilon", 0.9, 17.9)
    assert cell("tab:alpha_sensitity", value=5, task="8m_vs_9m")["std"] == 13.3
    beta = "tab:model_sensitity"
    assert cell(beta, value=1, task="7m_vs_8m")["mean"] == 40.6
    assert {c["value"] for c in paper_table(beta)["cells"] if c["default"]} == {0.05}
    values = {c["value"] for c in paper_table("tab:alpha_sensitity")["cells"]}
    assert values == {1, 5, 10, 20}


def test_descriptive_tables():
    data = "tab:smac_dataset"
    replay = cell(data, task="5m_vs_6m", quality="medium-replay")
    assert (replay["trajectories"], replay["average_return"]) == (32607, None)
    medium = cell(data, task="3s5z", quality="medium")
    assert (medium["average_return"], medium["average_win_rate"]) == (16.3126, 0.3114)
    assert cell(data, task="3m", quality="expert")["average_win_rate"] == 0.9910
    assert paper_table(data)["decimals"]["average_win_rate"] == 4
    front = cell("tab:mamujoco_dataset_return", task="halfcheetah-front-thigh")
    assert (front["trajectories"], front["average_return"]) == (100, 2011.00)
    decay = cell("tab:smac_hyperparameters", key="weight_decay")
    assert (decay["value"], decay["by_task_set"]) == (0.0001, {"stalker-zealot": 0.001})
    assert cell("tab:smac_hyperparameters", key="training_steps")["value"] == 30000
    assert cell("tab:smac_hyperparameters", key="optimizer")["value"] == "Adam"
    assert cell("tab:mamujoco_hyperparameters", key="training_steps")["value"] == 1000000
    assert cell("tab:mamujoco_hyperparameters", key="alpha")["printed"] == "10.0"
    assert cell("tab:mamujoco_hyperparameters", key="target_update_rate")["value"] == 0.005
    assert cell("tab:stalker-zealot", task="2s4z")["allies"] == {"stalker": 2, "zealot": 4}
    assert cell("tab:marine-hard", task="13m_vs_15m")["enemies"] == {"marine": 15}


def test_splits_and_tasks_agree_with_the_repository_task_sets():
    for label in COUNTS:
        table = paper_table(label)
        if not table["task_set"] or table["kind"] in ("average", "hyper-parameters"):
            continue
        task_set = get_task_set(table["task_set"])
        tasks = set()
        for c in table["cells"]:
            assert c["task"] in task_set.tasks, (label, c["task"])
            if "split" in c:
                assert (c["split"] == "source") == task_set.is_source(c["task"]), (label, c)
            tasks.add(c["task"])
        if label == "tab:stalker-zealot":  # the paper's task list has no 4s6z
            assert set(task_set.tasks) - tasks == {"4s6z"}
        elif label == "tab:mamujoco_dataset_return":  # source tasks only
            assert tasks == set(task_set.source)
        else:
            assert tasks == set(task_set.tasks), label
    smac = {t for name in ("marine-easy", "marine-hard", "stalker-zealot")
            for t in get_task_set(name).source}  # fmt: skip
    assert {c["task"] for c in paper_table("tab:smac_dataset")["cells"]} == smac
    assert any("4s6z" in note for note in paper_notes())


def test_averages_are_the_papers_where_printed_else_computed():
    averages = paper_averages("marine-hard", "expert", "unseen")
    assert averages["hissd"] == 61.2 and averages["bc-best"] == 46.8  # tab:model-ablation1
    assert averages["hissd-no-planning"] == 45.8 and averages["hissd-no-specific"] == 55.0
    # not printed: the mean of tab:mainresults's task means (and app:compare_hygen's)
    assert averages["updet-m"] == pytest.approx(138.5 / 9)
    assert averages["odis"] == pytest.approx(427.7 / 9)
    assert averages["hygen"] == pytest.approx(509.1 / 9)
    assert paper_score("marine-hard", "expert", "odis", split="unseen") is None
    assert "hygen" not in paper_averages("marine-hard", "medium-expert", "unseen")
    assert paper_averages("stalker-zealot", "expert", "unseen") == {
        "bc-best": 60.9, "updet-m": 13.8, "odis": 62.8, "hissd": 69.2}
    easy = paper_averages("marine-easy", "expert", "source")
    assert easy["hissd"] == pytest.approx((99.5 + 99.9 + 95.2) / 3)
    assert paper_score("marine-easy", "expert", "hissd", split="source") is None
    cheetah = paper_averages("halfcheetah", "expert", "unseen")
    assert cheetah["hissd"] == pytest.approx((3472.12 + 4175.29) / 2)
    assert paper_averages("halfcheetah", "medium", "unseen") == {}


def test_absent_numbers_are_none():
    assert paper_score("marine-easy", "expert", "hygen", "3m") is None
    assert paper_score("halfcheetah", "medium", "hissd", "halfcheetah-complete") is None
    assert paper_score("marine-hard", "expert", "hissd", "3m", split="unseen") is None
    assert paper_score("marine-hard", "expert", "hissd", "no-such-map") is None
    assert paper_score("marine-hard", "expert", "hissd-no-planning", "3m") is None


@pytest.mark.parametrize(("call", "field", "allowed"), [
    (lambda: paper_score("marine-medium", "expert", "hissd", "3m"), "task set", "marine-hard"),
    (lambda: paper_score("marine-hard", "high", "hissd", "3m"), "quality", "medium-replay"),
    (lambda: paper_score("marine-hard", "expert", "bc-t", "3m"), "method", "bc-best"),
    (lambda: paper_score("marine-hard", "expert", "hissd", split="target"), "split", "unseen"),
    (lambda: paper_averages("marine-hard", "expert", "test"), "split", "source"),
    (lambda: paper_table("tab:nope"), "table label", "tab:mainresults"),
])  # fmt: skip
def test_unknown_names_raise_one_line_naming_the_field_and_the_choices(call, field, allowed):
    with pytest.raises(HissdError) as error:
        call()
    message = str(error.value)
    assert "\n" not in message and f"unknown {field} " in message and allowed in message


def test_a_score_needs_a_task_or_a_split():
    with pytest.raises(HissdError, match="a task, a split"):
        paper_score("marine-hard", "expert", "hissd")


def test_a_table_is_a_copy():
    paper_table("tab:mainresults")["cells"].clear()
    assert len(paper_table("tab:mainresults")["cells"]) == 192


def test_computed_averages_are_apart_and_are_the_means_of_the_task_means():
    document = json.loads(
        resources.files("hissd.experiments").joinpath("paper_tables.json").read_text("utf-8"))
    computed = document["computed"]
    assert computed["not_from_the_paper"] is True and "NOT from the paper" in computed[
        "description"]
    assert len(computed["cells"]) == 146
    for row in computed["cells"]:
        keys = {k: v for k, v in row.items() if k not in ("table", "n_tasks", "mean")}
        means = [c["mean"] for c in paper_table(row["table"])["cells"]
                 if all(c.get(k) == v for k, v in keys.items())]  # fmt: skip
        assert len(means) == row["n_tasks"]
        assert abs(sum(means) / len(means) - row["mean"]) <= 0.005 + 1e-9, row
    for label in COUNTS:
        assert all("n_tasks" not in c for c in paper_table(label)["cells"]), label


def test_the_committed_file_is_what_the_generator_writes():
    if not TRANSCRIPTION.exists():
        pytest.skip(f"{TRANSCRIPTION} (the transcription of the paper's tables) is absent")
    spec = importlib.util.spec_from_file_location("paper_tables", ROOT / "scripts" /
                                                  "paper_tables.py")  # fmt: skip
    generator = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(generator)
    built = generator.build(TRANSCRIPTION.read_text(encoding="utf-8"))
    committed = resources.files("hissd.experiments").joinpath("paper_tables.json")
    assert built == json.loads(committed.read_text("utf-8")), (
        "rerun: python scripts/paper_tables.py PAPER-TABLES.md "
        "src/hissd/experiments/paper_tables.json")
