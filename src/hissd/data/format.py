"""The offline dataset format: episode batches in HDF5, their metadata, and strict reading.

A dataset file holds one task and one quality (SPEC section 3) as episode-major arrays
padded to ``T = episode_limit + 1`` steps, in the keys of the field's common ODIS/PyMARL
format plus three per-episode SMAX extras (see :class:`EpisodeData`). The metadata
(:class:`DatasetInfo`) lives in the file's HDF5 attributes. Nothing is pickled.

Reading is strict: every failure is a :class:`DatasetError` (a ``ValueError``) with a
one-line message naming the file, the field and what was expected. Integrity is checked
twice: every dataset is written with HDF5's fletcher32 filter, so a damaged chunk fails to
decode (:class:`CorruptFileError`), and a sha256 over the decoded arrays catches anything
that still decodes (:class:`ChecksumMismatchError`). Files are written to a temporary file
beside the target and renamed into place, so a crash never leaves half a dataset.

The authors' data (ODIS, PyMARL episode batches ``<map>/<quality>[/<run>]/part_*.h5``) is
read by :func:`read_pymarl_dir`; its SMAC observations are not in the SMAX unit-list
layout, and :func:`check_smax_layout` refuses to hand them to a SMAX task.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import re
import secrets
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import h5py
import numpy as np

from hissd import __version__ as _HISSD_VERSION
from hissd.errors import HissdError

if TYPE_CHECKING:
    from hissd.envs.maps import MapSpec

# Observation layouts: ours (hissd.envs.tokens can split it into entity tokens) and SMAC's
# as recorded by PyMARL, which cannot be tokenised the same way.
SMAX_LAYOUT = "smax-unit-list-v1"
PYMARL_LAYOUT = "pymarl-smac"
QUALITIES = ("expert", "medium", "medium-expert", "medium-replay")

FORMAT_NAME = "hissd-episodes"
FORMAT_VERSION = 1

# SMAC scales rewards so that the best possible episode (every enemy killed, plus the win
# bonus) returns exactly this much (smac.env.StarCraft2Env(reward_scale_rate=20)).
SMAC_REWARD_SCALE = 20.0
_WIN_RETURN_TOLERANCE = 1e-3

# Field name -> (stored dtype, symbolic shape). The order is fixed: it is the order of the
# checksum and of the datasets in the file. Symbols: N episodes, T steps, K agents,
# O observation size, S state size, A actions; "1" is a literal trailing dimension.
STEP_FIELDS: dict[str, tuple[np.dtype, tuple[str, ...]]] = {
    "obs": (np.dtype(np.float32), ("N", "T", "K", "O")),
    "state": (np.dtype(np.float32), ("N", "T", "S")),
    "actions": (np.dtype(np.int64), ("N", "T", "K", "1")),
    "avail_actions": (np.dtype(np.int32), ("N", "T", "K", "A")),
    "reward": (np.dtype(np.float32), ("N", "T", "1")),
    "terminated": (np.dtype(np.uint8), ("N", "T", "1")),
    "filled": (np.dtype(np.int64), ("N", "T", "1")),
}
EPISODE_FIELDS: dict[str, tuple[np.dtype, tuple[str, ...]]] = {
    "won": (np.dtype(np.bool_), ("N",)),
    "episode_return": (np.dtype(np.float32), ("N",)),
    "episode_length": (np.dtype(np.int32), ("N",)),
}
FIELDS: dict[str, tuple[np.dtype, tuple[str, ...]]] = {**STEP_FIELDS, **EPISODE_FIELDS}

# Which MapSpec size each symbol must equal, for messages and for the task check.
_SPEC_DIMS = {"K": "num_allies", "O": "obs_size", "S": "state_size", "A": "num_actions"}

_GZIP_LEVEL = 4


# --------------------------------------------------------------------------- errors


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


# --------------------------------------------------------------------------- arrays


def _castable(src: np.dtype, dst: np.dtype) -> bool:
    # "Castable" means the same kind of number: any float into float32, any integer or
    # bool into an integer, 0/1 integers into bool. A string or object array never is.
    accepts = {"f": "fiub", "i": "iub", "u": "iub", "b": "biu"}
    return src.kind in accepts[dst.kind]


def _format_shape(symbols: Sequence[str], dims: Mapping[str, int] | None = None) -> str:
    dims = dims or {}
    return "(" + ", ".join(str(dims.get(s, s)) for s in symbols) + ")"


def _bind_dims(
    shapes: Mapping[str, tuple[int, ...]],
    dtypes: Mapping[str, np.dtype],
    where: str | os.PathLike[str],
    fields: Mapping[str, tuple[np.dtype, tuple[str, ...]]] = FIELDS,
) -> dict[str, int]:
    """Check dtypes and that all fields agree on N, T, K, O, S, A; return those sizes."""
    dims: dict[str, int] = {}
    bound_by: dict[str, str] = {}
    for name, (dtype, symbols) in fields.items():
        if not _castable(np.dtype(dtypes[name]), dtype):
            raise DtypeMismatchError(
                where, name, f"expected dtype {dtype} (or castable), got {np.dtype(dtypes[name])}"
            )
        shape = tuple(int(d) for d in shapes[name])
        if len(shape) != len(symbols):
            raise ShapeMismatchError(
                where,
                name,
                f"expected {len(symbols)} dimensions {_format_shape(symbols, dims)}, "
                f"got shape {shape}",
            )
        for symbol, size in zip(symbols, shape, strict=True):
            if symbol == "1":
                expected = 1
            elif symbol in dims:
                expected = dims[symbol]
            else:
                dims[symbol], bound_by[symbol] = size, name
                continue
            if size != expected:
                source = (
                    f" ({symbol}={expected} from field {bound_by[symbol]!r})"
                    if (symbol in bound_by)
                    else ""
                )
                raise ShapeMismatchError(
                    where,
                    name,
                    f"expected shape {_format_shape(symbols, dims)}{source}, got {shape}",
                )
    return dims


def _check_against_spec(
    shapes: Mapping[str, tuple[int, ...]], spec: MapSpec, where: str | os.PathLike[str]
) -> None:
    """Check the task-dependent sizes (K, O, S, A) against a map's :class:`MapSpec`."""
    expected = {symbol: int(getattr(spec, attr)) for symbol, attr in _SPEC_DIMS.items()}
    for name, (_, symbols) in STEP_FIELDS.items():
        shape = tuple(int(d) for d in shapes[name])
        for symbol, size in zip(symbols, shape, strict=True):
            if symbol in expected and size != expected[symbol]:
                raise ShapeMismatchError(
                    where,
                    name,
                    f"expected shape {_format_shape(symbols, expected)} for task "
                    f"{spec.name!r} ({symbol} = {_SPEC_DIMS[symbol]} = {expected[symbol]}), "
                    f"got {shape}",
                )


