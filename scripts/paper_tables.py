"""Write ``src/hissd/experiments/paper_tables.json``, every numeric table of the HiSSD paper
(ICLR 2025) as records, from PAPER-TABLES.md, a Markdown transcription of the paper's LaTeX
tables (a section per table, headed with its LaTeX label and source lines):

    python scripts/paper_tables.py PAPER-TABLES.md src/hissd/experiments/paper_tables.json

Names become the project's (task sets, qualities, methods, HalfCheetah tasks); numbers stay
as printed. The transcription's ``average (computed, N tasks)`` rows are not the paper's:
they go to the file's ``computed`` key, apart from the tables, after a check that they are
the mean of the task means. The transcription's notes, and what this script finds when it
holds the tables against the repository's task sets (:func:`hissd.envs.get_task_set`), go
to ``notes``. Any header, name or number it does not recognise stops it with the line.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from statistics import fmean
from typing import Any

from hissd.envs import get_task_set

QUALITIES = ("expert", "medium", "medium-expert", "medium-replay")
SPLITS = ("source", "unseen")
# the paper's column headings -> the project's method names (hissd.methods.METHODS where
# it has them; "itd3-bc" keeps the heading, the registry's method is "td3-bc")
METHODS = {
    "BC-best": "bc-best", "UPDeT-m": "updet-m", "ODIS": "odis", "HiSSD": "hissd",
    "BC": "bc", "IQL": "iql", "ITD3-BC": "itd3-bc", "HyGen": "hygen",
    "w/o Planning": "hissd-no-planning", "w/o Predicting": "hissd-no-prediction",
    "Half-Negative": "hissd-half-negative", "L2-Loss": "hissd-l2-loss",
    "w/o Specific": "hissd-no-specific",
}  # fmt: skip
# the Greek letters of the paper's parameters (named, not typed: they look like Latin ones)
EPSILON = "\N{GREEK SMALL LETTER EPSILON}"
ALPHA = "\N{GREEK SMALL LETTER ALPHA}"
BETA = "\N{GREEK SMALL LETTER BETA}"
GAMMA = "\N{GREEK SMALL LETTER GAMMA}"
DASH = "\N{EN DASH}"  # the transcription's ranges of source lines ("405", DASH, "459")
PARAMETERS = {EPSILON: "epsilon", ALPHA: "alpha", BETA: "beta"}
HYPER_PARAMETERS = {
    "Hidden layer dimension": "hidden_dim", "Hidden units in MLP": "mlp_hidden",
    "Attention dimension": "attention_dim", "Skill dimension per token": "skill_dim",
    f"Discount factor {GAMMA}": "gamma", ALPHA: "alpha", BETA: "beta", EPSILON: "epsilon",
    "Trajectories per batch": "batch_trajectories", "Batch size": "batch_size",
    "Training steps": "training_steps", "Optimizer": "optimizer",
    "Learning rate": "learning_rate", "Weight decay": "weight_decay",
    "Target update rate": "target_update_rate",
}  # fmt: skip
DATASET_COLUMNS = {
    "Task": "task", "Quality": "quality", "Trajectories": "trajectories",
    "Average return": "average_return", "Average win rate": "average_win_rate",
}  # fmt: skip
WIN_RATE = "test win rate (%), mean ± std over seeds"
AVERAGE_WIN_RATE = "test win rate (%) averaged over the split's tasks, mean ± std"
RETURN = "average episode return, mean ± std over seeds"
# The paper names no quality for its HalfCheetah data (early-stopped HAPPO experts); the
# project compares them with its expert data, so they are filed under "expert".
HALFCHEETAH = {"quality": "expert"}
SENSITIVITY = {"quality": "expert", "method": "hissd"}
# what each labelled table is: how to read its rows, its task set, and the fields its
# title fixes for every cell
SPECS: dict[str, dict[str, Any]] = {
    "tab:mainresults": {"kind": "per-task", "task_set": "marine-hard", "metric": WIN_RATE},
    "tab:mamujoco_results": {"kind": "per-task", "task_set": "halfcheetah", "metric": RETURN,
                             "fixed": HALFCHEETAH},
    "tab:model-ablation1": {"kind": "average", "task_set": "marine-hard",
                            "metric": AVERAGE_WIN_RATE},
    "tab:marine-easy": {"kind": "task-list", "task_set": "marine-easy"},
    "tab:marine-hard": {"kind": "task-list", "task_set": "marine-hard"},
    "tab:stalker-zealot": {"kind": "task-list", "task_set": "stalker-zealot"},
    "tab:smac_dataset": {"kind": "dataset", "task_set": None},
    "tab:mamujoco_dataset_return": {"kind": "dataset", "task_set": "halfcheetah",
                                    "fixed": HALFCHEETAH},
    "tab:smac_hyperparameters": {"kind": "hyper-parameters", "task_set": None},
    "tab:mamujoco_hyperparameters": {"kind": "hyper-parameters", "task_set": "halfcheetah"},
    "tab:mainresults2": {"kind": "per-task", "task_set": "marine-easy", "metric": WIN_RATE},
    "tab:mainresults3": {"kind": "per-task", "task_set": "stalker-zealot", "metric": WIN_RATE},
    "app:stalker_mean": {"kind": "average", "task_set": "stalker-zealot",
                         "metric": AVERAGE_WIN_RATE},
    "tab:epsilon_sensitity": {"kind": "sensitivity", "task_set": "marine-hard",
                              "metric": WIN_RATE, "fixed": SENSITIVITY},
    "tab:alpha_sensitity": {"kind": "sensitivity", "task_set": "marine-hard",
                            "metric": WIN_RATE, "fixed": SENSITIVITY},
    "tab:model_sensitity": {"kind": "sensitivity", "task_set": "marine-hard",
                            "metric": WIN_RATE, "fixed": SENSITIVITY},
    "app:compare_hygen": {"kind": "per-task", "task_set": "marine-hard", "metric": WIN_RATE},
    "app:addition_ablation": {"kind": "average", "task_set": "marine-hard",
                              "metric": AVERAGE_WIN_RATE},
}
RESULT_KINDS = ("per-task", "average", "sensitivity")
# the order of a record's fields in the file (a reader scans them left to right)
FIELD_ORDER = ("table", "task_set", "quality", "method", "parameter", "value", "default",
               "task", "split", "n_tasks", "mean", "std")  # fmt: skip

SECTION = re.compile(rf"^## (\d+)\. (.+?) — `([^`]+)` — source lines (\d+){DASH}(\d+)$", re.M)
PART = re.compile(rf"^#### (.+?) \(source lines (\d+){DASH}(\d+)\)$")
INDEX_ROW = re.compile(rf"^\| (\d+) \| (.+?) \| `([^`]+)` \| (\d+){DASH}(\d+) \| (.+) \|$",
                       re.M)
TOTALS = re.compile(r"^In all: (\d+) mean ± std cells in the result tables \((\d+) numbers\) "
                    r"plus (\d+) other numbers", re.M)  # fmt: skip
NUMBER = re.compile(r"-?\d+(?:\.\d+)?")
CELL = re.compile(rf"({NUMBER.pattern}) ± ({NUMBER.pattern})")
COMPUTED = re.compile(r"average \(computed, (\d+) tasks\)")
QUALITY_COLUMN = re.compile(r"(Expert|Medium|Medium-Expert|Medium-Replay): (.+)")
PARAMETER_COLUMN = re.compile(rf"([{EPSILON}{ALPHA}{BETA}]) = (\S+)( \(default\))?")
UNITS = re.compile(r"(\d+) ([A-Z][a-z]+?)s?")
OVERRIDE = re.compile(r"(\S+) in (.+)")


def fail(where: str, what: str) -> None:
    raise SystemExit(f"PAPER-TABLES.md: {where}: {what}")


def number(text: str, where: str) -> int | float:
    """A printed number: an int when printed without a point (``30000``), else a float."""
    if not NUMBER.fullmatch(text):
        fail(where, f"not a number: {text!r}")
    return float(text) if "." in text else int(text)


def decimals(text: str) -> int:
    return len(text.partition(".")[2])


def quality(text: str, where: str) -> str:
    name = text.lower()
    if name not in QUALITIES:
        fail(where, f"unknown quality {text!r}")
    return name


def method(text: str, where: str) -> str:
    if text not in METHODS:
        fail(where, f"unknown method heading {text!r}")
    return METHODS[text]


def task_name(text: str, task_set: str | None) -> str:
    """The project's name of a task: HalfCheetah's "back thigh" is "halfcheetah-back-thigh"
    (:mod:`hissd.mamujoco.env`); SMAC map names are already the transcription's."""
    if task_set == "halfcheetah":
        return "halfcheetah-" + text.replace(" ", "-")
    return text


