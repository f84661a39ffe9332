"""Where a task set's datasets live: ``<data_dir>/<task>/<quality>.h5`` (card beside it),
and loading a task set's source datasets for training.

Collection (:mod:`hissd.behavior.collect`) writes these paths; the trainer, the sweep and
the CLI read them. Nothing here collects or trains.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from hissd.data.episodes import QUALITIES, EpisodeData
from hissd.data.errors import DatasetNotFoundError
from hissd.data.hdf5 import read_dataset

if TYPE_CHECKING:
    from hissd.envs.maps import MapSpec
    from hissd.envs.task_sets import TaskSet


def dataset_path(data_dir: str | os.PathLike[str], task: str, quality: str) -> Path:
    """The file of one task's dataset of one quality."""
    return Path(data_dir) / task / f"{quality}.h5"


def load_source_datasets(
    task_set: TaskSet | str, quality: str, data_dir: str | os.PathLike[str]
) -> list[tuple[MapSpec, EpisodeData]]:
    """``(map, episodes)`` of every source task of ``task_set``, each read and checked
    against its map (:func:`~hissd.data.hdf5.read_dataset`).

    Raises:
        DatasetNotFoundError: naming the first missing file and the command that writes it.
        DatasetError: a file that does not hold that task's data.
    """
    from hissd.envs import get_map, get_task_set

    if isinstance(task_set, str):
        task_set = get_task_set(task_set)
    if quality not in QUALITIES:
        raise DatasetNotFoundError(
            data_dir, "quality", f"expected one of {', '.join(QUALITIES)}, got {quality!r}"
        )
    datasets = []
    for name in task_set.source:
        path = dataset_path(data_dir, name, quality)
        if not path.exists():
            raise DatasetNotFoundError(
                path, None, f"no {quality} dataset for {name}; collect it with "
                f"`hissd data collect --task-set {task_set.name} --quality {quality}`",
            )  # fmt: skip
        spec = get_map(name)
        data, _ = read_dataset(path, spec)
        datasets.append((spec, data))
    return datasets