@dataclass(frozen=True, eq=False)
class EpisodeData:
    """A batch of episodes, episode-major, padded to ``T = episode_limit + 1`` steps.

    PyMARL's convention: ``obs``, ``state`` and ``avail_actions`` are valid for
    ``t = 0..len`` (the observation after the last transition included), the transition
    fields (``actions``, ``reward``, ``terminated``) for ``t < len``, and ``filled[t] = 1``
    exactly for ``t < len``. Padding is zeros. ``terminated`` is 1 at ``t = len - 1`` when
    the battle ended by a win or a loss, 0 when the time limit cut it off.

    Arrays are cast on construction to the stored dtypes (a float64 ``obs`` becomes
    float32); a dtype of another kind raises :class:`DtypeMismatchError` and inconsistent
    shapes :class:`ShapeMismatchError`. :meth:`validate` checks the episode convention.

    Attributes:
        obs: ``[N, T, K, obs]`` float32, per-agent observations.
        state: ``[N, T, S]`` float32, global state.
        actions: ``[N, T, K, 1]`` int64, the action each agent took.
        avail_actions: ``[N, T, K, A]`` int32, 1 where an action was available.
        reward: ``[N, T, 1]`` float32, the team reward of each transition.
        terminated: ``[N, T, 1]`` uint8, see above.
        filled: ``[N, T, 1]`` int64, 1 for the real transitions.
        won: ``[N]`` bool, whether the episode was a win.
        episode_return: ``[N]`` float32, the sum of the episode's rewards.
        episode_length: ``[N]`` int32, the episode's number of transitions (``len``).
    """

    obs: np.ndarray
    state: np.ndarray
    actions: np.ndarray
    avail_actions: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    filled: np.ndarray
    won: np.ndarray
    episode_return: np.ndarray
    episode_length: np.ndarray

    def __post_init__(self) -> None:
        where = "<EpisodeData>"
        for name, (dtype, _) in FIELDS.items():
            array = np.asarray(getattr(self, name))
            if not _castable(array.dtype, dtype):
                raise DtypeMismatchError(
                    where, name, f"expected dtype {dtype} (or castable), got {array.dtype}"
                )
            object.__setattr__(self, name, np.ascontiguousarray(array, dtype=dtype))
        arrays = self.arrays()
        _bind_dims(
            {k: a.shape for k, a in arrays.items()}, {k: a.dtype for k, a in arrays.items()}, where
        )

    @property
    def num_episodes(self) -> int:
        """N, the number of episodes."""
        return int(self.obs.shape[0])

    @property
    def max_len(self) -> int:
        """T, the padded number of steps (``episode_limit + 1``); episodes have ``len < T``."""
        return int(self.obs.shape[1])

    @property
    def num_agents(self) -> int:
        """K, the number of controlled agents."""
        return int(self.obs.shape[2])

    def __len__(self) -> int:
        return self.num_episodes

    def arrays(self) -> dict[str, np.ndarray]:
        """Every field by name, in the format's fixed order."""
        return {name: getattr(self, name) for name in FIELDS}

    def select(self, indices: np.ndarray | Sequence[int] | slice) -> EpisodeData:
        """The episodes at ``indices`` (integers, a boolean mask or a slice), as a copy."""
        if not isinstance(indices, slice):
            indices = np.asarray(indices)
            if indices.dtype != np.bool_:
                indices = indices.astype(np.int64)
        return EpisodeData(**{k: np.array(a[indices]) for k, a in self.arrays().items()})

    @classmethod
    def concatenate(cls, parts: Sequence[EpisodeData]) -> EpisodeData:
        """Join datasets of one task episode-wise (medium-expert is medium + expert).

        Parts padded to different ``T`` are zero-padded to the longest, which keeps the
        convention. Other sizes (agents, observation, state, actions) must agree.

        Raises:
            ShapeMismatchError: when the parts' agent, observation, state or action sizes
                differ, or ``parts`` is empty.
        """
        if not parts:
            raise ShapeMismatchError("<EpisodeData>", None, "concatenate needs at least one part")
        steps = max(p.max_len for p in parts)
        first = parts[0].arrays()
        joined = {}
        for name, (_, symbols) in FIELDS.items():
            pieces = []
            for i, part in enumerate(parts):
                array = getattr(part, name)
                if array.shape[2:] != first[name].shape[2:]:
                    raise ShapeMismatchError(
                        "<EpisodeData>",
                        name,
                        f"concatenate: part {i} has shape {array.shape}, part 0 has "
                        f"{first[name].shape}; only N and T may differ",
                    )
                if len(symbols) > 1 and array.shape[1] < steps:
                    pad = [(0, 0)] * array.ndim
                    pad[1] = (0, steps - array.shape[1])
                    array = np.pad(array, pad)
                pieces.append(array)
            joined[name] = np.concatenate(pieces, axis=0)
        return cls(**joined)

    def validate(self, where: str | os.PathLike[str] = "<EpisodeData>") -> None:
        """Check the episode convention (see the class docstring).

        Raises:
            InconsistentDataError: naming the field and the first offending episode.
        """

        def fail(name: str, episodes: np.ndarray, expectation: str) -> None:
            bad = np.flatnonzero(episodes)
            if bad.size:
                raise InconsistentDataError(
                    where, name, f"{expectation}; violated by {bad.size} episode(s), first {bad[0]}"
                )

        steps = np.arange(self.max_len)
        length = self.episode_length.astype(np.int64)
        fail(
            "episode_length",
            (length < 0) | (length >= self.max_len),
            f"expected 0 <= episode_length < T = {self.max_len}",
        )
        inside = steps[None, :] < length[:, None]
        fail(
            "filled",
            (self.filled[..., 0] != inside).any(axis=1),
            "expected filled[t] = 1 exactly for t < episode_length",
        )
        last = np.zeros_like(inside)
        has_steps = length > 0
        last[np.flatnonzero(has_steps), length[has_steps] - 1] = True
        fail(
            "terminated",
            ((self.terminated[..., 0] != 0) & ~last).any(axis=1)
            | (self.terminated[..., 0] > 1).any(axis=1),
            "expected terminated in {0, 1} and nonzero only at t = episode_length - 1",
        )
        ended = (self.terminated[..., 0] != 0).any(axis=1)
        fail("won", self.won & ~ended, "expected a won episode to be terminated")
        returns = (self.reward[..., 0].astype(np.float64) * inside).sum(axis=1)
        fail(
            "episode_return",
            ~np.isclose(self.episode_return, returns, rtol=1e-4, atol=1e-3),
            "expected episode_return = sum of reward over filled steps",
        )
        num_actions = self.avail_actions.shape[-1]
        acted = self.actions[..., 0]
        fail(
            "actions",
            (((acted < 0) | (acted >= num_actions)) & inside[..., None]).any(axis=(1, 2)),
            f"expected actions in [0, {num_actions}) at filled steps",
        )


