"""Our dataset files: one task and one quality as episode batches in HDF5.

A file holds the arrays of :class:`~hissd.data.episodes.EpisodeData` (the keys of the
field's common ODIS/PyMARL format plus three per-episode SMAX extras) and its
:class:`~hissd.data.info.DatasetInfo` as attributes. Nothing is pickled. The step
axis is stored cut to the file's longest episode plus its final observation, not padded
to the step limit; the reader accepts any number of steps, so files written padded (by
earlier versions) read unchanged.

Reading is strict: every failure is a :class:`~hissd.data.errors.DatasetError` (a
``ValueError``) with a one-line message naming the file, the field and what was expected.
Integrity is checked twice: every dataset is written with HDF5's fletcher32 filter, so a
damaged chunk fails to decode (``CorruptFileError``), and a sha256 over the decoded arrays
catches anything that still decodes (``ChecksumMismatchError``). Files are written to a
temporary file beside the target and renamed into place, so a crash never leaves half a
dataset.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING

import h5py
import numpy as np

from hissd.data.episodes import (
    FIELDS,
    QUALITIES,
    DatasetSummary,
    EpisodeData,
    bind_dims,
    check_against_spec,
    field_checksums,
)
from hissd.data.errors import (
    ChecksumMismatchError,
    DatasetError,
    InconsistentDataError,
    LayoutMismatchError,
    TaskMismatchError,
)
from hissd.data.h5files import (
    COMPRESSION,
    COMPRESSIONS,
    PADDED_STEPS_ATTR,
    ReadingErrors,
    new_hdf5,
    open_hdf5,
    require_fields,
)
from hissd.data.info import DatasetInfo, attr_text, fixed_text, info_from_attrs, info_to_attrs
from hissd.data.pymarl import infer_task_quality, read_pymarl_dir
from hissd.envs.maps import UnknownMapError, get_map
from hissd.layouts import PYMARL_LAYOUT, SMAX_LAYOUT

if TYPE_CHECKING:
    from hissd.envs.maps import MapSpec
    from hissd.envs.smac_maps import SmacMapSpec

def _spec_for(task: str, path: str | os.PathLike[str]) -> MapSpec:
    try:
        return get_map(task)
    except UnknownMapError as error:
        raise TaskMismatchError(path, "attrs['task']", str(error)) from None


def compact(data: EpisodeData) -> EpisodeData:
    """``data`` cut to ``T = max(episode_length) + 1`` steps (unchanged if already so).

    By the episode convention nothing is valid beyond ``t = episode_length`` (the final
    observation), so the cut keeps every real value; SMAX battles are far shorter than the
    step limit, and padding to it made the files mostly zeros.
    """
    steps = int(np.max(data.episode_length)) + 1 if data.num_episodes else data.max_len
    if steps >= data.max_len:
        return data
    return EpisodeData(**{
        name: array[:, :steps] if len(FIELDS[name][1]) > 1 else array
        for name, array in data.arrays().items()
    })  # fmt: skip


def write_dataset(
    path: str | os.PathLike[str],
    data: EpisodeData,
    info: DatasetInfo,
    compression: str = COMPRESSION,
) -> DatasetInfo:
    """Write ``data`` and ``info`` to an HDF5 file, atomically.

    The arrays are checked against the episode convention (:meth:`EpisodeData.validate`)
    and, for the SMAX layout, against the sizes of ``info.task``, then stored cut to the
    longest episode plus its final observation (:func:`compact`; the step count they
    arrived with is kept in the attribute :data:`PADDED_STEPS_ATTR`). The summary and the
    checksum are those of the arrays as stored, so :func:`read_dataset` verifies them.
    Each field is a fletcher32-checked dataset compressed with ``compression`` (a key of
    :data:`COMPRESSIONS`).

    Returns:
        ``info`` with ``summary``, ``checksum`` and ``source`` filled in.

    Raises:
        DatasetError: (a subclass) when the data or the info do not fit the format.
    """
    path = Path(path)
    if compression not in COMPRESSIONS:
        raise ValueError(
            f"unknown compression {compression!r}: expected one of {', '.join(COMPRESSIONS)}"
        )
    if data.num_episodes == 0:
        raise InconsistentDataError(path, None, "expected at least one episode")
    if info.layout == SMAX_LAYOUT and info.quality not in QUALITIES:
        raise DatasetError(
            path,
            "attrs['quality']",
            f"expected one of {', '.join(QUALITIES)}, got {info.quality!r}",
        )
    data.validate(path)
    if info.layout == SMAX_LAYOUT:
        shapes = {k: a.shape for k, a in data.arrays().items()}
        check_against_spec(shapes, _spec_for(info.task, path), path)
    padded_steps = data.max_len
    data = compact(data)
    checksum, per_field = field_checksums(data.arrays())
    info = dataclasses.replace(
        info,
        summary=DatasetSummary.of(data, info.win_known),
        checksum=checksum,
        source=str(path),
    )
    # libver v110+: superblock, object headers and chunk indexes carry checksums, so a
    # damaged header is detected as well as a damaged chunk.
    with new_hdf5(path, libver=("v110", "latest")) as handle:
        for name, array in data.arrays().items():
            dataset = handle.create_dataset(
                name, data=array, fletcher32=True, **COMPRESSIONS[compression]
            )
            dataset.attrs["sha256"] = fixed_text(per_field[name])
        handle.attrs.update(info_to_attrs(info))
        handle.attrs[PADDED_STEPS_ATTR] = np.int64(padded_steps)
    return info


def check_smax_layout(
    info: DatasetInfo, spec: MapSpec, path: str | os.PathLike[str] | None = None
) -> None:
    """Refuse a dataset whose observations are not in the SMAX unit-list layout.

    Raises:
        LayoutMismatchError: when ``info.layout`` is not :data:`SMAX_LAYOUT`; the message
            names the file (``path``, else ``info.source``) and the field ``layout``.
    """
    if info.layout != SMAX_LAYOUT:
        raise LayoutMismatchError(
            path or info.source or "<dataset>",
            "layout",
            f"expected {SMAX_LAYOUT!r}, got {info.layout!r} (such observations cannot be "
            f"tokenised for SMAX task {spec.name!r}, whose obs size is {spec.obs_size})",
        )


def check_layout(
    info: DatasetInfo, spec: MapSpec | SmacMapSpec, path: str | os.PathLike[str] | None = None
) -> None:
    """Refuse a dataset whose observation layout is not ``spec``'s (``spec.data_layout``:
    SMAX's for a :class:`~hissd.envs.maps.MapSpec`, SMAC's for a
    :class:`~hissd.envs.smac_maps.SmacMapSpec`).

    Raises:
        LayoutMismatchError: naming the file and the field ``layout``.
    """
    if spec.data_layout == SMAX_LAYOUT:
        check_smax_layout(info, spec, path)
    elif info.layout != spec.data_layout:
        raise LayoutMismatchError(
            path or info.source or "<dataset>", "layout",
            f"expected {spec.data_layout!r} for SMAC task {spec.name!r}, got {info.layout!r}",
        )  # fmt: skip


def read_info(path: str | os.PathLike[str]) -> DatasetInfo:
    """What one of our files says it holds (task, quality, layout, checksum, ...), from its
    attributes alone: nothing is decoded or verified (:func:`read_dataset` does that).

    Raises:
        DatasetError: a missing or unreadable file, or one without our attributes.
    """
    path = Path(path)
    with open_hdf5(path) as handle, ReadingErrors(path):
        return info_from_attrs(dict(handle.attrs), path)


def read_dataset(
    path: str | os.PathLike[str], spec: MapSpec | SmacMapSpec | None = None, verify: bool = True
) -> tuple[EpisodeData, DatasetInfo]:
    """Read and check a dataset file written by :func:`write_dataset`.

    Checks, in order: the file opens as HDF5; the attributes are there; every field is
    there with a castable dtype and N, T, K, ... agree across fields; the layout is
    SMAX's when ``spec`` is given; the sizes match ``spec`` (default: the map named by the
    file's task); the task is ``spec``'s; the arrays decode; their checksum (if ``verify``).

    An authors' PyMARL part file (no attributes) is read too, as :data:`PYMARL_LAYOUT`
    (see :func:`read_pymarl_dir`), but only with ``spec=None``. A MaMuJoCo file is
    refused: its benchmark reads it (:func:`hissd.benchmarks.read_dataset` reads any of
    our files by its layout).

    Raises:
        DatasetError: a subclass naming the file and the field, see the module docstring.
    """
    path = Path(path)
    with open_hdf5(path) as handle:
        return read_open_dataset(handle, path, spec, verify)


def read_open_dataset(
    handle: h5py.File, path: Path, spec: MapSpec | SmacMapSpec | None = None,
    verify: bool = True,
) -> tuple[EpisodeData, DatasetInfo]:  # fmt: skip
    """:func:`read_dataset` of the file ``path``, already open as ``handle`` (a reader
    that opened it to see its layout reads it without opening it again)."""
    with ReadingErrors(path) as reading:
        attrs = dict(handle.attrs)
        authors = not attrs  # the authors' part files carry no attributes at all
        layout = attr_text(attrs.get("layout", ""))
        if not authors and layout not in (SMAX_LAYOUT, PYMARL_LAYOUT):
            raise LayoutMismatchError(
                path, "layout", f"expected {SMAX_LAYOUT!r} or {PYMARL_LAYOUT!r}, got "
                f"{layout!r}: read it with hissd.benchmarks.read_dataset, which reads any of "
                "our files by its layout (`hissd data card` does)",
            )  # fmt: skip
        if not authors:
            return _read_smax(handle, attrs, path, spec, verify, reading)
    # the authors' files, told apart by having no attributes, are read by their own reader
    if spec is not None:
        task, quality = infer_task_quality(path.parent)
        info = DatasetInfo(task, quality, layout=PYMARL_LAYOUT, source=str(path))
        check_layout(info, spec)
    data, info = read_pymarl_dir(path)
    if spec is not None:
        check_against_spec({n: a.shape for n, a in data.arrays().items()}, spec, path)
    return data, info


def _read_smax(
    handle: h5py.File, attrs: dict, path: Path, spec: MapSpec | SmacMapSpec | None,
    verify: bool, reading: ReadingErrors,
) -> tuple[EpisodeData, DatasetInfo]:  # fmt: skip
    """:func:`read_dataset` of one of our SMAX (or converted SMAC) files, open."""
    info = info_from_attrs(attrs, path)
    require_fields(handle, path, FIELDS)
    shapes = {name: handle[name].shape for name in FIELDS}
    bind_dims(shapes, {name: handle[name].dtype for name in FIELDS}, path)
    if info.layout != SMAX_LAYOUT:
        if spec is not None:
            check_layout(info, spec, path)
            check_against_spec(shapes, spec, path)
    else:
        if spec is None:
            spec = _spec_for(info.task, path)
        check_against_spec(shapes, spec, path)
        if spec.name != info.task:
            raise TaskMismatchError(
                path, "attrs['task']", f"expected {spec.name!r}, got {info.task!r}"
            )
    arrays = {}
    stored_sums = {}
    for name in FIELDS:
        reading.field = name
        arrays[name] = handle[name][()]
        stored_sums[name] = attr_text(handle[name].attrs.get("sha256", ""))
    reading.field = None
    data = EpisodeData(**arrays)
    if verify:
        checksum, per_field = field_checksums(data.arrays())
        if checksum != info.checksum:
            changed = [n for n in FIELDS if stored_sums[n] and stored_sums[n] != per_field[n]]
            field_name = changed[0] if changed else "checksum"
            raise ChecksumMismatchError(
                path,
                field_name,
                f"expected sha256 {info.checksum}, got {checksum} (the decoded arrays differ "
                "from the ones written)",
            )
    return data, info

