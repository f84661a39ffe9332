"""Copy the tables that `hissd report` wrote from the committed run records into the
README and docs/results.md, each between its markers, so that both pages show what the
records give (tests/test_docs.py checks them character for character):

- `<!-- grid summary -->`: the SMAC grid's summary, `results/smac-grid/report.json`
  (`hissd report results/smac-grid`);
- `<!-- halfcheetah summary -->`: the HalfCheetah table at the small preset,
  `results/halfcheetah-small/report.json` (`hissd report results/halfcheetah-small`);
- `<!-- halfcheetah pipeline -->` and `<!-- halfcheetah pipeline settings -->`: the
  MaMuJoCo methods with and without the shared input pipeline, and each raw setting
  against its normalised default, `results/halfcheetah-pipeline/report.json`;
- `<!-- halfcheetah long -->`: the longer budget's runs beside the small preset's,
  `results/halfcheetah-long/report.json` (`hissd report results/halfcheetah-long
  --against results/halfcheetah-small`);
- `<!-- sampled play TASK_SET -->`: the grid's runs played greedy and with sampled
  actions beside their data, `results/sampled-play/TASK_SET/report.json` (`python -m
  hissd.experiments.sampled --out results/sampled-play/TASK_SET --report-only`);
- `<!-- sampled statistics TASK_SET -->`: the same runs' IQMs and P(HiSSD > it), greedy
  and sampled, from the same report;
- `<!-- halfcheetah long runs -->`: each long run as its own control (its first and last
  evaluation), from the runs' `evaluations.jsonl` in `results/halfcheetah-long/`.
- `<!-- halfcheetah width so far -->`: each width-256 run at its last evaluation (finished
  or under way) beside the width-128 runs at the same update and at their end.

    python scripts/fill_summaries.py

A block is filled where a page has its markers; a report without a page to fill is an
error, so a table is never regenerated and then silently left out.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAGES = (ROOT / "README.md", ROOT / "docs" / "results.md")
# the order the MaMuJoCo pages name the methods in, and their names there
METHOD_NAMES = {"bc": "BC", "td3-bc": "TD3-BC", "iql": "IQL", "hissd-mujoco": "HiSSD"}


def _average(evaluation: dict, tasks: tuple[str, ...]) -> float:
    """A logged evaluation's mean score (win rate or return) over ``tasks``."""
    from hissd.runs import score

    return sum(score(evaluation["tasks"][t]) for t in tasks) / len(tasks)


def _source_unseen(evaluations: list[dict], task_set) -> str:
    """``"SOURCE / UNSEEN"``: the mean over logged evaluations (often one) of their
    averages over each of the task set's two splits."""
    return " / ".join(
        f"{sum(_average(e, tasks) for e in evaluations) / len(evaluations):,.0f}"
        for tasks in (task_set.source, task_set.unseen))


def _evaluations(run: Path) -> list[dict]:
    """A run's logged evaluations (``hissd.runs.read_jsonl``: an in-progress copy's last
    line may have been cut while it was written)."""
    from hissd.runs import EVALUATIONS, read_jsonl

    return read_jsonl(run / EVALUATIONS)


def own_controls(results: Path) -> str:
    """Each finished run of ``results`` (``METHOD/TASK_SET/QUALITY/seedN``) as its own
    control: its source / unseen average at its first evaluation (a long run's first is
    at the small preset's last update, where it equals the small run's final one) and at
    its last, and the range of its source average over every evaluation between, from its
    ``evaluations.jsonl``."""
    from hissd.envs import get_task_set

    lines, steps = [], set()
    for method, name in METHOD_NAMES.items():
        for summary in sorted(results.glob(f"{method}/*/*/seed*/summary.json")):
            run = summary.parent
            task_set = get_task_set(json.loads(summary.read_text())["train_config"]["task_set"])
            evaluations = _evaluations(run)
            both = [_source_unseen([e], task_set) for e in (evaluations[0], evaluations[-1])]
            source = [_average(e, task_set.source) for e in evaluations]
            steps.add((evaluations[0]["step"], evaluations[-1]["step"]))
            lines.append(f"| {name}, {run.name.replace('seed', 'seed ')} | "
                         f"{both[0]} | {both[1]} | "
                         f"{min(source):,.0f}-{max(source):,.0f} |")  # fmt: skip
    if len(steps) != 1:  # one header for all: the runs must share their first and last
        raise ValueError(f"{results}: runs evaluated first and last at {sorted(steps)}")
    first, last = (f"{step:,} updates" for step in steps.pop())
    return "\n".join([f"| run | {first} | {last} | along the way (source) |",
                      "|---|---|---|---|", *lines]) + "\n"  # fmt: skip