# --------------------------------------------------------------------------- metadata


@dataclass(frozen=True)
class DatasetSummary:
    """Summary statistics of a dataset, as on its card.

    ``win_rate`` is ``None`` when the source does not say which episodes were won.
    """

    num_episodes: int
    return_mean: float
    return_std: float
    win_rate: float | None
    length_mean: float
    length_min: int
    length_max: int

    @classmethod
    def of(cls, data: EpisodeData, win_known: bool = True) -> DatasetSummary:
        """Compute the summary of ``data`` (which must hold at least one episode)."""
        returns = data.episode_return.astype(np.float64)
        lengths = data.episode_length.astype(np.int64)
        return cls(
            num_episodes=data.num_episodes,
            return_mean=float(returns.mean()),
            return_std=float(returns.std()),
            win_rate=float(data.won.mean()) if win_known else None,
            length_mean=float(lengths.mean()),
            length_min=int(lengths.min()),
            length_max=int(lengths.max()),
        )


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
    seed: int = -1
    smax_version: str = field(default_factory=_jaxmarl_version)
    hissd_version: str = _HISSD_VERSION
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
    "smax_version",
    "hissd_version",
    "checksum",
)
_REQUIRED_ATTRS = ("format", "format_version", "task", "quality", "layout", "checksum")


