"""The commands and links the README and the docs pages print are real.

Every ``hissd ...`` command printed in README.md and docs/*.md (a code-block line that
starts with ``hissd`` or ``$ hissd``, or an inline code span that starts with ``hissd``)
names an existing subcommand, and every ``--option`` printed with it appears in that
subcommand's ``--help``; a printed value of an option with fixed choices (``--quality
expert``), of ``--method(s)``, ``--task-set(s)`` and ``--config`` is one the program
takes. Every relative Markdown link points at an existing file, and at an existing
heading where it names one (``page.md#heading``). All in-process: the parser is built
once and each subcommand's help is rendered once.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import io
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import pytest

from hissd.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

FENCE = re.compile(r"^\s*(```|~~~)")
# an inline code span; it may wrap onto the next line, never across a blank line
CODE_SPAN = re.compile(r"(?<!`)(`+)(?!`)((?:(?!\n[ \t]*\n).)+?)(?<!`)\1(?!`)", re.S)
LINK = re.compile(r"!?\[(?:[^\]\n]|\n(?![ \t]*\n))*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
OPTION = re.compile(r"^--[a-z][a-z0-9-]*")
PLACEHOLDER = re.compile(r"[A-Z][A-Z0-9_]*|\.\.\.|.*[<>].*")


@dataclass(frozen=True)
class Command:
    page: Path
    line: int
    text: str

    def where(self) -> str:
        return f"{_name(self.page)}:{self.line}: `{self.text}`"


def _name(path: Path) -> str:
    return str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path)


# ------------------------------------------------------------------------------ the pages
def split_page(text: str) -> tuple[list[tuple[int, str]], str]:
    """(the code-block lines with their line numbers, the prose with every code block
    blanked out so that line numbers stay)."""
    code, prose, fenced = [], [], False
    for number, line in enumerate(text.splitlines(), 1):
        if FENCE.match(line):
            fenced = not fenced
            prose.append("")
        elif fenced:
            code.append((number, line))
            prose.append("")
        else:
            prose.append(line)
    return code, "\n".join(prose)


def _invocations(snippet: str) -> list[str]:
    """The ``hissd`` invocations in one shell snippet: after an optional ``$`` prompt, and
    after ``&&`` or ``;`` (``pip install -e . && hissd demo``)."""
    found = []
    for part in re.split(r"&&|;", snippet):
        part = re.sub(r"^\s*\$\s+", "", part).strip()
        if part == "hissd" or part.startswith("hissd "):
            found.append(" ".join(part.split()))
    return found


def commands_in(page: Path, text: str | None = None) -> list[Command]:
    text = page.read_text() if text is None else text
    code, prose = split_page(text)
    found = []
    joined, start = "", None  # a code line continued with a trailing backslash
    for number, line in code:
        line = re.sub(r"(^|\s)#.*$", "", line)  # shell comments
        start = number if start is None else start
        if line.rstrip().endswith("\\"):
            joined += line.rstrip()[:-1] + " "
            continue
        found += [Command(page, start, c) for c in _invocations(joined + line)]
        joined, start = "", None
    for match in CODE_SPAN.finditer(prose):
        number = prose.count("\n", 0, match.start()) + 1
        snippet = match.group(2).replace("\\|", "|").replace("\n", " ")
        if snippet.strip().startswith("hissd "):
            found += [Command(page, number, c) for c in _invocations(snippet)]
    return sorted(found, key=lambda c: c.line)


# ------------------------------------------------------------------------- the parser
@functools.cache
def parser() -> argparse.ArgumentParser:
    return build_parser()


def _subcommands(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in p._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def resolve(words: list[str]) -> tuple[tuple[str, ...], argparse.ArgumentParser, list[str]]:
    """(the subcommand path, its parser, the words after it); ValueError on an unknown
    subcommand. A placeholder (``SUBCOMMAND``) stands for any: the options after it are
    then checked against the group's own help."""
    path, p, rest = (), parser(), list(words)
    while (choices := _subcommands(p)) and rest and not rest[0].startswith("-"):
        name = rest.pop(0)
        if PLACEHOLDER.fullmatch(name):  # `hissd SUBCOMMAND --help`: any of them
            break
        if name not in choices:
            prefix = " ".join(("hissd", *path))
            raise ValueError(f"`{prefix}` has no subcommand {name!r} "
                             f"(it has: {', '.join(sorted(choices))})")  # fmt: skip
        path, p = (*path, name), choices[name]
    return path, p, rest


