"""Offline datasets: the HDF5 episode format, reading the authors' data, dataset cards.

Importing this package is cheap: the SMAX map table (and jaxmarl) is loaded only when a
file's task has to be looked up.
"""

from hissd.data.cards import card_path, dataset_card, write_card
from hissd.data.format import (
    EPISODE_FIELDS,
    FIELDS,
    PYMARL_LAYOUT,
    QUALITIES,
    SMAX_LAYOUT,
    STEP_FIELDS,
    ChecksumMismatchError,
    CorruptFileError,
    DatasetError,
    DatasetInfo,
    DatasetNotFoundError,
    DatasetSummary,
    DtypeMismatchError,
    EpisodeData,
    InconsistentDataError,
    LayoutMismatchError,
    MissingFieldError,
    ShapeMismatchError,
    TaskMismatchError,
    check_smax_layout,
    compute_checksum,
    read_dataset,
    read_pymarl_dir,
    write_dataset,
)

__all__ = [
    "EPISODE_FIELDS",
    "FIELDS",
    "PYMARL_LAYOUT",
    "QUALITIES",
    "SMAX_LAYOUT",
    "STEP_FIELDS",
    "ChecksumMismatchError",
    "CorruptFileError",
    "DatasetError",
    "DatasetInfo",
    "DatasetNotFoundError",
    "DatasetSummary",
    "DtypeMismatchError",
    "EpisodeData",
    "InconsistentDataError",
    "LayoutMismatchError",
    "MissingFieldError",
    "ShapeMismatchError",
    "TaskMismatchError",
    "card_path",
    "check_smax_layout",
    "compute_checksum",
    "dataset_card",
    "read_dataset",
    "read_pymarl_dir",
    "write_card",
    "write_dataset",
]
