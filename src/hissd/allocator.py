"""The C memory allocator a run's process uses: jemalloc that keeps its pages, where installed.

Why it matters to speed, not to results: XLA's CPU client takes each step's temporary
buffers from the C allocator and hands them back when the step ends. glibc serves a block
above its mmap threshold (32 MB at most) with a fresh ``mmap`` and returns it with
``munmap``, so every step faults its large buffers in again, page by page: a Marine-Hard
HiSSD run at the small preset spent about a quarter of its CPU time in the kernel, at
about 10^5 minor page faults a second. jemalloc with purging turned off (``MALLOC_CONF``
below) keeps the freed pages for the next step: the same run spends no time there and
updates 1.58x as fast (``benchmarks/allocator.py``, ``benchmarks/results/allocator.md``;
about 1.05x on Stalker-Zealot, whose update runs in micro-batches of smaller buffers).
jemalloc's default (purging after 10 s) does not help: it hands the pages back with
``madvise`` instead. The allocator changes no number: the benchmark checks that the runs'
checkpoints are byte for byte the same.

A sweep starts each run with :func:`run_environment`, and a ``hissd`` command started by
hand restarts itself under it (:func:`restart_with_jemalloc`); both read ``HISSD_ALLOCATOR``:
``auto`` (the default: jemalloc where the shared library is found, else the system's),
``jemalloc`` (an error if it is not found) or ``system`` (the environment as it is).
On Debian and Ubuntu, ``apt install libjemalloc2`` installs it. A process that keeps its
pages holds its peak memory until it ends, which a training run does anyway.
"""

from __future__ import annotations

import ctypes.util
import os
import sys
from collections.abc import Mapping
from pathlib import Path

from hissd.errors import HissdError

ALLOCATOR_ENV = "HISSD_ALLOCATOR"
CHOICES = ("auto", "jemalloc", "system")
# never hand freed pages back to the kernel: the next step reuses them without faulting
KEEP_PAGES = "dirty_decay_ms:-1,muzzy_decay_ms:-1"
_LIBRARY_DIRS = ("/usr/lib/x86_64-linux-gnu", "/usr/lib/aarch64-linux-gnu", "/usr/lib64",
                 "/usr/lib", "/usr/local/lib")  # fmt: skip


def find_jemalloc() -> str | None:
    """The path of jemalloc's shared library (Linux), or ``None`` where none is installed."""
    for directory in _LIBRARY_DIRS:
        for name in ("libjemalloc.so.2", "libjemalloc.so"):
            if (Path(directory) / name).is_file():
                return str(Path(directory) / name)
    name = ctypes.util.find_library("jemalloc")  # a soname the dynamic loader resolves
    return name if name and name.startswith("libjemalloc.so") else None


def run_environment(env: Mapping[str, str], library: str | None = None) -> dict[str, str]:
    """``env`` for a run's process, with jemalloc preloaded and keeping its pages as
    ``env[HISSD_ALLOCATOR]`` asks (``library``: jemalloc's path, found when not given).
    A ``MALLOC_CONF`` already set is kept: the user's settings come first."""
    choice = env.get(ALLOCATOR_ENV, "auto")
    if choice not in CHOICES:
        raise HissdError(f"{ALLOCATOR_ENV}={choice!r}: expected one of {', '.join(CHOICES)}")
    out = dict(env)
    if choice == "system" or "jemalloc" in env.get("LD_PRELOAD", ""):
        return out
    library = library or find_jemalloc()
    if library is None:
        if choice == "jemalloc":
            raise HissdError(
                f"{ALLOCATOR_ENV}=jemalloc: no jemalloc shared library found (looked in "
                f"{', '.join(_LIBRARY_DIRS)}); install it (e.g. apt install libjemalloc2) "
                f"or set {ALLOCATOR_ENV}=system"
            )
        return out
    out["LD_PRELOAD"] = " ".join(filter(None, [library, env.get("LD_PRELOAD", "")]))
    out.setdefault("MALLOC_CONF", KEEP_PAGES)
    return out


def allocator_in_use() -> str:
    """This process's C allocator, as a run's record gives it: ``jemalloc (MALLOC_CONF)``
    when jemalloc is mapped into it, else ``system``."""
    try:
        maps = Path("/proc/self/maps").read_text()
    except OSError:  # no /proc: not Linux
        return "system"
    if "jemalloc" not in maps:
        return "system"
    return f"jemalloc ({os.environ.get('MALLOC_CONF', 'its defaults')})"


RESTARTED_ENV = "HISSD_ALLOCATOR_RESTARTED"


def restart_with_jemalloc() -> None:
    """Start this program again with its own command line (``sys.orig_argv``, interpreter
    options included) under jemalloc keeping its pages (``os.execve``: the same process
    id, cores, open files and working directory), where :func:`run_environment` would
    preload it and this process has no jemalloc yet; otherwise return. The dynamic loader
    reads ``LD_PRELOAD`` only when a program starts, so this is the one way a command
    started by hand gets what a sweep's runs get. Tried once: the restarted process
    carries ``HISSD_ALLOCATOR_RESTARTED``."""
    if os.environ.get(RESTARTED_ENV) or allocator_in_use() != "system":
        return
    env = run_environment(os.environ)
    if env.get("LD_PRELOAD") == os.environ.get("LD_PRELOAD"):  # nothing to preload
        return
    env[RESTARTED_ENV] = "1"
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(sys.executable, sys.orig_argv, env)
