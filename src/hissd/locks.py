"""One writer per run directory, and no run outliving the sweep that started it.

:func:`hold` takes an OS file lock (``flock``) on ``DIR/.lock`` for as long as a trainer,
a behaviour learner or a sweep writes there: a second process asking for the same
directory is refused at once with one line naming the holder (its pid, host, command and
start time, which the holder writes into the file). The lock is the kernel's, not the
file's existence: it goes with the process, so a killed holder never leaves it stale, and
the file left behind means nothing by itself.

:func:`die_with_parent` is for the runs a sweep starts: on Linux the kernel kills such a
run when its sweep dies (``PR_SET_PDEATHSIG``), so a sweep killed and started again
never finds its old runs still training and holding their directories.
"""

from __future__ import annotations

import contextlib
import ctypes
import datetime as _dt
import functools
import inspect
import os
import platform
import signal
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

try:
    import fcntl
except ImportError:  # not POSIX: directories are not locked
    fcntl = None

from hissd.errors import HissdError, writing

LOCK = ".lock"
PARENT_ENV = "HISSD_PARENT_PID"  # set by a sweep's lanes for the runs they start
PR_SET_PDEATHSIG = 1
F = TypeVar("F", bound=Callable[..., Any])


class DirectoryLockedError(HissdError):
    """Another live process is writing in this directory."""


@contextlib.contextmanager
def hold(directory: str | os.PathLike, what: str) -> Iterator[Path]:
    """Hold ``directory``'s lock in the block (``what``: "run", "sweep", for the message).

    Raises:
        DirectoryLockedError: a live process holds it; the message names that process.
        WriteError: the directory cannot be made or the lock file written.
    """
    directory = Path(directory)
    path = directory / LOCK
    with writing(path):
        directory.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            if fcntl is not None:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 4096, 0).decode(errors="replace").strip() or "another process"
            raise DirectoryLockedError(
                f"{directory}: this {what} is being written by {holder}; wait for it to end "
                "or stop it (one process per directory)"
            ) from None
        started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
        command = " ".join(Path(a).name if i == 0 else a for i, a in enumerate(sys.argv))[:300]
        with writing(path):
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"pid {os.getpid()} on {platform.node()} ({command}, since "
                          f"{started})\n".encode(), 0)  # fmt: skip
        yield path
    finally:
        os.close(fd)  # releases the lock


def die_with_parent() -> None:
    """Ask the kernel to kill this process when the sweep that started it dies (Linux;
    elsewhere nothing), where :data:`PARENT_ENV` says a sweep started it; exit at once if
    that sweep is already gone."""
    parent = os.environ.get(PARENT_ENV)
    if not parent or not sys.platform.startswith("linux"):
        return
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if str(os.getppid()) != parent:  # it died before the request was made
        os._exit(128 + signal.SIGKILL)


def one_writer(what: str, argument: str = "run_dir") -> Callable[[F], F]:
    """Decorate a function that writes into the directory passed as ``argument``: it
    runs holding that directory's lock (:func:`hold`), so two processes never write one
    run (or sweep) at once."""

    def decorate(function: F) -> F:
        signature = inspect.signature(function)

        @functools.wraps(function)
        def holding(*args: Any, **kwargs: Any) -> Any:
            directory = signature.bind(*args, **kwargs).arguments[argument]
            with hold(directory, what):
                return function(*args, **kwargs)

        return holding  # type: ignore[return-value]

    return decorate