@functools.cache
def help_text(path: tuple[str, ...]) -> str:
    """``hissd PATH --help``, rendered in-process."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as exit_:
        parser().parse_args([*path, "--help"])
    assert exit_.value.code in (0, None), (path, exit_.value.code)
    return out.getvalue()


@functools.cache
def known_values() -> dict[str, set[str]]:
    """What the options without argparse choices take: method, task-set and preset names
    (from the registries; should one not import, its own tests fail, and the option names
    are still checked here)."""
    values = {}
    try:
        from hissd.envs.task_sets import TASK_SETS
    except ImportError as e:
        warnings.warn(f"task-set names not checked: {e}", stacklevel=1)
    else:
        values["--task-set"] = values["--task-sets"] = set(TASK_SETS)
    try:
        from hissd.methods import METHODS, MUJOCO_PRESETS, PRESETS
    except ImportError as e:
        warnings.warn(f"method and preset names not checked: {e}", stacklevel=1)
    else:
        # and the example method docs/extending.md adds (tests/test_extending.py runs it)
        values["--method"] = values["--methods"] = set(METHODS) | {"action-prior"}
        values["--config"] = set(PRESETS) | set(MUJOCO_PRESETS)
    return values


def problems_of(command: Command) -> list[str]:
    words = [w.strip("[]") for w in command.text.split()[1:]]
    words = [w for w in words if w]
    try:
        path, sub, rest = resolve(words)
    except ValueError as e:
        return [f"{command.where()}: {e}"]
    name = " ".join(("hissd", *path))
    text, problems = help_text(path), []
    for i, word in enumerate(rest):
        option = OPTION.match(word)
        if not option:
            continue
        option = option.group()
        if not re.search(rf"(?<![\w-]){re.escape(option)}(?![\w-])", text):
            problems.append(f"{command.where()}: `{name}` has no option {option} "
                            f"(see `{name} --help`)")  # fmt: skip
            continue
        action = sub._option_string_actions.get(option)
        if action is None or action.nargs == 0 or i + 1 >= len(rest):
            continue
        value = word.split("=", 1)[1] if "=" in word else rest[i + 1]
        allowed = set(action.choices) if action.choices else known_values().get(option)
        if allowed is None or value.startswith("-"):
            continue
        for alternative in re.split(r"[|,]", value):
            if alternative and not PLACEHOLDER.fullmatch(alternative) \
                    and alternative not in allowed:
                problems.append(f"{command.where()}: `{name} {option}` does not take "
                                f"{alternative!r} (it takes: {', '.join(sorted(allowed))})")
    return problems


def _leaves(p: argparse.ArgumentParser, path: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    subs = _subcommands(p)
    if not subs:
        return [path]
    return [leaf for name, s in subs.items() for leaf in _leaves(s, (*path, name))]


# -------------------------------------------------------------------------------- tests
@pytest.mark.parametrize("page", PAGES, ids=[str(p.relative_to(ROOT)) for p in PAGES])
def test_every_printed_command_exists_and_takes_its_options(page):
    problems = [p for command in commands_in(page) for p in problems_of(command)]
    assert not problems, "\n".join(problems)


def test_the_readme_prints_every_subcommand():
    """Its command table has one line per subcommand."""
    printed = set()
    for command in commands_in(ROOT / "README.md"):
        printed.add(resolve(command.text.split()[1:])[0])
    missing = [" ".join(("hissd", *leaf)) for leaf in _leaves(parser()) if leaf not in printed]
    assert not missing, f"README.md prints no command of: {', '.join(missing)}"


def test_the_check_finds_commands_and_names_the_bad_ones(tmp_path):
    """The extractor on a page of every form: fenced (with a prompt, a continuation and
    after ``&&``), inline (wrapped, in a table with ``\\|``), and prose that is no command."""
    page = tmp_path / "page.md"
    page.write_text(
        "Run `hissd data collect --task-set marine-hard --quality expert\\|medium` or\n"
        "`hissd train --method hissd\n--config small`; the hissd package, `hissd.cli`.\n\n"
        "```bash\n$ hissd tasks --task-set halfcheetah   # a comment --not-an-option\n"
        "pip install -e . && hissd demo --tiny\nhissd sweep --methods hissd \\\n"
        "  --seeds 3\n```\n\n"
        "`hissd data colect`, `hissd train --metod hissd`, `hissd train --quality best`,\n"
        "`hissd behavior export --run R --family independent|mixed`.\n"
    )  # fmt: skip
    commands = commands_in(page)
    assert [(c.line, c.text) for c in commands] == [
        (1, "hissd data collect --task-set marine-hard --quality expert|medium"),
        (2, "hissd train --method hissd --config small"),
        (6, "hissd tasks --task-set halfcheetah"),
        (7, "hissd demo --tiny"),
        (8, "hissd sweep --methods hissd --seeds 3"),
        (12, "hissd data colect"),
        (12, "hissd train --metod hissd"),
        (12, "hissd train --quality best"),
        (13, "hissd behavior export --run R --family independent|mixed"),
    ]
    problems = [p for c in commands for p in problems_of(c)]
    assert len(problems) == 4, problems
    assert "page.md:12: `hissd data colect`: `hissd data` has no subcommand 'colect'" \
        in problems[0]
    assert "`hissd train` has no option --metod" in problems[1]
    assert "`hissd train --quality` does not take 'best'" in problems[2]
    assert "page.md:13:" in problems[3] and "'mixed'" in problems[3]


# -------------------------------------------------------------------------------- links
def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


@functools.cache
def anchors(page: Path) -> set[str]:
    _, prose = split_page(page.read_text())
    found, counts = set(), {}
    for line in prose.splitlines():
        if heading := re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line):
            base = slug(heading.group(1))
            count = counts.get(base, 0)
            found.add(f"{base}-{count}" if count else base)  # GitHub numbers repeats
            counts[base] = count + 1
    return found


def link_problems(page: Path) -> list[str]:
    _, prose = split_page(page.read_text())
    prose = CODE_SPAN.sub(lambda m: re.sub(r"[^\n]", " ", m.group()), prose)
    problems = []
    for match in LINK.finditer(prose):
        target = match.group(1)
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
            continue
        number = prose.count("\n", 0, match.start()) + 1
        where = f"{_name(page)}:{number}: link ({target})"
        path, _, anchor = target.partition("#")
        file = (page.parent / path).resolve() if path else page
        if not file.exists():
            problems.append(f"{where}: {_name(file)} does not exist")
        elif anchor and file.suffix == ".md" and anchor not in anchors(file):
            problems.append(f"{where}: {file.name} has no heading with the anchor #{anchor}")
    return problems


@pytest.mark.parametrize("page", PAGES, ids=[str(p.relative_to(ROOT)) for p in PAGES])
def test_every_relative_link_points_at_a_file_and_heading_that_exist(page):
    problems = link_problems(page)
    assert not problems, "\n".join(problems)
