"""Copy the SMAC grid's summary table (results/smac-grid/report.json, written by `hissd
report results/smac-grid` from the committed run records) into the README and
docs/results.md, between their `<!-- grid summary -->` and `<!-- /grid summary -->`
markers, so that both pages show what the records give (tests/test_docs.py checks it).

    python scripts/grid_summary.py
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
REPORT = ROOT / "results" / "smac-grid" / "report.json"
PAGES = (ROOT / "README.md", ROOT / "docs" / "results.md")
BLOCK = re.compile(r"(<!-- grid summary -->\n).*?(<!-- /grid summary -->)", re.S)


def main() -> int:
    summary = json.loads(REPORT.read_text())["summary"]
    for page in PAGES:
        text = page.read_text()
        if not BLOCK.search(text):
            print(f"{page}: no '<!-- grid summary -->' block to fill", file=sys.stderr)
            return 2
        page.write_text(BLOCK.sub(lambda m: m.group(1) + "\n" + summary + "\n" + m.group(2),
                                  text))  # fmt: skip
        print(f"updated {page.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