def _fixed_text(text: str) -> np.ndarray:
    # Fixed-length strings live in the object header, which (libver v110+) carries a
    # checksum. h5py's default variable-length strings live in the global heap, which has
    # none: a flipped byte there silently changes the text, or its length, and HDF5 may
    # then hang allocating it.
    raw = text.encode("utf-8")
    return np.array(raw, dtype=f"S{max(len(raw), 1)}")


def _info_to_attrs(info: DatasetInfo) -> dict[str, Any]:
    attrs: dict[str, Any] = {"format": _fixed_text(FORMAT_NAME), "format_version": FORMAT_VERSION}
    attrs.update({name: _fixed_text(str(getattr(info, name))) for name in _TEXT_ATTRS})
    attrs["seed"] = np.int64(info.seed)
    attrs["win_known"] = np.bool_(info.win_known)
    # Nested values are JSON text: HDF5 attributes have no dictionaries.
    summary = None if info.summary is None else dataclasses.asdict(info.summary)
    attrs["summary"] = _fixed_text(json.dumps(summary, sort_keys=True))
    attrs["extras"] = _fixed_text(json.dumps(dict(info.extras), sort_keys=True))
    return attrs


def _attr_text(value: Any) -> str:
    if isinstance(value, np.ndarray) and value.shape == ():
        value = value[()]
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