def ordered(record: dict[str, Any]) -> dict[str, Any]:
    rank = {name: k for k, name in enumerate(FIELD_ORDER)}
    return dict(sorted(record.items(), key=lambda item: rank.get(item[0], len(rank))))


def markdown_tables(lines: list[str]) -> list[tuple[dict | None, list[list[str]]]]:
    """The Markdown tables among ``lines``, each with the ``####`` part heading above it (or
    None) and its rows as lists of cells, the header row first (the ``|---|`` rule dropped)."""
    tables: list[tuple[dict | None, list[list[str]]]] = []
    part = None
    rows: list[list[str]] = []
    for line in [*lines, ""]:
        if line.startswith("|"):
            cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
            if not all(set(cell) <= {"-"} for cell in cells):
                rows.append(cells)
            continue
        if rows:
            tables.append((part, rows))
            rows, part = [], None
        match = PART.match(line)
        if match:
            part = {"title": match[1], "source_lines": [int(match[2]), int(match[3])]}
    return tables


def result_column(heading: str, where: str) -> dict[str, Any]:
    """The fields a column heading of a per-task table fixes: quality and method, a
    sensitivity table's parameter value, or (MaMuJoCo) the method alone."""
    match = QUALITY_COLUMN.fullmatch(heading)
    if match:
        return {"quality": quality(match[1], where), "method": method(match[2], where)}
    match = PARAMETER_COLUMN.fullmatch(heading)
    if match:
        return {"parameter": PARAMETERS[match[1]], "value": number(match[2], where),
                "default": bool(match[3])}  # fmt: skip
    return {"method": method(heading, where)}