def width_so_far(results: Path) -> str:
    """Each width-256 run of ``results/halfcheetah-long-wide`` (finished) or of
    ``results/in-progress/halfcheetah-long-wide`` (under way, its logs so far) at its last
    evaluation, beside every width-128 run of the same method in
    ``results/halfcheetah-long`` at the same update and at its own last, and the mean of
    the wide run's last five evaluations beside each narrow run's mean at the same five
    updates (one evaluation of one seed swings by hundreds; five in a row swing less):
    source / unseen averages from the runs' ``evaluations.jsonl``."""
    from hissd.envs import get_task_set

    def evaluations(run: Path) -> dict[int, dict]:
        return {e["step"]: e for e in _evaluations(run)}

    wide = {}  # a finished run's records win over its in-progress copy
    for root in (results / "in-progress/halfcheetah-long-wide", results / "halfcheetah-long-wide"):
        for log in root.glob("*/*/*/seed*/evaluations.jsonl"):
            wide[log.parent.relative_to(root)] = log.parent
    lines = []
    for method, name in METHOD_NAMES.items():
        for key in sorted(k for k in wide if k.parts[0] == method):
            run = wide[key]
            task_set = get_task_set(json.loads((run / "config.json").read_text())
                                    ["train_config"]["task_set"])  # fmt: skip
            curve = evaluations(run)
            step = max(curve)
            narrow = [evaluations(r) for r in
                      sorted((results / "halfcheetah-long" / key).parent.glob("seed*"))]
            at_step = "; ".join(_source_unseen([c[step]], task_set) for c in narrow if step in c)
            at_end = "; ".join(f"{_source_unseen([c[max(c)]], task_set)} ({max(c):,})"
                               for c in narrow)  # fmt: skip
            last_five = sorted(curve)[-5:]
            late = [_source_unseen([c[s] for s in last_five], task_set) for c in (curve, *narrow)
                    if all(s in c for s in last_five)]  # fmt: skip
            state = "finished" if (run / "summary.json").exists() else "under way"
            lines.append(f"| {name}, {key.name.replace('seed', 'seed ')} ({state}) | "
                         f"{step:,} | {_source_unseen([curve[step]], task_set)} | "
                         f"{at_step or '-'} | {at_end or '-'} | "
                         f"{late[0]} ({last_five[0]:,}-{last_five[-1]:,}) | "
                         f"{'; '.join(late[1:]) or '-'} |")  # fmt: skip
    return "\n".join([
        "| width-256 run | its last evaluation (updates) | width 256, source / unseen "
        "| width 128, each seed, at the same update "
        "| width 128, each seed, at its end (updates) "
        "| width 256, mean of its last five evaluations (updates) "
        "| width 128, each seed, mean at the same five |",
        "|---|---|---|---|---|---|---|", *lines]) + "\n"  # fmt: skip



# marker name -> (the report, the keys of the Markdown in its JSON, or a function
# of the path that makes it)
SUMMARIES = {
    "grid summary": (ROOT / "results/smac-grid/report.json", ("summary",)),
    "halfcheetah summary": (ROOT / "results/halfcheetah-small/report.json", ("summary",)),
    "halfcheetah pipeline": (ROOT / "results/halfcheetah-pipeline/report.json", ("summary",)),
    "halfcheetah pipeline settings": (ROOT / "results/halfcheetah-pipeline/report.json",
                                      ("halfcheetah/expert", "settings")),
    "halfcheetah long": (ROOT / "results/halfcheetah-long/report.json", ("summary",)),
    "sampled play marine-easy": (ROOT / "results/sampled-play/marine-easy/report.json",
                                 ("table",)),
    "sampled play marine-hard": (ROOT / "results/sampled-play/marine-hard/report.json",
                                 ("table",)),
    "sampled play stalker-zealot": (ROOT / "results/sampled-play/stalker-zealot/report.json",
                                    ("table",)),
    **{f"sampled statistics {name}": (ROOT / f"results/sampled-play/{name}/report.json",
                                      ("statistics_table",))
       for name in ("marine-easy", "marine-hard", "stalker-zealot")},
    # (a function of the directory, not a key of a report: made from the runs' own logs)
    "halfcheetah long runs": (ROOT / "results/halfcheetah-long", own_controls),
    "halfcheetah width so far": (ROOT / "results", width_so_far),
}

def markdown(report: Path, keys) -> str:
    """The Markdown at ``keys`` of a report's JSON (or ``keys(report)``, a function)."""
    if callable(keys):
        return keys(report)
    value = json.loads(report.read_text())
    for key in keys:
        value = value[key]
    return value


def block(name: str) -> re.Pattern:
    """A page's ``<!-- NAME -->`` line, the text after it (group 2) and ``<!-- /NAME -->``."""
    return re.compile(rf"(<!-- {name} -->\n)(.*?)(<!-- /{name} -->)", re.S)


def fill(text: str, pattern: re.Pattern, summary: str) -> str:
    """``text`` with the block of ``pattern`` holding ``summary`` (verbatim)."""
    return pattern.sub(lambda m: m.group(1) + "\n" + summary + "\n" + m.group(3), text)


def main() -> int:
    for name, (report, keys) in SUMMARIES.items():
        pattern = block(name)
        pages = [page for page in PAGES if pattern.search(page.read_text())]
        if not report.exists():
            if pages:
                print(f"{report.relative_to(ROOT)}: missing; run `hissd report "
                      f"{report.parent.relative_to(ROOT)}` first", file=sys.stderr)  # fmt: skip
                return 2
            continue
        if not pages:
            print(f"no page has a '<!-- {name} -->' block for {report.relative_to(ROOT)}",
                  file=sys.stderr)  # fmt: skip
            return 2
        summary = markdown(report, keys)
        for page in pages:
            page.write_text(fill(page.read_text(), pattern, summary))
            print(f"{name}: updated {page.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