def _info_from_attrs(attrs: Mapping[str, Any], path: Path) -> DatasetInfo:
    for name in _REQUIRED_ATTRS:
        if name not in attrs:
            raise MissingFieldError(path, f"attrs[{name!r}]", "expected this attribute")
    if _attr_text(attrs["format"]) != FORMAT_NAME:
        raise CorruptFileError(
            path,
            "attrs['format']",
            f"expected {FORMAT_NAME!r}, got {_attr_text(attrs['format'])!r}",
        )
    if int(attrs["format_version"]) > FORMAT_VERSION:
        raise CorruptFileError(
            path,
            "attrs['format_version']",
            f"expected <= {FORMAT_VERSION}, got {int(attrs['format_version'])} "
            "(written by a newer hissd)",
        )
    values: dict[str, Any] = {
        name: _attr_text(attrs[name]) for name in _TEXT_ATTRS if name in attrs
    }
    if "seed" in attrs:
        values["seed"] = int(attrs["seed"])
    if "win_known" in attrs:
        values["win_known"] = bool(attrs["win_known"])
    for name in ("summary", "extras"):
        if name not in attrs:
            continue
        try:
            decoded = json.loads(_attr_text(attrs[name]))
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


# --------------------------------------------------------------------------- checksum


def _checksums(arrays: Mapping[str, np.ndarray]) -> tuple[str, dict[str, str]]:
    """The whole-dataset sha256 and one per field, in one pass over the bytes."""
    whole = hashlib.sha256()
    per_field = {}
    for name in FIELDS:
        array = np.ascontiguousarray(arrays[name])
        # Name, dtype and shape go in too, so a reshaped or recast array changes the sum.
        header = f"{name}|{array.dtype.str}|{array.shape}|".encode()
        one = hashlib.sha256(header)
        whole.update(header)
        payload = array.reshape(-1).view(np.uint8)
        one.update(payload)
        whole.update(payload)
        per_field[name] = one.hexdigest()
    return whole.hexdigest(), per_field


def compute_checksum(data: EpisodeData) -> str:
    """sha256 (hex) over every field in :data:`FIELDS` order: name, dtype, shape, bytes."""
    return _checksums(data.arrays())[0]


# --------------------------------------------------------------------------- writing


