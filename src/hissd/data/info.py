"""A dataset's metadata (:class:`DatasetInfo`) and its encoding as HDF5 attributes."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from hissd import __version__ as HISSD_VERSION
from hissd.data.episodes import DatasetSummary
from hissd.data.errors import CorruptFileError, MissingFieldError
from hissd.layouts import SMAX_LAYOUT

FORMAT_NAME = "hissd-episodes"
FORMAT_VERSION = 1


def _jaxmarl_version() -> str:
    # The installed distribution's version: importing jaxmarl itself takes seconds.
    try:
        return "jaxmarl " + metadata.version("jaxmarl")
    except metadata.PackageNotFoundError:
        return "unknown"


@dataclass(frozen=True)
class DatasetInfo:
    """The metadata of a dataset, stored as the HDF5 file's attributes.

    Attributes:
        task: the map name, e.g. ``"3m"``.
        quality: one of :data:`QUALITIES` for our files; whatever the source says otherwise.
        layout: the observation layout, :data:`SMAX_LAYOUT` or :data:`PYMARL_LAYOUT`.
        behaviour_policy: what produced the episodes, in words.
        behaviour_checkpoint: the behaviour policy's checkpoint (a path or an id).
        behaviour_family: the behaviour-policy family (:mod:`hissd.behavior.families`:
            ``independent`` or ``shared``), ``""`` for data from elsewhere or collected
            before families were named.
        behaviour_initialisation: the behaviour policy's whole initialisation history in
            words (from scratch, or which maps' runs it was fine-tuned from).
        seed: the seed the episodes were collected with (-1 when unknown).
        smax_version: the environment's version (``"jaxmarl 0.2.0"``).
        hissd_version: the version of this package that wrote the file.
        win_known: whether ``won`` is a fact of the source; when False it is all False.
        summary: statistics of the arrays; filled in by :func:`write_dataset`.
        checksum: sha256 (hex) of the arrays (:func:`compute_checksum`); filled in by
            :func:`write_dataset`.
        extras: further JSON-serialisable notes (how a field was derived, the source files).
        source: where the dataset was read from; not stored, not compared.
    """

    task: str
    quality: str
    layout: str = SMAX_LAYOUT
    behaviour_policy: str = ""
    behaviour_checkpoint: str = ""
    behaviour_family: str = ""
    behaviour_initialisation: str = ""
    seed: int = -1
    smax_version: str = field(default_factory=_jaxmarl_version)
    hissd_version: str = HISSD_VERSION
    win_known: bool = True
    summary: DatasetSummary | None = None
    checksum: str = ""
    extras: Mapping[str, Any] = field(default_factory=dict)
    source: str = field(default="", compare=False)


_TEXT_ATTRS = (
    "task",
    "quality",
    "layout",
    "behaviour_policy",
    "behaviour_checkpoint",
    "behaviour_family",  # absent from files written before families were named
    "behaviour_initialisation",
    "smax_version",
    "hissd_version",
    "checksum",
)
_REQUIRED_ATTRS = ("format", "format_version", "task", "quality", "layout", "checksum")


def fixed_text(text: str) -> np.ndarray:
    # Fixed-length strings live in the object header, which (libver v110+) carries a
    # checksum. h5py's default variable-length strings live in the global heap, which has
    # none: a flipped byte there silently changes the text, or its length, and HDF5 may
    # then hang allocating it.
    raw = text.encode("utf-8")
    return np.array(raw, dtype=f"S{max(len(raw), 1)}")


def info_to_attrs(info: DatasetInfo) -> dict[str, Any]:
    attrs: dict[str, Any] = {"format": fixed_text(FORMAT_NAME), "format_version": FORMAT_VERSION}
    attrs.update({name: fixed_text(str(getattr(info, name))) for name in _TEXT_ATTRS})
    attrs["seed"] = np.int64(info.seed)
    attrs["win_known"] = np.bool_(info.win_known)
    # Nested values are JSON text: HDF5 attributes have no dictionaries.
    summary = None if info.summary is None else dataclasses.asdict(info.summary)
    attrs["summary"] = fixed_text(json.dumps(summary, sort_keys=True))
    attrs["extras"] = fixed_text(json.dumps(dict(info.extras), sort_keys=True))
    return attrs


def attr_text(value: Any) -> str:
    if isinstance(value, np.ndarray) and value.shape == ():
        value = value[()]
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


def info_from_attrs(attrs: Mapping[str, Any], path: Path) -> DatasetInfo:
    for name in _REQUIRED_ATTRS:
        if name not in attrs:
            raise MissingFieldError(path, f"attrs[{name!r}]", "expected this attribute")
    if attr_text(attrs["format"]) != FORMAT_NAME:
        raise CorruptFileError(
            path,
            "attrs['format']",
            f"expected {FORMAT_NAME!r}, got {attr_text(attrs['format'])!r}",
        )
    if int(attrs["format_version"]) > FORMAT_VERSION:
        raise CorruptFileError(
            path,
            "attrs['format_version']",
            f"expected <= {FORMAT_VERSION}, got {int(attrs['format_version'])} "
            "(written by a newer hissd)",
        )
    values: dict[str, Any] = {
        name: attr_text(attrs[name]) for name in _TEXT_ATTRS if name in attrs
    }
    if "seed" in attrs:
        values["seed"] = int(attrs["seed"])
    if "win_known" in attrs:
        values["win_known"] = bool(attrs["win_known"])
    for name in ("summary", "extras"):
        if name not in attrs:
            continue
        try:
            decoded = json.loads(attr_text(attrs[name]))
        except json.JSONDecodeError as error:
            raise CorruptFileError(path, f"attrs[{name!r}]", f"expected JSON ({error})") from None
        if name == "summary" and decoded is not None:
            try:
                decoded = DatasetSummary(**decoded)
            except TypeError as error:
                raise CorruptFileError(
                    path, "attrs['summary']", f"expected the summary's fields ({error})"
                ) from None
        values[name] = decoded
    return DatasetInfo(**values, source=str(path))