class Table:
    """One labelled table being read: its cells, its computed rows, the printed decimals."""

    def __init__(self, label: str, spec: dict[str, Any]):
        self.label = label
        self.spec = spec
        self.cells: list[dict[str, Any]] = []
        self.computed: list[dict[str, Any]] = []
        self.decimals: dict[str, set[int]] = {}

    def base(self) -> dict[str, Any]:
        fixed = {"task_set": self.spec["task_set"]} if self.spec["task_set"] else {}
        return {**fixed, **self.spec.get("fixed", {})}

    def measured(self, field: str, text: str, where: str) -> int | float:
        self.decimals.setdefault(field, set()).add(decimals(text))
        return number(text, where)

    def mean_std(self, text: str, where: str) -> dict[str, int | float]:
        match = CELL.fullmatch(text)
        if not match:
            fail(where, f"not 'mean ± std': {text!r}")
        return {"mean": self.measured("mean", match[1], where),
                "std": self.measured("std", match[2], where)}  # fmt: skip

    def read(self, rows: list[list[str]], where: str) -> None:
        header, *body = rows
        getattr(self, "read_" + self.spec["kind"].replace("-", "_"))(header, body, where)

    def read_per_task(self, header: list[str], body: list[list[str]], where: str) -> None:
        if header[:2] != ["Split", "Task"]:
            fail(where, f"expected Split | Task columns, found {header[:2]}")
        columns = [result_column(h, where) for h in header[2:]]
        for split, task, *values in body:
            at = f"{where}, row {task!r}"
            if split not in SPLITS:
                fail(at, f"unknown split {split!r}")
            computed = COMPUTED.fullmatch(task)
            for column, text in zip(columns, values, strict=True):
                if computed:  # the transcription's, not the paper's
                    self.computed.append(ordered({
                        "table": self.label, **self.base(), **column, "split": split,
                        "n_tasks": int(computed[1]), "mean": number(text, at)}))  # fmt: skip
                else:
                    self.cells.append(ordered({
                        **self.base(), **column, "task": task_name(task, self.spec["task_set"]),
                        "split": split, **self.mean_std(text, at)}))  # fmt: skip

    read_sensitivity = read_per_task

    def read_average(self, header: list[str], body: list[list[str]], where: str) -> None:
        if header[:2] != ["Split", "Data quality"]:
            fail(where, f"expected Split | Data quality columns, found {header[:2]}")
        methods = [method(h, where) for h in header[2:]]
        for split, printed_quality, *values in body:
            at = f"{where}, row {split} {printed_quality}"
            if split not in SPLITS:
                fail(at, f"unknown split {split!r}")
            for name, text in zip(methods, values, strict=True):
                self.cells.append(ordered({
                    **self.base(), "quality": quality(printed_quality, at), "method": name,
                    "split": split, **self.mean_std(text, at)}))  # fmt: skip

    def read_task_list(self, header: list[str], body: list[list[str]], where: str) -> None:
        if header != ["Split", "Task", "Ally units", "Enemy units", "Properties"]:
            fail(where, f"unexpected task-list columns {header}")
        for split, task, allies, enemies, properties in body:
            at = f"{where}, row {task!r}"
            if split not in SPLITS:
                fail(at, f"unknown split {split!r}")
            self.cells.append({
                **self.base(), "task": task, "split": split, "ally_units": allies,
                "enemy_units": enemies, "allies": self.units(allies, at),
                "enemies": self.units(enemies, at), "properties": properties})  # fmt: skip

    @staticmethod
    def units(text: str, where: str) -> dict[str, int]:
        """``"2 Stalkers, 3 Zealots"`` -> ``{"stalker": 2, "zealot": 3}``."""
        counts = {}
        for part in text.split(", "):
            match = UNITS.fullmatch(part)
            if not match:
                fail(where, f"not a unit count: {part!r}")
            counts[match[2].lower()] = int(match[1])
        return counts

    def read_dataset(self, header: list[str], body: list[list[str]], where: str) -> None:
        if any(h not in DATASET_COLUMNS for h in header) or header[0] != "Task":
            fail(where, f"unexpected dataset columns {header}")
        for row in body:
            at = f"{where}, row {row[0]!r}"
            record = self.base()
            for heading, text in zip(header, row, strict=True):
                field = DATASET_COLUMNS[heading]
                if field == "task":
                    record[field] = task_name(text, self.spec["task_set"])
                elif field == "quality":
                    record[field] = quality(text, at)
                else:  # N/A: the paper gives no figure (medium-replay's return, win rate)
                    record[field] = None if text == "N/A" else self.measured(field, text, at)
            self.cells.append(record)

    def read_hyper_parameters(self, header: list[str], body: list[list[str]],
                              where: str) -> None:
        if header != ["Hyper-parameter", "Value"]:
            fail(where, f"unexpected hyper-parameter columns {header}")
        for name, printed in body:
            at = f"{where}, row {name!r}"
            if name not in HYPER_PARAMETERS:
                fail(at, "unknown hyper-parameter")
            value: int | float | str = printed
            by_task_set: dict[str, int | float] = {}
            if NUMBER.fullmatch(printed):
                value = number(printed, at)
            elif "; " in printed:  # "0.001 in Stalker-Zealot; 0.0001 in others"
                for choice in printed.split("; "):
                    match = OVERRIDE.fullmatch(choice)
                    if not match:
                        fail(at, f"unreadable value {printed!r}")
                    if match[2] == "others":
                        value = number(match[1], at)
                    else:
                        by_task_set[match[2].lower()] = number(match[1], at)
            self.cells.append({**self.base(), "name": name, "key": HYPER_PARAMETERS[name],
                               "printed": printed, "value": value,
                               "by_task_set": by_task_set})  # fmt: skip

    def decimal_places(self) -> dict[str, int]:
        """How many decimals every printed value of each measured field has (JSON drops
        trailing zeros: 0.9910 is written 0.991)."""
        out = {}
        for field, places in self.decimals.items():
            if len(places) != 1:
                fail(self.label, f"{field} printed with {sorted(places)} decimals")
            out[field] = places.pop()
        return out