@contextlib.contextmanager
def _temporary_sibling(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path``, renamed onto it when the block succeeds.

    Same directory, so ``os.replace`` is an atomic rename on one filesystem. The name is
    fresh, so the file is created with the usual permissions (``mkstemp`` would make 0600).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        yield temporary
        with open(temporary, "rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)


def _spec_for(task: str, path: str | os.PathLike[str]) -> MapSpec:
    from hissd.envs.maps import UnknownMapError, get_map

    try:
        return get_map(task)
    except UnknownMapError as error:
        raise TaskMismatchError(path, "attrs['task']", str(error)) from None


def write_dataset(
    path: str | os.PathLike[str], data: EpisodeData, info: DatasetInfo
) -> DatasetInfo:
    """Write ``data`` and ``info`` to an HDF5 file, atomically.

    The arrays are checked against the episode convention (:meth:`EpisodeData.validate`)
    and, for the SMAX layout, against the sizes of ``info.task``; the summary and checksum
    are computed here. Each field is a gzip-compressed, fletcher32-checked dataset.

    Returns:
        ``info`` with ``summary``, ``checksum`` and ``source`` filled in.

    Raises:
        DatasetError: (a subclass) when the data or the info do not fit the format.
    """
    path = Path(path)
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
        _check_against_spec(shapes, _spec_for(info.task, path), path)
    checksum, per_field = _checksums(data.arrays())
    info = dataclasses.replace(
        info,
        summary=DatasetSummary.of(data, info.win_known),
        checksum=checksum,
        source=str(path),
    )
    # libver v110+: superblock, object headers and chunk indexes carry checksums, so a
    # damaged header is detected as well as a damaged chunk.
    with (
        _temporary_sibling(path) as temporary,
        h5py.File(temporary, "w-", libver=("v110", "latest")) as handle,
    ):
        for name, array in data.arrays().items():
            dataset = handle.create_dataset(
                name,
                data=array,
                compression="gzip",
                compression_opts=_GZIP_LEVEL,
                shuffle=True,
                fletcher32=True,
            )
            dataset.attrs["sha256"] = _fixed_text(per_field[name])
        handle.attrs.update(_info_to_attrs(info))
    return info


# --------------------------------------------------------------------------- reading


class _Reading:
    """Maps h5py's exceptions while reading one file to :class:`CorruptFileError`."""

    def __init__(self, path: Path):
        self.path = path
        self.field: str | None = None

    def __enter__(self) -> _Reading:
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


def _open(path: Path) -> h5py.File:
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


def _require_fields(
    handle: h5py.File, path: Path, fields: Mapping[str, tuple[np.dtype, tuple[str, ...]]]
) -> None:
    present = set(handle.keys())
    for name, (dtype, symbols) in fields.items():
        if name not in present or not isinstance(handle[name], h5py.Dataset):
            raise MissingFieldError(
                path,
                name,
                f"expected a dataset {_format_shape(symbols)} {dtype}, not in the file "
                f"(it has {', '.join(sorted(present)) or 'nothing'})",
            )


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


def read_dataset(
    path: str | os.PathLike[str], spec: MapSpec | None = None, verify: bool = True
) -> tuple[EpisodeData, DatasetInfo]:
    """Read and check a dataset file written by :func:`write_dataset`.

    Checks, in order: the file opens as HDF5; the attributes are there; every field is
    there with a castable dtype and N, T, K, ... agree across fields; the layout is
    SMAX's when ``spec`` is given; the sizes match ``spec`` (default: the map named by the
    file's task); the task is ``spec``'s; the arrays decode; their checksum (if ``verify``).

    An authors' PyMARL part file (no attributes) is read too, as :data:`PYMARL_LAYOUT`
    (see :func:`read_pymarl_dir`), but only with ``spec=None``.

    Raises:
        DatasetError: a subclass naming the file and the field, see the module docstring.
    """
    path = Path(path)
    with _open(path) as handle, _Reading(path):
        authors = not handle.attrs.keys()
    if authors:
        # The authors' part files carry no attributes at all.
        if spec is not None:
            task, quality = _infer_task_quality(path.parent)
            info = DatasetInfo(task, quality, layout=PYMARL_LAYOUT, source=str(path))
            check_smax_layout(info, spec)
        return read_pymarl_dir(path)
    with _open(path) as handle, _Reading(path) as reading:
        info = _info_from_attrs(dict(handle.attrs), path)
        _require_fields(handle, path, FIELDS)
        shapes = {name: handle[name].shape for name in FIELDS}
        _bind_dims(shapes, {name: handle[name].dtype for name in FIELDS}, path)
        if info.layout != SMAX_LAYOUT:
            if spec is not None:
                check_smax_layout(info, spec, path)
        else:
            if spec is None:
                spec = _spec_for(info.task, path)
            _check_against_spec(shapes, spec, path)
            if spec.name != info.task:
                raise TaskMismatchError(
                    path, "attrs['task']", f"expected {spec.name!r}, got {info.task!r}"
                )
        arrays = {}
        stored_sums = {}
        for name in FIELDS:
            reading.field = name
            arrays[name] = handle[name][()]
            stored_sums[name] = _attr_text(handle[name].attrs.get("sha256", ""))
        reading.field = None
    data = EpisodeData(**arrays)
    if verify:
        checksum, per_field = _checksums(data.arrays())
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


# --------------------------------------------------------------------------- authors' data

_PART = re.compile(r"part_(\d+)\.h5")
_PYMARL_WIN_RULE = (
    "derived: won = terminated at the last transition and return >= "
    f"{SMAC_REWARD_SCALE:g} - {_WIN_RETURN_TOLERANCE:g} (SMAC scales rewards so that a win, "
    "every enemy killed plus the win bonus, returns exactly the scale)"
)


def _normalise_quality(name: str) -> str:
    return name.replace("_", "-").lower()


def _infer_task_quality(directory: Path) -> tuple[str, str]:
    """``<map>/<quality>`` or ``<map>/<quality>/<run>``: the map and quality names."""
    if _normalise_quality(directory.name) in QUALITIES:
        return directory.parent.name, _normalise_quality(directory.name)
    if _normalise_quality(directory.parent.name) in QUALITIES:
        return directory.parent.parent.name, _normalise_quality(directory.parent.name)
    return directory.parent.name, _normalise_quality(directory.name)


def _part_files(path: Path) -> list[Path]:
    def number(file: Path) -> int:
        match = _PART.fullmatch(file.name)
        return int(match[1]) if match else -1

    if not path.exists():
        raise DatasetNotFoundError(path, None, "expected a directory of part_*.h5 files")
    if path.is_file():
        return [path]
    files = sorted(path.glob("part_*.h5"), key=number)
    if not files:
        # <map>/<quality>/<run>/part_*.h5: every run of the quality, in run order.
        files = sorted(path.glob("*/part_*.h5"), key=lambda f: (f.parent.name, number(f)))
    if not files:
        raise DatasetNotFoundError(
            path, None, "expected part_*.h5 files in it or in its run directories"
        )
    return files


def _read_pymarl_part(file: Path) -> dict[str, np.ndarray]:
    with _open(file) as handle, _Reading(file) as reading:
        _require_fields(handle, file, STEP_FIELDS)
        _bind_dims(
            {n: handle[n].shape for n in STEP_FIELDS},
            {n: handle[n].dtype for n in STEP_FIELDS},
            file,
            STEP_FIELDS,
        )
        arrays = {}
        for name, (dtype, _) in STEP_FIELDS.items():
            reading.field = name
            arrays[name] = np.asarray(handle[name][()], dtype=dtype)
    return arrays


def _from_pymarl(
    arrays: dict[str, np.ndarray], where: Path, derive_won: bool
) -> tuple[EpisodeData, dict[str, Any], bool]:
    """Convert PyMARL episode arrays to :class:`EpisodeData`, deriving the extras."""
    notes: dict[str, Any] = {}
    filled = arrays["filled"][..., 0] != 0
    reward = arrays["reward"][..., 0]
    terminated = arrays["terminated"][..., 0] != 0
    marked = filled.sum(axis=1)
    steps = np.arange(filled.shape[1])
    if (filled != (steps[None, :] < marked[:, None])).any():
        raise InconsistentDataError(where, "filled", "expected a prefix of ones in every episode")
    # PyMARL's runner writes one more step after the last transition (the final obs,
    # state and avail_actions) and marks it filled too, with no reward and not terminated.
    # Where every episode shows that, the episode has marked - 1 transitions.
    index = np.arange(len(marked))
    final = np.maximum(marked - 1, 0)
    pymarl_filled = bool(
        len(marked)
        and (marked >= 2).all()
        and (reward[index, final] == 0).all()
        and (~terminated[index, final]).all()
    )
    length = marked - 1 if pymarl_filled else marked
    notes["filled_convention"] = (
        "source marks the final observation step filled (PyMARL); normalised to t < len"
        if pymarl_filled
        else "source marks transitions only"
    )
    inside = steps[None, :] < length[:, None]
    outside = int((terminated & ~inside).sum())
    if outside:
        notes["terminated_outside_episode_dropped"] = outside
    terminated = terminated & inside
    returns = (reward.astype(np.float64) * inside).sum(axis=1)
    has_steps = length > 0
    ended = np.zeros(len(length), dtype=bool)
    ended[has_steps] = terminated[index[has_steps], length[has_steps] - 1]
    # Only trust the win rule when the returns look like SMAC's scaled rewards: unscaled
    # rewards run into the hundreds and would make every episode a "win".
    win_known = bool(derive_won and len(returns) and returns.max() <= 2 * SMAC_REWARD_SCALE)
    if win_known:
        won = ended & (returns >= SMAC_REWARD_SCALE - _WIN_RETURN_TOLERANCE)
        notes["won"] = _PYMARL_WIN_RULE
    else:
        won = np.zeros(len(length), dtype=bool)
        notes["won"] = "unknown: the source records no outcome; stored as all False"
    notes["terminated"] = "as stored by the source (PyMARL/ODIS may mark time-limit ends)"
    data = EpisodeData(
        obs=arrays["obs"],
        state=arrays["state"],
        actions=arrays["actions"],
        avail_actions=arrays["avail_actions"],
        reward=arrays["reward"],
        terminated=terminated[..., None],
        filled=inside[..., None],
        won=won,
        episode_return=returns,
        episode_length=length,
    )
    return data, notes, win_known


def read_pymarl_dir(
    path: str | os.PathLike[str], derive_won: bool = True
) -> tuple[EpisodeData, DatasetInfo]:
    """Load the authors' (ODIS/PyMARL) data: every ``part_*.h5`` of a quality, joined.

    ``path`` is ``<map>/<quality>`` (part files in it, or in run directories below it),
    ``<map>/<quality>/<run>``, or one part file. The task and quality come from the
    directory names. ``episode_return`` and ``episode_length`` are derived from ``reward``
    and ``filled`` (PyMARL's extra filled final step is dropped from ``filled``); ``won``
    from SMAC's reward scaling when ``derive_won`` and the returns allow it, else it is all
    False and ``info.win_known`` is False. ``info.extras`` records each derivation.

    Returns:
        The episodes and a :class:`DatasetInfo` with layout :data:`PYMARL_LAYOUT`.

    Raises:
        DatasetError: a subclass naming the part file and the field.
    """
    path = Path(path)
    files = _part_files(path)
    parts = [_read_pymarl_part(file) for file in files]
    base = path.parent if path.is_file() else path
    if not path.is_file() and files[0].parent != path:
        base = files[0].parent
    task, quality = _infer_task_quality(base)
    # Join per field first so the derivation sees all episodes (the convention check is
    # over the whole source, not one part at a time).
    first = parts[0]
    for file, part in zip(files[1:], parts[1:], strict=True):
        for name in ("obs", "state", "avail_actions"):
            if part[name].shape[2:] != first[name].shape[2:]:
                raise ShapeMismatchError(
                    file,
                    name,
                    f"expected shape (N, T, {', '.join(map(str, first[name].shape[2:]))}) "
                    f"like {files[0].name}, got {part[name].shape}",
                )
    steps = max(p["obs"].shape[1] for p in parts)
    joined = {}
    for name in STEP_FIELDS:
        pieces = []
        for part in parts:
            array = part[name]
            if array.shape[1] < steps:
                pad = [(0, 0)] * array.ndim
                pad[1] = (0, steps - array.shape[1])
                array = np.pad(array, pad)
            pieces.append(array)
        joined[name] = np.concatenate(pieces, axis=0) if len(pieces) > 1 else pieces[0]
    data, notes, win_known = _from_pymarl(joined, path, derive_won)
    notes["source_format"] = "ODIS/PyMARL episode batch (HDF5)"
    notes["parts"] = [str(file.relative_to(base.parent)) for file in files]
    info = DatasetInfo(
        task=task,
        quality=quality,
        layout=PYMARL_LAYOUT,
        behaviour_policy="authors' data (ODIS/PyMARL), SMAC",
        behaviour_checkpoint="unknown",
        seed=-1,
        smax_version="n/a (SMAC)",
        win_known=win_known,
        summary=DatasetSummary.of(data, win_known) if data.num_episodes else None,
        checksum=compute_checksum(data),
        extras=notes,
        source=str(path),
    )
    return data, info
