"""Runs of one method at several settings in one report: telling them apart and pairing
each with what it is compared with, the method's defaults or its runs in a reference
directory (``hissd report RESULTS --against DIR``)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from hissd.errors import HissdError
from hissd.methods import recorded_defaults
from hissd.runs import RunResult, distinguish_settings, flat_settings


@dataclasses.dataclass(frozen=True)
class Reference:
    """Runs of another results directory that a report compares its own with, method by
    method (``hissd report RESULTS --against NAME``): each method's runs there stand in for
    its defaults, so the settings table gives P(run here > run there) per split, e.g. a
    longer budget against the small preset's runs of the same methods on the same data."""

    name: str  # how the report names it: the directory as given on the command line
    runs: tuple[RunResult, ...]


def told_apart(runs: Sequence[RunResult], against: Reference | None = None) -> list[RunResult]:
    """Runs of one method at different settings as rows of their own
    (:func:`hissd.runs.distinguish_settings`; the methods, and with them JAX, are imported
    only where a method's runs differ). With a reference, its runs of the methods and
    cells here join them, and each method's setting there is what the others are
    compared with."""
    if against is None:
        return distinguish_settings(runs, recorded_defaults)
    cells = {(r.method, r.task_set, r.quality) for r in runs}
    joined = [r for r in against.runs if (r.method, r.task_set, r.quality) in cells]
    settings: dict[str, dict] = {}
    for r in joined:
        kept = settings.setdefault(r.method, r.settings or {})
        if flat_settings(kept) != flat_settings(r.settings or {}):
            raise HissdError(f"{against.name}: its runs of {r.method} are at more than one "
                             f"setting ({r.path}); a reference holds one per method")
    for r in runs:
        if r.method in settings and flat_settings(r.settings or {}) == flat_settings(
                settings[r.method]):  # fmt: skip
            raise HissdError(f"{r.path}: at the setting of {r.method}'s runs in "
                             f"{against.name}; nothing to compare (its seeds would pool)")

    def reference(method: str) -> dict:
        recorded = recorded_defaults(method)
        if method not in settings:
            return recorded
        # the reference's values, and the method's defaults where its records lack a field
        return {part: {**recorded[part], **(settings[method].get(part) or {})}
                for part in ("method_config", "train_config")}  # fmt: skip

    return distinguish_settings([*runs, *joined], reference)


def setting_pairs(group: Sequence[RunResult]) -> dict[str, list[str]]:
    """``{label at the defaults: [labels of the same method at other settings]}`` of the
    runs :func:`hissd.runs.distinguish_settings` told apart, for the methods with a row
    at their defaults."""
    by_method: dict[str, dict[str, bool]] = {}
    for r in group:
        if r.variant_of is not None:
            by_method.setdefault(r.variant_of, {})[r.method] = r.at_defaults
    out = {}
    for labels in by_method.values():
        defaults = [label for label, kept in labels.items() if kept]
        if len(defaults) == 1:
            out[defaults[0]] = sorted(label for label in labels if label != defaults[0])
    return out