def check_computed(tables: dict[str, Table]) -> None:
    """Each computed row is the mean of the printed task means it averages, to rounding."""
    for table in tables.values():
        for row in table.computed:
            keys = {k: v for k, v in row.items() if k not in ("table", "n_tasks", "mean")}
            means = [c["mean"] for c in table.cells
                     if all(c.get(k) == v for k, v in keys.items())]  # fmt: skip
            if len(means) != row["n_tasks"] or abs(fmean(means) - row["mean"]) > 0.005 + 1e-9:
                fail(table.label, f"computed row {row} is not the mean of {means}")


def check_summary(text: str, tables: dict[str, Table]) -> None:
    """The summary of computed unseen averages repeats the main tables' computed rows."""
    section = text.split("## Computed unseen-task averages", 1)[1].split("\n## ", 1)[0]
    sets = {"Marine-Hard": ("tab:mainresults", "marine-hard"),
            "Marine-Easy": ("tab:mainresults2", "marine-easy"),
            "Stalker-Zealot": ("tab:mainresults3", "stalker-zealot")}  # fmt: skip
    [(_, rows)] = markdown_tables(section.splitlines())
    header, *body = rows
    for printed_set, printed_quality, n_tasks, *values in body:
        label, _ = sets[printed_set]
        for heading, value in zip(header[3:], values, strict=True):
            want = {"quality": quality(printed_quality, "summary"),
                    "method": method(heading, "summary"), "split": "unseen",
                    "n_tasks": int(n_tasks), "mean": number(value, "summary")}  # fmt: skip
            if not any(all(r.get(k) == v for k, v in want.items())
                       for r in tables[label].computed):  # fmt: skip
                fail("summary", f"{printed_set} {want} is not among {label}'s computed rows")


