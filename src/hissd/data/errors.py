"""Dataset errors: every problem with a dataset file is a :class:`DatasetError` whose
one-line message names the file, the field and what was expected."""

from __future__ import annotations

import os

from hissd.errors import HissdError


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


class DatasetError(HissdError):
    """Any problem with a dataset file. The message is one line: file, field, expectation.

    Attributes:
        path: the file (or ``<EpisodeData>`` for arrays in memory).
        field: the offending field (a dataset key, ``attrs['...']``, ``layout``, ...), or
            ``None`` when the whole file is at fault.
    """

    def __init__(self, path: str | os.PathLike[str], field: str | None, message: str):
        self.path = str(path)
        self.field = field
        where = self.path if field is None else f"{self.path}: field {field!r}"
        super().__init__(_one_line(f"{where}: {message}"))


class DatasetNotFoundError(DatasetError):
    """The path does not exist, or a directory holds no part files."""


class MissingFieldError(DatasetError):
    """A required dataset key or attribute is absent."""


class ShapeMismatchError(DatasetError):
    """A field's shape disagrees with the other fields or with the task's sizes."""


class DtypeMismatchError(DatasetError):
    """A field's dtype cannot be cast to the format's dtype without changing its kind."""


class ChecksumMismatchError(DatasetError):
    """The decoded arrays are not the ones whose checksum the file records."""


class CorruptFileError(DatasetError):
    """HDF5 cannot open or decode the file: truncated, damaged, or not HDF5 at all."""


class LayoutMismatchError(DatasetError):
    """The observations are not in the SMAX unit-list layout the task needs."""


class TaskMismatchError(DatasetError):
    """The file's task is not a known map, or is not the task it was read for."""


class InconsistentDataError(DatasetError):
    """The arrays break the episode convention (filled mask, lengths, returns, wins)."""

