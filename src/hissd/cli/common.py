"""What the subcommand modules share: the one-line usage error, the console, argument
helpers, and ``--help`` texts generated from the registries (so they cannot go stale)."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from hissd.errors import HissdError

if TYPE_CHECKING:
    from hissd.benchmarks import Benchmark


class UserError(HissdError):
    """A command-line usage error, reported as one line."""


def console():
    from rich.console import Console

    # a pipe or a narrow terminal still gets whole task names (the tables do not wrap them)
    return Console()


def names(text: str) -> list[str]:
    """``a,b, c`` as ``["a", "b", "c"]``."""
    return [x.strip() for x in text.split(",") if x.strip()]


def seeds(text: str) -> list[int]:
    """``5`` means seeds 0-4; ``0,3,7`` those seeds."""
    try:
        chosen = [int(x) for x in names(text)] if "," in text else list(range(int(text)))
    except ValueError:
        chosen = []
    if not chosen or min(chosen) < 0:  # "--seeds 0" would otherwise run nothing, silently
        raise UserError(f"--seeds {text!r}: expected a count of at least 1 (5: seeds 0-4) or "
                        "a list of seeds (0,3,7; one seed: 3,)")  # fmt: skip
    return chosen


class LazyHelp:
    """An argument's help text computed only when ``--help`` prints it: the registries it
    lists (methods, task sets, presets) import JAX and Flax, which ``hissd --help`` and
    every other command must not pay for. argparse formats a help text with ``%``."""

    def __init__(self, text: Callable[[], str]) -> None:
        self._text = text

    def __str__(self) -> str:
        return self._text()

    def __mod__(self, params: dict) -> str:
        return self._text() % params

    def __contains__(self, part: str) -> bool:
        return part in self._text()

    def __bool__(self) -> bool:
        return True

    def __getattr__(self, name: str):  # any other str method argparse calls (strip, ...)
        return getattr(self._text(), name)


def methods_help() -> str:
    """Every registered method with the benchmark it trains on."""
    from hissd.methods import METHODS

    by_benchmark: dict[str, list[str]] = {}
    for name, entry in METHODS.items():
        by_benchmark.setdefault(entry.benchmark, []).append(name)
    return "; ".join(f"{b}: {', '.join(m)}" for b, m in by_benchmark.items())


def task_sets_help() -> str:
    """Every task set with its benchmark."""
    from hissd.envs.task_sets import TASK_SETS

    return ", ".join(f"{name} ({t.benchmark})" for name, t in TASK_SETS.items())


def presets_help() -> str:
    """The presets of each benchmark."""
    from hissd.methods import PRESETS_BY_BENCHMARK

    return "; ".join(f"{b}: {', '.join(p)}" for b, p in PRESETS_BY_BENCHMARK.items())


def family_argument(p: argparse.ArgumentParser, what: str = "whose policies collect") -> None:
    from hissd.behavior.families import DEFAULT_FAMILY, FAMILIES

    p.add_argument("--family", choices=tuple(FAMILIES), default=DEFAULT_FAMILY,
                   help=f"behaviour-policy family {what} (default {DEFAULT_FAMILY}): "
                   + "; ".join(f"{name}: {text}" for name, text in FAMILIES.items()))


def data_dir(given: str | None, family: str, benchmarks: Sequence[Benchmark]) -> str:
    """``--data``/``--out`` if given, else the benchmarks' default directory (SMAX:
    ``data/<family>``, so that the two behaviour families' files of a map do not overwrite
    each other; MaMuJoCo: ``data``); benchmarks whose defaults differ need one."""
    if given:
        return given
    defaults = {benchmark.default_data_dir(family) for benchmark in benchmarks}
    if len(defaults) > 1:
        raise UserError(f"{' and '.join(sorted({b.title for b in benchmarks}))} task sets in one "
                        f"call need --data DIR: their default directories differ "
                        f"({', '.join(sorted(defaults))})")  # fmt: skip
    return defaults.pop()
