"""Structural checks of ``src/hissd`` that anyone can run: no import circle (counting the
imports inside functions, which hide one), imports at the top of modules (except where a
written reason says otherwise), no source file over 500 lines (a shrinking list of known
exceptions, each no longer than it was), no test of which benchmark a task set belongs
to outside the benchmark packages, and no plotting or statistics package loaded by a
training process."""

from __future__ import annotations

import ast
import re
from collections.abc import Iterator
from pathlib import Path

import pytest

SOURCE = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SOURCE / "hissd"
MAX_LINES = 500
# Files over MAX_LINES, with their length, while a split is pending: each may only shrink,
# and leaves the list once it fits (none today).
OVERSIZE: dict[str, int] = {}
# Where knowing a benchmark by name is the point: the benchmark adapters and registry, and
# the package holding MaMuJoCo's own environment, format, sampler and evaluator.
BENCHMARK_OWNED = ("benchmarks/", "mamujoco/")
# A comparison with a benchmark's name or its layout: what a `kind ==` branch looks like.
BRANCH = re.compile(
    r"""(==|!=)\s*["'](smax|mamujoco)["']|["'](smax|mamujoco)["']\s*(==|!=)"""
    r"""|\.(kind|benchmark)\s*(==|!=)\s*["']|(==|!=)\s*MAMUJOCO_LAYOUT|MAMUJOCO_LAYOUT\s*(==|!=)"""
)


# The only imports inside functions, each for a reason: the command line's start-up time
# (`hissd --help` in ~0.05 s: every subcommand imports what it needs), optional or
# platform-specific packages, and import-time side effects that must wait.
LAZY_IMPORTS = {
    "cli/": "start-up time of the command line",
    "compilation.py": "XLA flags must be set before JAX is imported",
    "sc2.py": "the optional [smac] extra (StarCraft II)",
    "experiments/lanes.py": "the optional Ray cluster",
    "io.py": "resource is POSIX-only",
    "behavior/summary.py": "pyplot takes 0.5 s to import and every `hissd train` start loads "
                           "this module (the MaMuJoCo benchmark's behaviour export)",
    "mamujoco/env.py": "gymnasium-robotics prints a notice when imported; MuJoCo loads "
                        "with the first environment",
}


def _sources() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(SOURCE).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _imports(path: Path, modules: set[str], importer: str) -> set[str]:
    """The package's modules ``path`` (the module ``importer``) imports, at any depth
    (functions included) except under ``if TYPE_CHECKING:`` (never executed), with the
    packages each lies in (importing ``a.b.c`` runs ``a.b``'s ``__init__`` first) except
    the importer's own (a package's modules importing one another is how it loads)."""
    found: set[str] = set()

    def add(name: str) -> None:
        if name not in modules:
            return
        found.add(name)
        parts = name.split(".")
        for k in range(2, len(parts)):
            package = ".".join(parts[:k])
            if not f"{importer}.".startswith(f"{package}."):
                found.add(package)

    for name in _imported_names(ast.parse(path.read_text())):
        add(name)
    return found


def _imported_names(tree: ast.AST, into_functions: bool = True) -> Iterator[str]:
    """The dotted names ``tree``'s absolute imports name (``from a import b``: ``a`` and
    ``a.b``), none under ``if TYPE_CHECKING:`` (never executed; its ``else`` is), and none
    inside functions unless ``into_functions``."""
    for node in ast.iter_child_nodes(tree):
        if not into_functions and isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef
                                                   | ast.Lambda):  # fmt: skip
            continue
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            yield from _imported_names(ast.Module(body=node.orelse, type_ignores=[]),
                                       into_functions)  # fmt: skip
            continue
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module
            yield from (f"{node.module}.{alias.name}" for alias in node.names)
        yield from _imported_names(node, into_functions)


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return circles


def test_no_import_circle_even_through_imports_inside_functions():
    modules = _sources()
    # a package's own submodules importing it back is how packages work, not a circle
    graph = {name: {m for m in _imports(path, set(modules), name) if m != name}
             for name, path in modules.items()}  # fmt: skip
    assert _circles(graph) == []


