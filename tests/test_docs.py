"""The docs pages' numbers against the committed records they quote."""

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BEHAVIOUR_PAGE = ROOT / "docs" / "behavior-policies.md"
AGREEMENTS = sorted((ROOT / "results" / "behavior-agreement").glob("*/*/agreement.md"))
CARDS = sorted((ROOT / "results" / "datasets-independent").glob("*.md"))


def matrix_rows(markdown: str) -> list[str]:
    """The agreement matrix's rows (header included) of an ``agreement.md``."""
    lines = markdown.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| policy A \\ data B"))
    rows = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        rows.append(line)
    return rows


def test_the_behaviour_page_is_what_its_generator_writes_from_the_records():
    """The generated sections (the independent family's status and datasets, the agreement
    matrices) are current: rerun ``python scripts/write_behavior_docs.py`` otherwise."""
    spec = importlib.util.spec_from_file_location(
        "write_behavior_docs", ROOT / "scripts" / "write_behavior_docs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    text = BEHAVIOUR_PAGE.read_text()
    assert module.render(text) == text


@pytest.mark.parametrize("path", AGREEMENTS, ids=[f"{p.parent.parent.name}/{p.parent.name}"
                                                  for p in AGREEMENTS])  # fmt: skip
def test_every_agreement_matrix_is_quoted_as_committed(path):
    page = BEHAVIOUR_PAGE.read_text()
    assert f"`{path.parent.parent.name}` family, {path.parent.name}" in page
    for row in matrix_rows(path.read_text()):
        assert row in page, f"{path}: {row!r} is not in {BEHAVIOUR_PAGE.name}"


def card_field(card: str, name: str) -> str:
    match = re.search(rf"^\| {re.escape(name)} \| (.*) \|$", card, re.M)
    assert match, name
    return match.group(1)


@pytest.mark.parametrize("path", CARDS, ids=[p.stem for p in CARDS])
def test_every_independent_dataset_card_is_quoted_with_its_win_rate(path):
    card = path.read_text()
    task, quality = card_field(card, "Task"), card_field(card, "Quality")
    assert card_field(card, "Behaviour family") == "independent"
    assert card_field(card, "Won labels vs final states").endswith("(all agree)")
    row = f"| {task} | {quality} | {card_field(card, 'Trajectories')} | " \
          f"{card_field(card, 'Win rate')} |"
    assert row in BEHAVIOUR_PAGE.read_text(), row
