"""HiSSD's sensitivity studies beside the paper's (its appendix tables of epsilon, alpha
and beta on Marine-Hard expert data): a report's HiSSD runs that differ from HiSSD's
defaults in one of those parameters alone, one row per value, with the probability that
a run at the value beats a run at the defaults and the paper's averages at the same value.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from hissd.experiments.paper import paper_sensitivity
from hissd.experiments.tables import mean_std_cell, probability_cell
from hissd.methods import recorded_defaults
from hissd.runs import RunResult, differing_fields, flat_settings, method_of

METHOD = "hissd"
# the paper's name of each parameter -> HiSSD's config field
FIELDS = {"epsilon": "expectile", "alpha": "alpha", "beta": "beta"}
# the paper's tables hold one cell
PAPER_CELL = ("marine-hard", "expert")
# what the report says above the table
SENSITIVITY_NOTE = (
    "HiSSD's runs off its defaults in one of the paper's sensitivity parameters (its "
    "appendix tables), one row per value. P(> defaults): the probability that a run at the "
    "value beats a run at the defaults on a task, averaged over tasks (seeds both have; 95 % "
    "interval): wholly above or below 0.5, the value moves the score on these seeds. The "
    "paper's averages are the means of its tables' per-task means (it prints none), on "
    "Marine-Hard expert data only.")  # fmt: skip


def _setting(flat: dict, defaults: dict, varying: set[str]) -> tuple[str, float] | None:
    """``(parameter, value)`` of a HiSSD run whose flat settings differ from ``defaults``
    in one sensitivity field alone among the fields where the group's HiSSD runs differ
    (``varying``, :func:`hissd.runs.differing_fields`, as
    :func:`hissd.runs.distinguish_settings` tells them apart); ``("", 0.0)`` at the
    defaults; None where it differs in another field too."""
    changed = {k for k in varying if repr(flat.get(k)) != repr(defaults.get(k))}
    if not changed:
        return "", 0.0
    if len(changed) > 1:
        return None
    (field,) = changed
    parameter = next((p for p, f in FIELDS.items() if f == field), None)
    return None if parameter is None else (parameter, float(flat[field]))


def _paper_average(parameter: str, value: float, split: str) -> float | None:
    for paper_value, cell in paper_sensitivity(parameter).items():
        if math.isclose(paper_value, value, rel_tol=1e-9):
            return cell[split]
    return None


def sensitivity_table(
    group: Sequence[RunResult], final: dict[str, dict], statistics: dict, set_name: str,
    quality: str, defaults: dict,
) -> tuple[str, dict] | None:  # fmt: skip
    """Markdown and JSON of HiSSD's runs in one (task set, quality) group, one row per
    sensitivity setting (its defaults first, then each parameter's values in order), or
    ``None`` where the group has no HiSSD run off its defaults in one of the paper's three
    parameters. Each row: its seeds, source and unseen averages (mean ± std over seeds),
    P(a run at the value > a run at the defaults) per split (rliable's, on the seeds both
    have, 95 % interval; the report's ``vs_defaults``), and the paper's averages at the
    same value where its tables have one (Marine-Hard expert only).

    ``defaults``: HiSSD's default settings, flat (:func:`hissd.runs.flat_settings` of
    :func:`hissd.methods.recorded_defaults`)."""
    runs = [r for r in group if method_of(r.method) == METHOD]
    # a field a record lacks is at its default, as when a run resumes
    flats = [{**defaults, **flat_settings(r.settings or {})} for r in runs]
    varying = set(differing_fields(flats))
    rows: dict[tuple[str, float], str] = {}
    for run, flat in zip(runs, flats, strict=True):
        setting = _setting(flat, defaults, varying)
        if setting is not None:
            rows.setdefault(setting, run.method)
    if not any(parameter for parameter, _ in rows):
        return None
    paper_cell = (set_name, quality) == PAPER_CELL
    changed = sorted((s for s in rows if s[0]), key=lambda s: (list(FIELDS).index(s[0]), s[1]))
    order = [("", 0.0), *changed]
    lines = ["| parameter | value | seeds | source | unseen | P(> defaults) source "
             "| P(> defaults) unseen | paper: source | paper: unseen |",
             "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    data = []
    for parameter, value in order:
        label = rows.get((parameter, value))
        if label is None:  # no run at the defaults in this group
            continue
        entry = final[label]
        probabilities = {split: statistics[split].get("vs_defaults", {}).get(label)
                         for split in ("source", "unseen")}  # fmt: skip
        if parameter:
            name = f"{parameter} (`{FIELDS[parameter]}`)"
            shown = f"{value:g}"
            paper = {s: _paper_average(parameter, value, s) if paper_cell else None
                     for s in ("source", "unseen")}  # fmt: skip
            cells = [probability_cell(probabilities[s]) if probabilities[s] else
                     "fewer than 2 shared seeds" for s in ("source", "unseen")]  # fmt: skip
        else:
            name = "defaults"
            shown = ", ".join(f"{p} {defaults[f]:g}" for p, f in FIELDS.items())
            paper = {s: _paper_average("epsilon", defaults[FIELDS["epsilon"]], s)
                     if paper_cell else None for s in ("source", "unseen")}  # fmt: skip
            cells = ["(reference)", "(reference)"]
        lines.append("| " + " | ".join([
            name, shown, ", ".join(map(str, entry["seeds"])),
            mean_std_cell(entry.get("source"), False), mean_std_cell(entry.get("unseen"), False),
            *cells, *(f"{paper[s]:.1f}" if paper[s] is not None else "-"
                      for s in ("source", "unseen"))]) + " |")  # fmt: skip
        data.append(dict(parameter=parameter or None, field=FIELDS.get(parameter),
                         value=value if parameter else None, label=label,
                         seeds=entry["seeds"], source=entry.get("source"),
                         unseen=entry.get("unseen"), over_defaults=probabilities,
                         paper=paper))  # fmt: skip
    return "\n".join(lines) + "\n", {"rows": data}


def sensitivity_section(
    group: Sequence[RunResult], final: dict[str, dict], statistics: dict, set_name: str,
    quality: str,
) -> tuple[list[str], dict | None]:  # fmt: skip
    """The report's lines of :func:`sensitivity_table` at HiSSD's defaults under a heading
    (none where there is no table), and the table's JSON (or None)."""
    table = sensitivity_table(group, final, statistics, set_name, quality,
                              flat_settings(recorded_defaults(METHOD)))  # fmt: skip
    if table is None:
        return [], None
    return [f"### {set_name}, {quality}: HiSSD's sensitivity beside the paper's (final "
            "policies)", "", SENSITIVITY_NOTE, "", table[0]], table[1]  # fmt: skip
