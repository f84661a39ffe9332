"""Where the test suite's time goes: per test file, wall seconds in the test process and
how much of it JAX spent tracing, lowering to MLIR and compiling with XLA.

    python benchmarks/suite_profile.py --run                 # the README's test command
    python benchmarks/suite_profile.py --from DIR            # summarise an earlier run

``--run`` runs ``pytest -n 2 -q`` with ``HISSD_TEST_PROFILE`` set (tests/conftest.py: each
xdist worker logs, per test, its wall time and the union of JAX's trace, lowering and
compile spans in that process); work done in subprocesses (the sweep and demo tests'
``hissd train`` runs) shows as "other". Writes a Markdown table (``--out``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

PHASES = ("trace", "lower", "compile")


def read_profile(directory: Path) -> list[dict]:
    rows = []
    for path in sorted(directory.glob("*.jsonl")):
        worker = path.stem
        rows += [{**json.loads(line), "worker": worker} for line in path.read_text().splitlines()
                 if line.strip()]  # fmt: skip
    if not rows:
        raise SystemExit(f"{directory}: no profile records (*.jsonl)")
    return rows


def summarise(rows: list[dict], top: int = 25) -> str:
    by_file: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    for row in rows:
        entry = by_file[row["test"].split("::")[0]]
        entry["tests"] += 1
        for field in ("wall", *PHASES):
            entry[field] += row[field]
    total = {field: sum(e[field] for e in by_file.values()) for field in ("wall", *PHASES)}
    lines = ["| test file | tests | wall s | trace s | lower s | compile s | other s |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip

    def line(name: str, e: dict) -> str:
        other = e["wall"] - sum(e[p] for p in PHASES)
        return (f"| {name} | {int(e.get('tests', 0)) or ''} | {e['wall']:.0f} | "
                f"{e['trace']:.0f} | {e['lower']:.0f} | {e['compile']:.0f} | {other:.0f} |")

    ranked = sorted(by_file.items(), key=lambda kv: -kv[1]["wall"])
    lines += [line(name, e) for name, e in ranked[:top]]
    rest = ranked[top:]
    if rest:
        lines.append(line(f"{len(rest)} other files", {
            "tests": sum(e["tests"] for _, e in rest),
            **{f: sum(e[f] for _, e in rest) for f in ("wall", *PHASES)}}))  # fmt: skip
    lines.append(line("**all**", {"tests": len(rows), **total}))
    share = {p: total[p] / total["wall"] for p in PHASES}
    slowest = sorted(rows, key=lambda r: -r["wall"])[:10]
    lines += ["", "Of the tests' wall seconds summed over the workers: "
              f"trace {share['trace']:.0%}, lower {share['lower']:.0%}, "
              f"compile {share['compile']:.0%}.", "",
              "| slowest tests | wall s | trace s | lower s | compile s |",
              "|---|---|---|---|---|"]  # fmt: skip
    lines += [f"| {r['test']} | {r['wall']:.0f} | {r['trace']:.0f} | {r['lower']:.0f} | "
              f"{r['compile']:.0f} |" for r in slowest]  # fmt: skip
    return "\n".join(lines + worker_balance(rows))


def worker_balance(rows: list[dict]) -> list[str]:
    """Per worker: its tests' seconds, when it finished and how long it then sat idle while
    another still ran (the tail a better order would save); records without ``end`` (an
    older profile) give nothing."""
    if not all("end" in r for r in rows):
        return []
    start = min(r["end"] - r["wall"] for r in rows)
    finish = max(r["end"] for r in rows)
    lines = ["", "| worker | tests | busy s | finished at s | idle at the end s | its last test |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for worker in sorted({r["worker"] for r in rows}):
        own = sorted((r for r in rows if r["worker"] == worker), key=lambda r: r["end"])
        lines.append(f"| {worker} | {len(own)} | {sum(r['wall'] for r in own):.0f} | "
                     f"{own[-1]['end'] - start:.0f} | {finish - own[-1]['end']:.0f} | "
                     f"{own[-1]['test']} ({own[-1]['wall']:.0f} s) |")  # fmt: skip
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--run", action="store_true", help="run the suite with profiling")
    source.add_argument("--from", dest="directory", help="a profile directory of a run")
    parser.add_argument("--out", help="write the Markdown here")
    args = parser.parse_args()
    header = ""
    if args.run:
        directory = Path(tempfile.mkdtemp(prefix="hissd-suite-profile-"))
        started = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "pytest", "-n", "2", "-q"],
                              env={**os.environ, "HISSD_TEST_PROFILE": str(directory)})  # fmt: skip
        header = (f"pytest -n 2 -q: exit {done.returncode}, {time.perf_counter() - started:.0f} s "
                  f"wall; machine {platform.machine()}, {os.cpu_count()} cpus\n\n")  # fmt: skip
    else:
        directory = Path(args.directory)
    text = header + summarise(read_profile(directory))
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
