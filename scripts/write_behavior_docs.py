"""Rewrite the generated sections of docs/behavior-policies.md from the committed records:
the independent family's status (src/hissd/behavior_policies/independent/*/behavior.json
and the dataset cards in results/datasets-independent/) and the agreement matrices
(results/behavior-agreement/FAMILY/TASK_SET/agreement.{md,json}). tests/test_docs.py
checks the page against the same records.
    python scripts/write_behavior_docs.py
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from hissd.behavior.policies import EXPERT_TARGETS as TARGETS
from hissd.data.episodes import QUALITIES

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "behavior-policies.md"
POLICIES = ROOT / "src" / "hissd" / "behavior_policies"
CARDS = ROOT / "results" / "datasets-independent"
AGREEMENTS = ROOT / "results" / "behavior-agreement"
SOURCE_MAPS = ("3m", "5m", "10m", "5m_vs_6m", "9m_vs_10m", "2s3z", "2s4z", "3s5z")  # page order


def card_field(card: str, name: str) -> str:
    match = re.search(rf"^\| {re.escape(name)} \| (.*) \|$", card, re.M)
    return match.group(1) if match else "-"


def matrix_rows(markdown: str) -> list[str]:
    lines = markdown.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| policy A \\ data B"))
    rows = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        rows.append(line)
    return rows


def status() -> list[str]:
    lines = [
        "| map | learner | initialisation | expert: env steps, run wall min | expert "
        "re-evaluated | expert data (target) | medium data (of expert) | medium: env steps |",
        "|---|---|---|---|---|---|---|---|",
    ]
    missing = []
    for name in SOURCE_MAPS:
        path = POLICIES / "independent" / name / "behavior.json"
        if not path.exists():
            missing.append(name)
            continue
        meta = json.loads(path.read_text())
        expert = meta["initialisation"]["expert"][-1]
        medium = meta["initialisation"]["medium"][-1]
        rate = meta.get("selection", {}).get("chosen", {}).get(
            "reevaluated_win_rate", meta["expert"]["sampled_win_rate"])
        actor = json.loads((path.parent / "expert.json").read_text())
        central = " (centralised)" if actor.get("centralised") else ""
        cards = {q: (CARDS / f"{name}-{q}.md") for q in QUALITIES}
        win = {q: card_field(p.read_text(), "Win rate") if p.exists() else "not collected"
               for q, p in cards.items()}  # fmt: skip
        ratio = (f" ({float(win['medium']) / float(win['expert']):.2f})"
                 if win["medium"][0].isdigit() and win["expert"][0].isdigit() else "")
        same = "" if medium["run"] == expert["run"] else f", run {medium['run']}"
        wall = meta["run"]["wall_s"] / 60
        lines.append(
            f"| {name} | {meta.get('learner', 'MAPPO (episode batches)')}{central} | from scratch "
            f"({expert['run']}) | {expert['env_steps'] / 1e6:.2f} M, {wall:.0f} "
            f"| {rate:.3f} | {win['expert']} ({TARGETS[name]:.2f}) | {win['medium']}{ratio} "
            f"| {medium['env_steps'] / 1e6:.2f} M{same} |"
        )
    lines += ["", "Datasets (2000 episodes each, seed 0; medium-expert their union; "
              "medium-replay the run's kept sampled episodes up to the medium, subsampled; "
              "cards in `results/datasets-independent/`):", "",
              "| map | quality | episodes | win rate | return | won labels vs final states "
              "| sha256 |", "|---|---|---|---|---|---|---|"]
    cards = [CARDS / f"{m}-{q}.md" for m in SOURCE_MAPS for q in QUALITIES]
    for card_path in (c for c in cards if c.exists()):
        card = card_path.read_text()
        lines.append(
            f"| {card_field(card, 'Task')} | {card_field(card, 'Quality')} "
            f"| {card_field(card, 'Trajectories')} | {card_field(card, 'Win rate')} "
            f"| {card_field(card, 'Average return')} "
            f"| {card_field(card, 'Won labels vs final states')} "
            f"| {card_field(card, 'Checksum (sha256)')[:18]}…` |"
        )
    if missing:
        runs = "its run is" if len(missing) == 1 else "their runs are"
        lines += ["", f"Not yet in the family: {', '.join(missing)} ({runs} under way; the "
                  "session notes say where it stands)."]
    return lines


def agreements() -> list[str]:
    lines = []
    for set_name in ("marine-easy", "marine-hard", "stalker-zealot"):
        for family in ("independent", "shared"):
            path = AGREEMENTS / family / set_name / "agreement.md"
            if not path.exists():
                continue
            record = json.loads(path.with_suffix(".json").read_text())
            living = ", ".join(f"{b} {record['living_agent_steps'][b]:,}" for b in record["maps"])
            lines += [f"### `{family}` family, {set_name}", "", *matrix_rows(path.read_text()),
                      "", f"Living agent-steps of the data: {living}.", ""]
    return lines


def replace(text: str, name: str, lines: list[str]) -> str:
    begin, end = f"<!-- {name}: begin", f"<!-- {name}: end -->"
    block = f"{begin} (written by scripts/write_behavior_docs.py) -->\n" + "\n".join(lines) \
        + f"\n{end}"
    if begin not in text:
        raise SystemExit(f"{PAGE}: no '{begin}' marker")
    start, stop = text.index(begin), text.index(end) + len(end)
    return text[:start] + block + text[stop:]


def render(text: str) -> str:
    """``text`` (the page) with its generated sections written from the records."""
    return replace(replace(text, "independent", status()), "agreement", agreements())


def main() -> None:
    PAGE.write_text(render(PAGE.read_text()))


if __name__ == "__main__":
    main()
