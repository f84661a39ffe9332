"""The docs pages' numbers against the committed records they quote."""

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BEHAVIOUR_PAGE = ROOT / "docs" / "behavior-policies.md"
AGREEMENTS = sorted((ROOT / "results" / "behavior-agreement").glob("*/*/agreement.md"))
CARDS = sorted((ROOT / "results" / "datasets-independent").glob("*.md"))


def _script(name: str):
    """``scripts/NAME.py`` as a module: the scripts that write the pages' generated parts,
    whose readers of the records serve the checks here too."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# scripts/write_behavior_docs.py writes the behaviour page's generated sections
GENERATOR = _script("write_behavior_docs")
matrix_rows, card_field = GENERATOR.matrix_rows, GENERATOR.card_field
# scripts/fill_summaries.py fills the report-made tables of the README and results page
SUMMARIES = _script("fill_summaries")


def test_the_behaviour_page_is_what_its_generator_writes_from_the_records():
    """The generated sections (the independent family's status and datasets, the agreement
    matrices) are current: rerun ``python scripts/write_behavior_docs.py`` otherwise."""
    text = BEHAVIOUR_PAGE.read_text()
    assert GENERATOR.render(text) == text


@pytest.mark.parametrize("path", AGREEMENTS, ids=[f"{p.parent.parent.name}/{p.parent.name}"
                                                  for p in AGREEMENTS])  # fmt: skip
def test_every_agreement_matrix_is_quoted_as_committed(path):
    page = BEHAVIOUR_PAGE.read_text()
    assert f"`{path.parent.parent.name}` family, {path.parent.name}" in page
    for row in matrix_rows(path.read_text()):
        assert row in page, f"{path}: {row!r} is not in {BEHAVIOUR_PAGE.name}"


@pytest.mark.parametrize("path", CARDS, ids=[p.stem for p in CARDS])
def test_every_independent_dataset_card_is_quoted_with_its_win_rate(path):
    card = path.read_text()
    task, quality = card_field(card, "Task"), card_field(card, "Quality")
    # the generator's reader gives "-" for a field the card lacks
    fields = [card_field(card, name) for name in ("Task", "Quality", "Trajectories", "Win rate")]
    assert "-" not in fields, (path, fields)
    assert card_field(card, "Behaviour family") == "independent"
    assert card_field(card, "Won labels vs final states").endswith("(all agree)")
    row = f"| {task} | {quality} | {card_field(card, 'Trajectories')} | " \
          f"{card_field(card, 'Win rate')} |"
    assert row in BEHAVIOUR_PAGE.read_text(), row


README = ROOT / "README.md"
HEADLINE_SOURCES = {  # README column -> (results directory, method)
    "HiSSD": ("small-marine-hard-independent", "hissd"),
    "BC-t": ("small-marine-hard-independent", "bc-t"),
    "ODIS": ("small-marine-hard-independent", "odis"),
    "HiSSD, shared": ("small-marine-hard-{quality}", "hissd"),
    "BC-t, shared": ("small-marine-hard-{quality}", "bc-t"),
}


def test_the_readme_headline_table_is_the_committed_reports():
    """Every number of the README's Marine-Hard headline table is the mean ± std of its
    committed report (`hissd report` of the directory named above the table), and the
    paper's columns are the paper's (hissd.experiments.paper)."""
    import json

    from hissd.experiments.paper import paper_averages

    lines = README.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| data | tasks | HiSSD |"))
    header = [c.strip() for c in lines[start].strip("|").split("|")]
    table = []
    for line in lines[start + 2:]:
        if not line.startswith("| "):
            break
        table.append(line)
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in table]
    assert len(rows) == 4
    for row in rows:
        quality, split = row[0], row[1]
        for column, cell in zip(header[2:], row[2:], strict=True):
            if column.startswith("paper: "):
                method = {"HiSSD": "hissd", "BC-best": "bc-best"}[column.removeprefix("paper: ")]
                assert float(cell) == paper_averages("marine-hard", quality, split)[method]
                continue
            directory, method = HEADLINE_SOURCES[column]
            report = json.loads((ROOT / "results" / directory.format(quality=quality)
                                 / "report.json").read_text())  # fmt: skip
            mean, std, _ = report[f"marine-hard/{quality}"]["final"][method][split]
            assert cell == f"{mean:.1f} ± {std:.1f}", (quality, split, column, cell)


RESULTS_PAGE = ROOT / "docs" / "results.md"
METHOD_NAMES = {"HiSSD": "hissd", "BC-t": "bc-t", "ODIS": "odis"}


def test_the_independent_data_table_of_the_results_page_is_the_committed_reports():
    """docs/results.md's table of the Marine-Hard comparison on the independent data:
    means, IQMs and probabilities from `results/small-marine-hard-independent/report.json`,
    the shared family's columns from `results/small-marine-hard-{quality}/report.json`."""
    import json

    text = RESULTS_PAGE.read_text()
    section = text.split("## Results at the small preset (Marine-Hard, independent data")[1]
    rows = [[c.strip().strip("*") for c in line.strip("|").split("|")]
            for line in section.splitlines()
            if line.startswith(("| expert |", "| medium |"))]  # fmt: skip
    assert len(rows) == 6
    independent = json.loads((ROOT / "results/small-marine-hard-independent/report.json")
                             .read_text())  # fmt: skip

    def pm(value):
        return f"{value[0]:.1f} ± {value[1]:.1f}"

    def interval(value, scale=1.0):
        point, low, high = (f"{scale * v:.{1 if scale > 1 else 2}f}" for v in value)
        return f"{point} [{low}, {high}]"

    for quality, name, source, unseen, iqm, over, shared, _paper in rows:
        method = METHOD_NAMES[name]
        cell = independent[f"marine-hard/{quality}"]
        assert pm(cell["final"][method]["source"]) == source, (quality, name)
        assert pm(cell["final"][method]["unseen"]) == unseen, (quality, name)
        assert interval(cell["statistics"]["unseen"]["iqm"][method], 100) == iqm
        if method != "hissd":
            assert interval(cell["statistics"]["unseen"]["hissd_over"][method]) == over
        other = json.loads((ROOT / f"results/small-marine-hard-{quality}/report.json")
                           .read_text())[f"marine-hard/{quality}"]["final"][method]  # fmt: skip
        assert shared == f"{other['source'][0]:.1f} / {other['unseen'][0]:.1f}"


