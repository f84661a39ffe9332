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
  and sampled, from the same report.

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
# marker name -> (the report, the keys of the Markdown in its JSON)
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
}


def markdown(report: Path, keys: tuple[str, ...]) -> str:
    """The Markdown at ``keys`` of a report's JSON."""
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