def repository_notes(tables: dict[str, Table]) -> list[str]:
    """Where a table's tasks or splits differ from the repository's task set: kept as
    printed, and said here."""
    notes = []
    for label, table in tables.items():
        name = table.spec["task_set"]
        splits = {c["task"]: c["split"] for c in table.cells if "split" in c and "task" in c}
        if not name or not splits:
            continue
        repo = get_task_set(name)
        repo_splits = {t: ("source" if repo.is_source(t) else "unseen") for t in repo.tasks}
        for task, split in splits.items():
            if task not in repo_splits:
                notes.append(f"{label}: lists {task} ({split}), which the repository's {name} "
                             "set (hissd.envs.get_task_set) lacks; kept as printed.")
            elif repo_splits[task] != split:
                notes.append(f"{label}: {task} is {split} here but {repo_splits[task]} in the "
                             f"repository's {name} set; kept as printed.")
        for task in repo_splits.keys() - splits.keys():
            notes.append(f"{label}: lacks {task}, which the repository's {name} set "
                         f"(hissd.envs.get_task_set) has among its {repo_splits[task]} tasks, "
                         "as the paper's results tables do; kept as printed.")
    return sorted(notes)


GENERATOR_NOTES = [
    "Names are the project's: task sets marine-easy, marine-hard, stalker-zealot, halfcheetah; "
    "qualities expert, medium, medium-expert, medium-replay; methods as in `names.methods`. "
    "HalfCheetah tasks are halfcheetah-<joint> (the paper's 'back thigh' is "
    "halfcheetah-back-thigh).",
    "MaMuJoCo methods keep the paper's names (bc, iql, itd3-bc, odis, hissd); the project's "
    "registry calls the last three td3-bc, odis-mujoco and hissd-mujoco "
    "(hissd.experiments.paper accepts those names).",
    "The paper names no data quality for HalfCheetah (its data are early-stopped HAPPO "
    "experts); tab:mamujoco_results and tab:mamujoco_dataset_return are filed under "
    "quality 'expert', the data the project compares with them.",
    "JSON numbers drop trailing zeros (0.9910 is written 0.991, 2011.00 as 2011.0); each "
    "table's `decimals` says how many decimals the paper prints for each measured field. "
    "A number printed without a point (30000, alpha = 10) is an integer.",
    "Sensitivity cells carry the parameter (epsilon, alpha, beta), its value and `default`: "
    "true for the value used elsewhere in the paper.",
    "tab:smac_dataset and tab:mamujoco_dataset_return: null where the paper prints N/A "
    "(medium-replay has no average return or win rate); the win rate is a fraction, the "
    "return on SMAC's scale (about 20 for a win).",
]


