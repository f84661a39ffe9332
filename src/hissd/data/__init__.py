"""Offline datasets: the episode arrays (``episodes``), their metadata (``info``), our
HDF5 files (``hdf5``), the authors' PyMARL files (``pymarl``), dataset cards
(``cards``, imported from there: they describe MaMuJoCo's files too),
where a task set's files live and loading them for training (``catalog``) and the sampler
(``sampler``).

Importing this package is cheap: the SMAX map table (and jaxmarl) is loaded only when a
file's task has to be looked up.
"""

from hissd.data.catalog import dataset_path, load_source_datasets
from hissd.data.episodes import (
    EPISODE_FIELDS,
    FIELDS,
    QUALITIES,
    STEP_FIELDS,
    DatasetSummary,
    EpisodeData,
    compute_checksum,
)
from hissd.data.errors import (
    ChecksumMismatchError,
    CorruptFileError,
    DatasetError,
    DatasetNotFoundError,
    DtypeMismatchError,
    InconsistentDataError,
    LayoutMismatchError,
    MissingFieldError,
    ShapeMismatchError,
    TaskMismatchError,
)
from hissd.data.hdf5 import (
    check_layout,
    check_smax_layout,
    read_dataset,
    read_info,
    write_dataset,
)
from hissd.data.info import DatasetInfo
from hissd.data.pymarl import read_pymarl_dir
from hissd.layouts import PYMARL_LAYOUT, SMAX_LAYOUT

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
    "check_layout",
    "check_smax_layout",
    "compute_checksum",
    "dataset_path",
    "load_source_datasets",
    "read_dataset",
    "read_info",
    "read_pymarl_dir",
    "write_dataset",
]
