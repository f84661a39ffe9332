"""Opening and reading HDF5 files so that every h5py failure becomes a one-line
:class:`~hissd.data.errors.DatasetError` naming the file and the field."""

from __future__ import annotations

import contextlib
import io
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from hissd.data.episodes import format_shape
from hissd.data.errors import (
    CorruptFileError,
    DatasetError,
    DatasetNotFoundError,
    MissingFieldError,
)
from hissd.io import atomic_write_bytes

# Filter settings by name, for the writers (hissd.data.hdf5.write_dataset,
# hissd.mamujoco.data.write_continuous_dataset) and benchmarks/dataset_io.py.
# Every one is combined with fletcher32 (see the module docstring).
COMPRESSIONS: dict[str, dict[str, Any]] = {
    "gzip-1": {"compression": "gzip", "compression_opts": 1, "shuffle": True},
    "gzip-4": {"compression": "gzip", "compression_opts": 4, "shuffle": True},
    "lzf": {"compression": "lzf", "shuffle": True},
    "none": {},
}
# gzip level 4 with shuffle, by benchmarks/results/dataset_io.md (2000 9m_vs_10m expert
# battles, compact, one core): the smallest file (50 MB; gzip-1 56, LZF 79, none 645) and
# the fastest compressed read (2.9 s verified; gzip-1 3.3, LZF 5.0, none 2.5: reading is
# mostly the sha256 and the copy, not inflating). Writing costs 1.3 s more than gzip-1,
# once per file. gzip is also the one filter every HDF5 build reads; LZF needs h5py's.
COMPRESSION = "gzip-4"

# Attribute holding the step count the arrays had before write_dataset cut them (usually
# episode_limit + 1). Informational only: files without it (written before the cut) read
# the same way, and the reader never pads back to it.
PADDED_STEPS_ATTR = "padded_steps"


class ReadingErrors:
    """Maps h5py's exceptions while reading one file to :class:`CorruptFileError`."""

    def __init__(self, path: Path):
        self.path = path
        self.field: str | None = None

    def __enter__(self) -> ReadingErrors:
        return self

    def __exit__(self, kind: type | None, error: BaseException | None, trace: Any) -> bool:
        if error is None or isinstance(error, DatasetError):
            return False
        # h5py reports a damaged file as OSError (open, bad chunk, fletcher32 failure),
        # sometimes KeyError/RuntimeError (a damaged object header) or ValueError.
        if isinstance(error, OSError | KeyError | RuntimeError | ValueError | TypeError):
            what = "reading it" if self.field is None else "decoding this field"
            raise CorruptFileError(
                self.path, self.field, f"expected readable HDF5, {what} failed: {error}"
            ) from error
        return False


@contextlib.contextmanager
def new_hdf5(path: str | Path, **options: Any) -> Iterator[h5py.File]:
    """A new HDF5 file to fill in the block, built in memory and written to ``path``
    atomically when the block ends (``options``: ``h5py.File``'s, e.g. ``libver``).

    Why in memory: the HDF5 library, meeting a full disk or a file-size limit in the
    middle of a file, can leave its state broken and crash the process on close (a
    segmentation fault, seen under ``ulimit -f``). Writing the finished bytes in one
    :func:`~hissd.io.atomic_write_bytes` turns any such failure into one
    :class:`~hissd.errors.WriteError` naming the path and the cause, with nothing left
    under the final name. The files are compressed, so memory holds their compressed size.
    """
    buffer = io.BytesIO()
    with h5py.File(buffer, "w", **options) as handle:
        yield handle
    atomic_write_bytes(path, buffer.getbuffer())


def open_hdf5(path: Path) -> h5py.File:
    """Open ``path`` read-only; a missing, directory or non-HDF5 path is a DatasetError."""
    if not path.exists():
        raise DatasetNotFoundError(path, None, "expected a dataset file, found nothing")
    if path.is_dir():
        raise DatasetError(
            path, None, "expected an HDF5 file, got a directory (use read_pymarl_dir for one)"
        )
    try:
        return h5py.File(path, "r")
    except OSError as error:
        raise CorruptFileError(path, None, f"expected an HDF5 file, cannot open it: {error}") from (
            error
        )


def require_fields(
    handle: h5py.File, path: Path, fields: Mapping[str, tuple[np.dtype, tuple[str, ...]]]
) -> None:
    present = set(handle.keys())
    for name, (dtype, symbols) in fields.items():
        if name not in present or not isinstance(handle[name], h5py.Dataset):
            raise MissingFieldError(
                path,
                name,
                f"expected a dataset {format_shape(symbols)} {dtype}, not in the file "
                f"(it has {', '.join(sorted(present)) or 'nothing'})",
            )