def build(text: str) -> dict[str, Any]:
    """The whole document of ``paper_tables.json`` from the transcription's ``text``."""
    index = {m[3]: {"title": m[2], "source_lines": [int(m[4]), int(m[5])], "covers": m[6]}
             for m in INDEX_ROW.finditer(text)}  # fmt: skip
    if set(index) != set(SPECS):
        fail("summary index", f"labels {sorted(set(index) ^ set(SPECS))} differ from the specs")
    sections = list(SECTION.finditer(text))
    tables: dict[str, Table] = {}
    out: dict[str, dict[str, Any]] = {}
    for k, match in enumerate(sections):
        title, label = match[2], match[3]
        lines = [int(match[4]), int(match[5])]
        if label not in SPECS or index[label]["title"] != title or \
                index[label]["source_lines"] != lines:
            fail(f"section {match[1]}", f"{label} does not match the summary index")
        end = sections[k + 1].start() if k + 1 < len(sections) else len(text)
        body = text[match.end():end].strip().splitlines()
        description = " ".join(line for line in body[:body.index("")] if line) \
            if "" in body else body[0]
        spec = SPECS[label]
        table = tables[label] = Table(label, spec)
        parts = []
        for part, rows in markdown_tables(body):
            table.read(rows, f"{label} ({part['title'] if part else 'table'})")
            if part:
                parts.append(part)
        out[label] = {
            "title": title, "label": label, "source_lines": lines, "kind": spec["kind"],
            "task_set": spec["task_set"],
            **({"metric": spec["metric"]} if "metric" in spec else {}),
            "covers": index[label]["covers"], "description": description,
            **({"parts": parts} if parts else {}),
            **({"decimals": table.decimal_places()} if table.decimals else {}),
            "cells": table.cells,
        }  # fmt: skip
    if set(tables) != set(SPECS):
        fail("sections", f"missing {sorted(set(SPECS) - set(tables))}")
    check_computed(tables)
    check_summary(text, tables)
    totals = TOTALS.search(text)
    results = sum(len(t.cells) for t in tables.values() if t.spec["kind"] in RESULT_KINDS)
    others = sum(other_numbers(t.cells) for t in tables.values()
                 if t.spec["kind"] not in RESULT_KINDS)  # fmt: skip
    if not totals or [results, 2 * results, others] != [int(totals[i]) for i in (1, 2, 3)]:
        fail("totals", f"read {results} result cells and {others} other numbers")
    notes_section = text.split("## Notes and inconsistencies found in the source", 1)[1]
    notes = [line[2:] for line in notes_section.split("\n## ", 1)[0].splitlines()
             if line.startswith("- ")]  # fmt: skip
    return {
        "title": "Every numeric table of the HiSSD paper (ICLR 2025), by LaTeX label",
        "about": "Values as printed in the paper (bold marks dropped). SMAC numbers are test "
                 "win rates in percent, MaMuJoCo numbers episode returns. source_lines are "
                 "line numbers of the paper's LaTeX source. Written by scripts/paper_tables.py "
                 "from a Markdown transcription of the tables; read it with "
                 "hissd.experiments.paper.",
        "names": {
            "methods": {v: k for k, v in METHODS.items()},
            "parameters": {v: k for k, v in PARAMETERS.items()},
            "tasks": {task_name(t, "halfcheetah"): t for t in (
                "complete", "back thigh", "back foot", "front thigh", "front shin",
                "back shin", "front foot")},
        },
        "notes": notes + GENERATOR_NOTES + repository_notes(tables),
        "tables": out,
        "computed": {
            "not_from_the_paper": True,
            "description": "NOT from the paper: the plain mean of the printed task means of "
                           "one column over the tasks of one split (n_tasks of them), to two "
                           "decimals, as the transcription adds them; checked here against "
                           "the table's cells (within 0.005).",
            "cells": [row for t in tables.values() for row in t.computed],
        },
    }


def other_numbers(cells: list[dict[str, Any]]) -> int:
    """How many printed numbers a descriptive table's cells hold (unit counts, dataset
    statistics, hyper-parameter values), as the transcription counts them."""
    count = 0
    for cell in cells:
        count += sum(len(cell.get(side, {})) for side in ("allies", "enemies"))
        count += sum(isinstance(cell.get(f), int | float)
                     for f in ("trajectories", "average_return", "average_win_rate"))
        if "key" in cell:
            count += isinstance(cell["value"], int | float) + len(cell["by_task_set"])
    return count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("markdown", type=Path, help="PAPER-TABLES.md")
    parser.add_argument("output", type=Path, help="src/hissd/experiments/paper_tables.json")
    args = parser.parse_args()
    document = build(args.markdown.read_text(encoding="utf-8"))
    text = json.dumps(document, indent=1, ensure_ascii=False, allow_nan=False)
    args.output.write_text(text + "\n", encoding="utf-8")
    counts = ", ".join(f"{label} {len(t['cells'])}" for label, t in document["tables"].items())
    print(f"{args.output}: {counts}; computed {len(document['computed']['cells'])}")


if __name__ == "__main__":
    main()