def test_the_circle_finder_finds_a_circle():
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _circles({"a": {"b"}, "b": set()}) == []


def test_imports_sit_at_the_top_of_modules_except_where_a_reason_is_written():
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        name = str(path.relative_to(PACKAGE))
        if name.startswith(tuple(LAZY_IMPORTS)):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                found += [f"{name}:{sub.lineno}: {ast.unparse(sub)}" for sub in ast.walk(node)
                          if isinstance(sub, ast.Import | ast.ImportFrom)]  # fmt: skip
    assert found == [], "\n".join(found)


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")),
                         ids=lambda p: str(p.relative_to(PACKAGE)))  # fmt: skip
def test_no_source_file_over_500_lines(path):
    name = str(path.relative_to(PACKAGE))
    lines = len(path.read_text().splitlines())
    allowed = OVERSIZE.get(name, MAX_LINES)
    assert lines <= allowed, f"{name}: {lines} lines, at most {allowed}"


def test_the_oversize_list_names_only_files_still_over_the_limit():
    for name in OVERSIZE:
        path = PACKAGE / name
        assert path.exists(), f"{name} no longer exists: drop it from OVERSIZE"
        assert len(path.read_text().splitlines()) > MAX_LINES, f"{name} fits: drop it"


def test_no_branch_on_the_benchmark_outside_the_benchmark_packages():
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        name = str(path.relative_to(PACKAGE))
        if name.startswith(BENCHMARK_OWNED):
            continue
        for number, line in enumerate(path.read_text().splitlines(), 1):
            code = line.split("#", 1)[0]
            if BRANCH.search(code):
                found.append(f"{name}:{number}: {line.strip()}")
    assert found == [], "ask the task set's benchmark instead (hissd.benchmarks):\n" + "\n".join(
        found)


def test_the_branch_pattern_catches_the_usual_spellings():
    for line in ('if task_set.kind == "mamujoco":', "if 'smax' != b:",
                 "if layout == MAMUJOCO_LAYOUT:"):  # fmt: skip
        assert BRANCH.search(line), line
    assert not BRANCH.search('benchmark = "smax"')
    assert not BRANCH.search("return src.kind in accepts[dst.kind]")  # numpy's dtype kinds


def _loaded_at_import(roots: list[str]) -> set[str]:
    """Every module that importing ``roots`` (package modules) runs, by the imports at
    module level (not inside functions, not under ``if TYPE_CHECKING:``), with the
    packages each dotted name lies in; third-party ones by their top-level name."""
    modules = _sources()
    loaded: set[str] = set()
    pending = list(roots)
    while pending:
        name = pending.pop()
        if name in loaded:
            continue
        loaded.add(name)
        if name not in modules:
            continue
        tree = ast.parse(modules[name].read_text())
        for imported in _imported_names(tree, into_functions=False):
            parts = imported.split(".")
            if parts[0] != "hissd":
                pending.append(parts[0])
                continue
            pending += [".".join(parts[:k]) for k in range(1, len(parts) + 1)
                        if ".".join(parts[:k]) in modules]  # fmt: skip
    return loaded


def test_a_training_process_imports_no_plotting_or_statistics_package():
    """``hissd train`` (the process a sweep starts per run, and the suite's kill storms
    dozens of times) loads what ``cmd_train`` imports; pyplot (0.5 s), rliable and
    scikit-learn are for reports and plots, which it never makes."""
    loaded = _loaded_at_import(["hissd.cli.train", "hissd.benchmarks", "hissd.data.catalog",
                                "hissd.envs.task_sets", "hissd.methods", "hissd.training",
                                "hissd.cli.evaluate"])  # fmt: skip
    assert "hissd.training" in loaded and "jax" in loaded and "flax" in loaded
    assert loaded & {"matplotlib", "rliable", "sklearn", "seaborn"} == set()
    # and the report, which plots, does load them: the walk sees third-party imports
    assert "matplotlib" in _loaded_at_import(["hissd.experiments.report"])
