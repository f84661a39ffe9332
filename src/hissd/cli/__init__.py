"""The ``hissd`` command line: one subcommand per step of the workflow, one module per
group of subcommands (:mod:`~hissd.cli.evaluate`: tasks, evaluate; :mod:`~hissd.cli.train`:
train, report, sweep, demo; :mod:`~hissd.cli.figures`: skills, replay;
:mod:`~hissd.cli.behavior`; :mod:`~hissd.cli.data`).

Heavy imports (JAX, jaxmarl, the method registry) happen inside the subcommands and in
the help texts that list the registries (:class:`~hissd.cli.common.LazyHelp`), so that
``hissd --help`` is quick. Errors a user can fix (an unknown map, a bad file) end the
program with one line on stderr and exit status 2, not a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from hissd.allocator import restart_with_jemalloc
from hissd.cli import behavior, data, evaluate, figures, train
from hissd.cli.common import UserError
from hissd.errors import HissdError

GROUPS = (evaluate, train, figures, behavior, data)  # in the order `hissd --help` lists them
# commands that run no XLA program worth an allocator's restart
QUICK_COMMANDS = ("tasks", "report")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hissd",
        description="Offline multi-task MARL with hierarchical skills (HiSSD) on SMAX and "
        "MaMuJoCo.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for group in GROUPS:
        group.add_parsers(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from hissd.compilation import use_persistent_cache
    from hissd.locks import die_with_parent

    die_with_parent()  # a run a sweep started ends with it
    args = build_parser().parse_args(argv)
    if argv is None and args.command not in QUICK_COMMANDS:  # a program, not a call
        restart_with_jemalloc()  # XLA's buffers kept between steps (hissd.allocator)
    use_persistent_cache()  # a command after the first at the same shapes compiles less
    try:
        args.func(args)
    except HissdError as e:
        print(f"hissd: error: {e}", file=sys.stderr)
        return 2
    return 0


__all__ = ["UserError", "build_parser", "main"]

if __name__ == "__main__":
    sys.exit(main())
