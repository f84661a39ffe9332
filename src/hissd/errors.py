"""The base of every error caused by a user's input (a name, a file, a config), or by
the machine (a full disk), and :func:`writing`, which turns a failed write into one.

Each subclass carries a one-line message naming what was wrong and what was expected;
the command line prints it without a traceback. Standard library only: the command
line imports it before anything heavy.
"""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Iterator


class HissdError(ValueError):
    """Bad input: an unknown name, a malformed file, a mismatched config."""


class WriteError(HissdError):
    """A file could not be written: no space left on the device, a file-size limit, a
    read-only directory. Nothing was left under the file's final name (the writes are
    atomic, :mod:`hissd.io`), and the file that was there before, if any, is intact."""


class NonFiniteError(HissdError):
    """A training run produced a NaN or an infinite value and was stopped there."""


# what a failed write tells the user, by errno (os.strerror's words are longer and vary)
WRITE_FAILURES = {
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EFBIG: "file too large (a file-size limit)",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied (a read-only directory?)",
    errno.EPERM: "operation not permitted",
}


def write_failure(path: str | os.PathLike, error: OSError) -> WriteError:
    """The one-line error of a write to ``path`` that failed with ``error``."""
    cause = WRITE_FAILURES.get(error.errno) or error.strerror or str(error)
    return WriteError(f"{path}: cannot write it: {cause}")


@contextlib.contextmanager
def writing(path: str | os.PathLike) -> Iterator[None]:
    """Turn an ``OSError`` of the block (a write to ``path``) into a :class:`WriteError`."""
    try:
        yield
    except OSError as error:
        raise write_failure(path, error) from None
