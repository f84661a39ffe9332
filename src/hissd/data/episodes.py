"""The episode arrays of a dataset: field names, dtypes and symbolic shapes, the
:class:`EpisodeData` container with its episode convention, summaries and checksums.

This module knows nothing about files; :mod:`hissd.data.hdf5` stores these arrays.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hissd.data.errors import (
    DtypeMismatchError,
    InconsistentDataError,
    ShapeMismatchError,
)

if TYPE_CHECKING:
    from hissd.envs.maps import MapSpec

QUALITIES = ("expert", "medium", "medium-expert", "medium-replay")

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
_MAP_DIMS = {"K": "num_allies", "O": "obs_size", "S": "state_size", "A": "num_actions"}


def castable(src: np.dtype, dst: np.dtype) -> bool:
    # "Castable" means the same kind of number: any float into float32, any integer or
    # bool into an integer, 0/1 integers into bool. A string or object array never is.
    accepts = {"f": "fiub", "i": "iub", "u": "iub", "b": "biu"}
    return src.kind in accepts[dst.kind]


def format_shape(symbols: Sequence[str], dims: Mapping[str, int] | None = None) -> str:
    dims = dims or {}
    return "(" + ", ".join(str(dims.get(s, s)) for s in symbols) + ")"


def bind_dims(
    shapes: Mapping[str, tuple[int, ...]],
    dtypes: Mapping[str, np.dtype],
    where: str | os.PathLike[str],
    fields: Mapping[str, tuple[np.dtype, tuple[str, ...]]] = FIELDS,
) -> dict[str, int]:
    """Check dtypes and that all fields agree on N, T, K, O, S, A; return those sizes."""
    dims: dict[str, int] = {}
    bound_by: dict[str, str] = {}
    for name, (dtype, symbols) in fields.items():
        if not castable(np.dtype(dtypes[name]), dtype):
            raise DtypeMismatchError(
                where, name, f"expected dtype {dtype} (or castable), got {np.dtype(dtypes[name])}"
            )
        shape = tuple(int(d) for d in shapes[name])
        if len(shape) != len(symbols):
            raise ShapeMismatchError(
                where,
                name,
                f"expected {len(symbols)} dimensions {format_shape(symbols, dims)}, "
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
                    f"expected shape {format_shape(symbols, dims)}{source}, got {shape}",
                )
    return dims


def check_against_spec(
    shapes: Mapping[str, tuple[int, ...]], spec: MapSpec, where: str | os.PathLike[str]
) -> None:
    """Check the task-dependent sizes (K, O, S, A) against a map's :class:`MapSpec`."""
    expected = {symbol: int(getattr(spec, attr)) for symbol, attr in _MAP_DIMS.items()}
    for name, (_, symbols) in STEP_FIELDS.items():
        shape = tuple(int(d) for d in shapes[name])
        for symbol, size in zip(symbols, shape, strict=True):
            if symbol in expected and size != expected[symbol]:
                raise ShapeMismatchError(
                    where,
                    name,
                    f"expected shape {format_shape(symbols, expected)} for task "
                    f"{spec.name!r} ({symbol} = {_MAP_DIMS[symbol]} = {expected[symbol]}), "
                    f"got {shape}",
                )


def cast_fields(record, fields: dict, where: str) -> None:
    """Set each of ``fields``' attributes of the frozen dataclass ``record`` to a contiguous
    array of the field's dtype; refuse a value that does not cast safely."""
    for name, (dtype, _) in fields.items():
        array = np.asarray(getattr(record, name))
        if not castable(array.dtype, dtype):
            raise DtypeMismatchError(
                where, name, f"expected dtype {dtype} (or castable), got {array.dtype}"
            )
        object.__setattr__(record, name, np.ascontiguousarray(array, dtype=dtype))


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
        cast_fields(self, FIELDS, where)
        arrays = self.arrays()
        bind_dims(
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


def field_checksums(
    arrays: Mapping[str, np.ndarray], fields: Sequence[str] | Mapping[str, object] = FIELDS
) -> tuple[str, dict[str, str]]:
    """The whole-dataset sha256 and one per field (in ``fields`` order, default
    :data:`FIELDS`), in one pass over the bytes."""
    whole = hashlib.sha256()
    per_field = {}
    for name in fields:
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
    return field_checksums(data.arrays())[0]

