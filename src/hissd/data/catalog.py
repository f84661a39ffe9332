"""Where a task set's datasets live and loading them for training.

Two formats: ours, ``<data_dir>/<task>/<quality>.h5`` (card beside it), which collection
(:mod:`hissd.behavior.collect`, :mod:`hissd.mamujoco.collect`) writes, for SMAX maps
and MaMuJoCo tasks alike (:func:`hissd.mamujoco.data.read_mujoco_datasets`); and the
authors' (ODIS/PyMARL),
``<data_dir>/<task>/<quality>/part_*.h5`` of SMAC observations
(:func:`~hissd.data.pymarl.read_pymarl_dir`). One training run takes one observation
layout: its datasets are either SMAX's or SMAC's. The trainer, the sweep and the CLI read
these paths; nothing here collects or trains.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from hissd.data.episodes import QUALITIES, EpisodeData, check_against_spec
from hissd.data.errors import DatasetNotFoundError, LayoutMismatchError, TaskMismatchError
from hissd.data.hdf5 import read_dataset
from hissd.data.pymarl import read_pymarl_dir
from hissd.envs import get_map, get_task_set
from hissd.envs.maps import UnknownMapError
from hissd.envs.smac_maps import get_smac_map, with_state_size
from hissd.layouts import PYMARL_LAYOUT, SMAX_LAYOUT

if TYPE_CHECKING:
    from hissd.envs.maps import MapSpec
    from hissd.envs.smac_maps import SmacMapSpec
    from hissd.envs.task_sets import TaskSet

# "hissd": our files; "pymarl": the authors' ODIS/PyMARL directory tree
DATA_FORMATS = ("hissd", "pymarl")


def parse_data_option(text: str) -> tuple[str, str]:
    """``pymarl:DIR`` or ``hissd:DIR`` (or a bare ``DIR``, ours) as ``(format, DIR)``."""
    prefix, sep, rest = text.partition(":")
    if sep and prefix in DATA_FORMATS:
        return prefix, rest
    return "hissd", text


def dataset_path(data_dir: str | os.PathLike[str], task: str, quality: str) -> Path:
    """The file of one task's dataset of one quality."""
    return Path(data_dir) / task / f"{quality}.h5"


def load_source_datasets(
    task_set: TaskSet | str, quality: str, data_dir: str | os.PathLike[str]
) -> list[tuple[MapSpec | SmacMapSpec, EpisodeData]]:
    """``(map, episodes)`` of every source task of ``task_set`` in our files, each read and
    checked against its map (:func:`read_smax_datasets` in the ``hissd`` format).

    Raises:
        DatasetNotFoundError: naming the first missing file and the command that writes it.
        DatasetError: a file that does not hold that task's data.
    """
    return read_smax_datasets(task_set, quality, data_dir)[0]


def smac_spec_for(
    task: str, shapes: dict[str, tuple[int, ...]], where: str | os.PathLike[str]
) -> SmacMapSpec:
    """The SMAC map of ``task`` whose layout fits data of these field ``shapes``
    (a state recorded without last actions is recognised by its size).

    Raises:
        TaskMismatchError: the task is not a marine or stalker and zealot map.
        ShapeMismatchError: naming the field whose size does not fit SMAC's layout.
    """
    try:
        spec = get_smac_map(task)
    except UnknownMapError as error:
        raise TaskMismatchError(where, "task", str(error)) from None
    spec = with_state_size(spec, int(shapes["state"][-1]))
    check_against_spec(shapes, spec, where)
    return spec


def read_smax_datasets(
    task_set: TaskSet | str,
    quality: str,
    data_dir: str | os.PathLike[str],
    data_format: str = "hissd",
    tasks: Sequence[str] = (),
) -> tuple[list[tuple[MapSpec | SmacMapSpec, EpisodeData]], dict[str, str]]:
    """``(map, episodes)`` of every task of ``tasks`` (default: the task set's source
    tasks) in ``data_format`` (:data:`DATA_FORMATS`), each checked against its map, and
    each task's sha256 over its decoded arrays (task -> hex): the checksum reading the
    file verified the arrays against (the authors' files record none: computed as read),
    so a caller that records which data it used need not hash them again.

    Our files may hold SMAX or (converted) SMAC data; the authors' tree holds SMAC data.
    Either way all the datasets of a run must be in one layout. (MaMuJoCo task sets:
    :func:`hissd.mamujoco.data.read_mujoco_datasets`; the benchmark of a task set chooses,
    :func:`hissd.benchmarks.load_training_datasets`.)

    Raises:
        DatasetNotFoundError: naming the first missing file or directory.
        LayoutMismatchError: naming the first file whose layout is not the first file's.
        DatasetError: a file that does not hold that task's data.
    """
    if isinstance(task_set, str):
        task_set = get_task_set(task_set)
    if quality not in QUALITIES:
        raise DatasetNotFoundError(
            data_dir, "quality", f"expected one of {', '.join(QUALITIES)}, got {quality!r}"
        )
    datasets, checksums, first = [], {}, None
    for name in list(tasks) or list(task_set.source):
        if data_format == "pymarl":
            path = pymarl_dataset_dir(data_dir, name, quality)
            data, info = read_pymarl_dir(path)
        else:
            path = dataset_path(data_dir, name, quality)
            if not path.exists():
                which = f"--maps {name}" if tasks else f"--task-set {task_set.name}"
                raise DatasetNotFoundError(
                    path, None, f"no {quality} dataset for {name}; collect it with "
                    f"`hissd data collect {which} --quality {quality}`",
                )  # fmt: skip
            # a SMAX-layout file is checked against its own task's sizes here
            data, info = read_dataset(path)
        if info.task != name:
            raise TaskMismatchError(path, "task", f"expected {name!r}, got {info.task!r}")
        first = first or (path, info.layout)
        if info.layout != first[1]:
            raise LayoutMismatchError(
                path, "layout", f"expected {first[1]!r} like {first[0]} (one training run "
                f"takes one observation layout), got {info.layout!r}",
            )  # fmt: skip
        if info.layout == SMAX_LAYOUT:
            spec = get_map(name)  # read_dataset checked the sizes against it
        elif info.layout == PYMARL_LAYOUT:
            spec = smac_spec_for(name, {k: a.shape for k, a in data.arrays().items()}, path)
        else:
            raise LayoutMismatchError(path, "layout", f"expected {SMAX_LAYOUT!r} or "
                                      f"{PYMARL_LAYOUT!r}, got {info.layout!r}")  # fmt: skip
        datasets.append((spec, data))
        checksums[name] = info.checksum
    return datasets, checksums


def pymarl_dataset_dir(data_dir: str | os.PathLike[str], task: str, quality: str) -> Path:
    """``<data_dir>/<task>/<quality>`` of the authors' tree (``medium_replay`` or
    ``medium-replay``, whichever is there).

    Raises:
        DatasetNotFoundError: when neither spelling is a directory.
    """
    root = Path(data_dir) / task
    for spelling in (quality, quality.replace("-", "_")):
        if (root / spelling).is_dir():
            return root / spelling
    raise DatasetNotFoundError(
        root / quality, None,
        f"no {quality} data for {task}; expected the ODIS layout "
        f"{Path(data_dir)}/<map>/<quality>/part_*.h5",
    )  # fmt: skip