def test_the_readme_states_how_many_tests_the_suite_holds():
    """The README's "N tests" is the number the README's own command collects."""
    from conftest import WHOLE_SUITE

    if WHOLE_SUITE["tests"] is None:
        pytest.skip("only a run of the whole suite knows its size")
    stated = re.search(r"\(`\.ci/run`\): (\d+) tests", README.read_text())
    assert stated, "README: no '(`.ci/run`): N tests' sentence"
    assert int(stated.group(1)) == WHOLE_SUITE["tests"]


def test_the_grid_summary_is_on_the_readme_and_the_results_page():
    for page in (README, RESULTS_PAGE):
        assert "<!-- grid summary -->" in page.read_text(), page.name


@pytest.mark.parametrize("name", sorted(SUMMARIES.SUMMARIES))
def test_every_summary_block_is_the_committed_reports(name):
    """Each summary table on the README and docs/results.md (between its markers, filled by
    `python scripts/fill_summaries.py`) is, character for character, the summary that
    `hissd report` wrote from the committed run records."""
    pattern = SUMMARIES.block(name)
    pages = [page for page in (README, RESULTS_PAGE) if pattern.search(page.read_text())]
    if not pages:
        pytest.skip(f"no page shows the {name} yet")
    summary = SUMMARIES.markdown(*SUMMARIES.SUMMARIES[name])
    assert summary.count("\n") > 2
    for page in pages:
        shown = pattern.search(page.read_text())
        assert shown is not None and shown.group(2).strip() == summary.strip(), page.name


PERFORMANCE_PAGE = ROOT / "docs" / "performance.md"


def test_the_benchmark_table_names_every_script_and_recorded_file_and_no_other():
    """docs/performance.md's table of benchmarks is the benchmarks/ directory: every
    script and every recorded result is in it, and every file it names exists."""
    table = PERFORMANCE_PAGE.read_text().split("## The benchmarks", 1)[1].split("\n## ", 1)[0]
    named = set(re.findall(r"`([\w.]+\.(?:py|md))`", table))
    scripts = {p.name for p in (ROOT / "benchmarks").glob("*.py")}
    recorded = {p.name for p in (ROOT / "benchmarks" / "results").glob("*.md")}
    assert scripts - named == set(), "benchmark scripts missing from the table"
    assert recorded - named == set(), "recorded results missing from the table"
    assert {n for n in named if n not in scripts | recorded} == set(), "named but absent"


# reports whose data has committed cards: the pages read "did it pass its data" off them
DATA_CARDED = {"smac-grid": "datasets-independent", "halfcheetah-small": "halfcheetah-datasets",
               "halfcheetah-long": "halfcheetah-datasets",
               "halfcheetah-pipeline": "halfcheetah-datasets"}


@pytest.mark.parametrize("name", sorted(DATA_CARDED))
def test_committed_reports_set_every_source_task_beside_its_data(name):
    """The results page quotes the data's own score beside the methods': the committed
    report was written with `--data-cards results/<cards>`, and every cell's source tasks
    found their cards."""
    import json

    from hissd.envs import get_task_set

    report = json.loads((ROOT / "results" / name / "report.json").read_text())
    cells = {k: v for k, v in report.items() if "/" in k}
    assert cells
    for cell, entry in cells.items():
        source = get_task_set(cell.split("/")[0]).source
        assert set(entry.get("data_scores") or {}) == set(source), (
            f"results/{name}: {cell} lacks its data's scores; run scripts/write_reports.sh "
            f"(its `hissd report` passes --data-cards results/{DATA_CARDED[name]})")
