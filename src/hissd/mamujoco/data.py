"""Continuous-action (MaMuJoCo) episodes in our HDF5 format: the arrays, their convention,
and the strict reader and atomic writer.

The file is the SMAX one's sibling (:mod:`hissd.data.hdf5`): the same attributes
(:class:`~hissd.data.info.DatasetInfo`, layout :data:`~hissd.mamujoco.env.MAMUJOCO_LAYOUT`),
fletcher32-checked, gzip-compressed datasets with a sha256 per field and over all, written
to a temporary file and renamed; nothing is pickled. Its fields:

==================  ==================  ===================================================
field               shape               meaning
==================  ==================  ===================================================
``obs``             ``[N, T, K, O]``    local observations zero-padded to the largest
``state``           ``[N, T, S]``       the global state (HalfCheetah-v5's observation)
``actions``         ``[N, T, K, A]``    float32, the *applied* actions (0 on the disabled
                                        agent and on action padding)
``reward``          ``[N, T, 1]``       the team reward
``terminated``      ``[N, T, 1]``       1 at the last step of an episode that terminated
``filled``          ``[N, T, 1]``       1 for the real transitions
``obs_mask``        ``[K, O]``          1 on each agent's real observation features
``action_mask``     ``[K, A]``          1 on the action dimensions that reach a joint
``episode_return``  ``[N]``             sum of the episode's rewards
``episode_length``  ``[N]``             transitions in the episode
==================  ==================  ===================================================

The step convention is PyMARL's, as for SMAX (:class:`~hissd.data.episodes.EpisodeData`):
``obs`` and ``state`` valid for ``t = 0..len``, the transition fields for ``t < len``.
There are no wins and no availability masks; the masks are the task's, so a file of one
task cannot pass for another whose disabled joint differs. Every failure is a
:class:`~hissd.data.errors.DatasetError` of one line naming the file, the field and what
was expected.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import h5py
import numpy as np

from hissd.data.catalog import dataset_path
from hissd.data.episodes import (
    QUALITIES,
    DatasetSummary,
    bind_dims,
    cast_fields,
    field_checksums,
    format_shape,
)
from hissd.data.errors import (
    ChecksumMismatchError,
    DatasetError,
    DatasetNotFoundError,
    InconsistentDataError,
    LayoutMismatchError,
    ShapeMismatchError,
    TaskMismatchError,
)
from hissd.data.h5files import (
    COMPRESSIONS,
    PADDED_STEPS_ATTR,
    ReadingErrors,
    new_hdf5,
    open_hdf5,
    require_fields,
)
from hissd.data.info import DatasetInfo, attr_text, fixed_text, info_from_attrs, info_to_attrs
from hissd.envs.task_sets import TaskSet, get_task_set
from hissd.layouts import MAMUJOCO_LAYOUT
from hissd.mamujoco.env import MujocoTaskSpec, UnknownMujocoTaskError, get_mujoco_task

if TYPE_CHECKING:
    from hissd.mamujoco.env import MujocoTaskSpec

# D4RL's "random" quality on top of the SMAX qualities: phase 1 collects uniform-random and
# zero-action data before any behaviour policy exists
MUJOCO_QUALITIES = (*QUALITIES, "random")

STEP_FIELDS: dict[str, tuple[np.dtype, tuple[str, ...]]] = {
    "obs": (np.dtype(np.float32), ("N", "T", "K", "O")),
    "state": (np.dtype(np.float32), ("N", "T", "S")),
    "actions": (np.dtype(np.float32), ("N", "T", "K", "A")),
    "reward": (np.dtype(np.float32), ("N", "T", "1")),
    "terminated": (np.dtype(np.uint8), ("N", "T", "1")),
    "filled": (np.dtype(np.int64), ("N", "T", "1")),
}
TASK_FIELDS: dict[str, tuple[np.dtype, tuple[str, ...]]] = {
    "obs_mask": (np.dtype(np.uint8), ("K", "O")),
    "action_mask": (np.dtype(np.uint8), ("K", "A")),
}
EPISODE_FIELDS: dict[str, tuple[np.dtype, tuple[str, ...]]] = {
    "episode_return": (np.dtype(np.float32), ("N",)),
    "episode_length": (np.dtype(np.int32), ("N",)),
}
FIELDS = {**STEP_FIELDS, **TASK_FIELDS, **EPISODE_FIELDS}

# Which MujocoTaskSpec size each symbol must equal.
_SPEC_DIMS = {"K": "num_agents", "O": "obs_size", "S": "state_size", "A": "action_dim"}


@dataclass(frozen=True, eq=False)
class ContinuousEpisodeData:
    """A batch of MaMuJoCo episodes, episode-major (the fields of the module docstring).

    Arrays are cast on construction to the stored dtypes; another kind of dtype raises
    :class:`DtypeMismatchError` and inconsistent shapes :class:`ShapeMismatchError`.
    :meth:`validate` checks the episode convention and the masks.
    """

    obs: np.ndarray
    state: np.ndarray
    actions: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    filled: np.ndarray
    obs_mask: np.ndarray
    action_mask: np.ndarray
    episode_return: np.ndarray
    episode_length: np.ndarray

    def __post_init__(self) -> None:
        where = "<ContinuousEpisodeData>"
        cast_fields(self, FIELDS, where)
        arrays = self.arrays()
        bind_dims({k: a.shape for k, a in arrays.items()},
                  {k: a.dtype for k, a in arrays.items()}, where, FIELDS)  # fmt: skip

    # what DatasetSummary and the cards read: MaMuJoCo has no wins
    won = property(lambda self: np.zeros(self.num_episodes, bool))

    @property
    def num_episodes(self) -> int:
        return int(self.obs.shape[0])

    @property
    def max_len(self) -> int:
        """T, the stored number of steps (the longest episode + 1, or more)."""
        return int(self.obs.shape[1])

    @property
    def num_agents(self) -> int:
        return int(self.obs.shape[2])

    @property
    def action_dim(self) -> int:
        return int(self.actions.shape[-1])

    def __len__(self) -> int:
        return self.num_episodes

    def arrays(self) -> dict[str, np.ndarray]:
        """Every field by name, in the format's fixed order."""
        return {name: getattr(self, name) for name in FIELDS}

    def select(self, indices: np.ndarray | Sequence[int] | slice) -> ContinuousEpisodeData:
        """The episodes at ``indices``, as a copy (the task masks unchanged)."""
        return ContinuousEpisodeData(**{
            name: np.array(a) if name in TASK_FIELDS else np.array(a[indices])
            for name, a in self.arrays().items()
        })  # fmt: skip

    def validate(self, where: str | os.PathLike[str] = "<ContinuousEpisodeData>") -> None:
        """Check the episode convention and that padding and disabled actions are zeros.

        Raises:
            InconsistentDataError: naming the field and the first offending episode.
        """

        def fail(name: str, episodes: np.ndarray, expectation: str) -> None:
            bad = np.flatnonzero(episodes)
            if bad.size:
                raise InconsistentDataError(
                    where, name, f"{expectation}; violated by {bad.size} episode(s), first {bad[0]}"
                )

        for name in TASK_FIELDS:
            if np.any(getattr(self, name) > 1):
                raise InconsistentDataError(where, name, "expected a 0/1 mask")
        steps = np.arange(self.max_len)
        length = self.episode_length.astype(np.int64)
        fail("episode_length", (length < 0) | (length >= self.max_len),
             f"expected 0 <= episode_length < T = {self.max_len}")  # fmt: skip
        inside = steps[None, :] < length[:, None]
        fail("filled", (self.filled[..., 0] != inside).any(axis=1),
             "expected filled[t] = 1 exactly for t < episode_length")  # fmt: skip
        last = np.zeros_like(inside)
        has_steps = length > 0
        last[np.flatnonzero(has_steps), length[has_steps] - 1] = True
        fail("terminated",
             ((self.terminated[..., 0] != 0) & ~last).any(axis=1)
             | (self.terminated[..., 0] > 1).any(axis=1),
             "expected terminated in {0, 1} and nonzero only at t = episode_length - 1")
        returns = (self.reward[..., 0].astype(np.float64) * inside).sum(axis=1)
        fail("episode_return", ~np.isclose(self.episode_return, returns, rtol=1e-4, atol=1e-3),
             "expected episode_return = sum of reward over filled steps")  # fmt: skip
        acted = self.actions * inside[..., None, None]
        fail("actions", (np.abs(acted) > 1.0).any(axis=(1, 2, 3)),
             "expected applied actions in [-1, 1]")  # fmt: skip
        off = self.action_mask[None, None] == 0
        fail("actions", (np.abs(acted) * off > 0).any(axis=(1, 2, 3)),
             "expected 0 on the disabled agent and on action padding (action_mask 0)")
        observed = np.arange(self.max_len)[None, :] <= length[:, None]
        padding = (self.obs_mask[None, None] == 0) & observed[..., None, None]
        fail("obs", (np.abs(self.obs) * padding > 0).any(axis=(1, 2, 3)),
             "expected 0 on observation padding (obs_mask 0)")  # fmt: skip

    @classmethod
    def concatenate(cls, parts: Sequence[ContinuousEpisodeData]) -> ContinuousEpisodeData:
        """Join datasets of one task episode-wise, zero-padding to the longest ``T``.

        Raises:
            ShapeMismatchError: when the parts' sizes or masks differ, or ``parts`` is empty.
        """
        where = "<ContinuousEpisodeData>"
        if not parts:
            raise ShapeMismatchError(where, None, "concatenate needs at least one part")
        steps = max(p.max_len for p in parts)
        joined = {}
        for name, (_, symbols) in FIELDS.items():
            arrays = [getattr(p, name) for p in parts]
            if name in TASK_FIELDS:
                if any(not np.array_equal(a, arrays[0]) for a in arrays):
                    raise ShapeMismatchError(where, name, "concatenate: the parts' tasks differ")
                joined[name] = arrays[0]
                continue
            pieces = []
            for i, array in enumerate(arrays):
                if array.shape[2:] != arrays[0].shape[2:]:
                    raise ShapeMismatchError(where, name, f"concatenate: part {i} has shape "
                                             f"{array.shape}, part 0 {arrays[0].shape}")
                if len(symbols) > 1 and array.shape[1] < steps:
                    pad = [(0, 0)] * array.ndim
                    pad[1] = (0, steps - array.shape[1])
                    array = np.pad(array, pad)
                pieces.append(array)
            joined[name] = np.concatenate(pieces, axis=0)
        return cls(**joined)


def from_rollout(out: dict[str, np.ndarray], spec: MujocoTaskSpec) -> ContinuousEpisodeData:
    """The recorded arrays of :func:`hissd.mamujoco.evaluation.run_episodes` (``record``)
    as a dataset of ``spec``: the step fields get their trailing 1 and ``filled``."""
    n, steps = out["reward"].shape
    lengths = np.asarray(out["lengths"], np.int64)
    inside = np.arange(steps + 1)[None, :] < lengths[:, None]

    def per_step(x: np.ndarray) -> np.ndarray:  # [N, T] -> [N, T + 1, 1], zero at t = T
        return np.concatenate([x, np.zeros((n, 1), x.dtype)], axis=1)[..., None]

    actions = np.concatenate([out["actions"], np.zeros_like(out["actions"][:, :1])], axis=1)
    return ContinuousEpisodeData(
        obs=out["obs"], state=out["state"], actions=actions,
        reward=per_step(out["reward"]), terminated=per_step(out["terminated"]),
        filled=inside[..., None], obs_mask=spec.obs_mask().astype(np.uint8),
        action_mask=spec.action_mask().astype(np.uint8),
        episode_return=out["returns"], episode_length=lengths,
    )  # fmt: skip


def compact(data: ContinuousEpisodeData) -> ContinuousEpisodeData:
    """``data`` cut to ``T = max(episode_length) + 1`` steps (as the SMAX files are)."""
    steps = int(np.max(data.episode_length)) + 1 if data.num_episodes else data.max_len
    if steps >= data.max_len:
        return data
    return ContinuousEpisodeData(**{
        name: a[:, :steps] if name in STEP_FIELDS else a for name, a in data.arrays().items()
    })  # fmt: skip


def check_against_task(
    shapes: dict[str, tuple[int, ...]], spec: MujocoTaskSpec, path: str | os.PathLike[str]
) -> None:
    """Check the task-dependent sizes (K, O, S, A) against ``spec``."""
    expected = {symbol: int(getattr(spec, attr)) for symbol, attr in _SPEC_DIMS.items()}
    for name, (_, symbols) in FIELDS.items():
        shape = tuple(int(d) for d in shapes[name])
        for symbol, size in zip(symbols, shape, strict=True):
            if symbol in expected and size != expected[symbol]:
                raise ShapeMismatchError(
                    path, name,
                    f"expected shape {format_shape(symbols, expected)} for task {spec.name!r} "
                    f"({symbol} = {_SPEC_DIMS[symbol]} = {expected[symbol]}), got {shape}",
                )  # fmt: skip


def _check_masks(data: ContinuousEpisodeData, spec: MujocoTaskSpec, path: object) -> None:
    for name, expected in (("obs_mask", spec.obs_mask()), ("action_mask", spec.action_mask())):
        if not np.array_equal(getattr(data, name), expected.astype(np.uint8)):
            disabled = spec.disabled_name or "none"
            raise TaskMismatchError(path, name, f"expected the {name} of task {spec.name!r} "
                                    f"(disabled joint: {disabled}), got another task's")


def _task_for(task: str, path: object) -> MujocoTaskSpec:
    try:
        return get_mujoco_task(task)
    except UnknownMujocoTaskError as error:
        raise TaskMismatchError(path, "attrs['task']", str(error)) from None


def write_continuous_dataset(
    path: str | os.PathLike[str],
    data: ContinuousEpisodeData,
    info: DatasetInfo,
    compression: str = "gzip-4",
) -> DatasetInfo:
    """Write MaMuJoCo episodes and their info to an HDF5 file, atomically.

    Checks the convention (:meth:`ContinuousEpisodeData.validate`), the sizes and masks
    against ``info.task``, then stores the arrays cut to the longest episode + 1 steps.

    Returns:
        ``info`` with ``layout``, ``summary``, ``checksum`` and ``source`` filled in.

    Raises:
        DatasetError: (a subclass) when the data or the info do not fit the format.
    """
    path = Path(path)
    if data.num_episodes == 0:
        raise InconsistentDataError(path, None, "expected at least one episode")
    if info.quality not in MUJOCO_QUALITIES:
        raise DatasetError(path, "attrs['quality']",
                           f"expected one of {', '.join(MUJOCO_QUALITIES)}, got {info.quality!r}")
    if info.layout != MAMUJOCO_LAYOUT:
        raise LayoutMismatchError(path, "layout",
                                  f"expected {MAMUJOCO_LAYOUT!r}, got {info.layout!r}")  # fmt: skip
    data.validate(path)
    spec = _task_for(info.task, path)
    check_against_task({k: a.shape for k, a in data.arrays().items()}, spec, path)
    _check_masks(data, spec, path)
    padded_steps = data.max_len
    data = compact(data)
    checksum, per_field = field_checksums(data.arrays(), FIELDS)
    info = dataclasses.replace(info, summary=DatasetSummary.of(data, win_known=False),
                               win_known=False, checksum=checksum, source=str(path))  # fmt: skip
    with new_hdf5(path, libver=("v110", "latest")) as handle:
        for name, array in data.arrays().items():
            dataset = handle.create_dataset(name, data=array, fletcher32=True,
                                            **COMPRESSIONS[compression])  # fmt: skip
            dataset.attrs["sha256"] = fixed_text(per_field[name])
        handle.attrs.update(info_to_attrs(info))
        handle.attrs[PADDED_STEPS_ATTR] = np.int64(padded_steps)
    return info


def read_continuous_dataset(
    path: str | os.PathLike[str], spec: MujocoTaskSpec | str | None = None, verify: bool = True
) -> tuple[ContinuousEpisodeData, DatasetInfo]:
    """Read and check a file written by :func:`write_continuous_dataset` (``spec``: the
    task it must hold, a spec or a task name).

    Checks, in order: the file opens as HDF5; the attributes are there; the layout is
    MaMuJoCo's; every field is there with a castable dtype and N, T, K, O, S, A agree;
    the task is a MaMuJoCo task, and ``spec``'s when given; the sizes (action dimension
    included) are the task's; the masks are the task's; the checksum (if ``verify``).

    Raises:
        DatasetError: a subclass naming the file and the field.
    """
    path = Path(path)
    with open_hdf5(path) as handle:
        return read_open_continuous_dataset(handle, path, spec, verify)


def read_open_continuous_dataset(
    handle: h5py.File, path: Path, spec: MujocoTaskSpec | str | None = None,
    verify: bool = True,
) -> tuple[ContinuousEpisodeData, DatasetInfo]:  # fmt: skip
    """:func:`read_continuous_dataset` of the file ``path``, already open as ``handle``."""
    if isinstance(spec, str):
        spec = get_mujoco_task(spec)
    with ReadingErrors(path) as reading:
        info = info_from_attrs(dict(handle.attrs), path)
        if info.layout != MAMUJOCO_LAYOUT:
            task = f" for MaMuJoCo task {spec.name!r}" if spec is not None else ""
            raise LayoutMismatchError(path, "layout",
                                      f"expected {MAMUJOCO_LAYOUT!r}{task}, got {info.layout!r}")
        require_fields(handle, path, FIELDS)
        shapes = {name: handle[name].shape for name in FIELDS}
        bind_dims(shapes, {name: handle[name].dtype for name in FIELDS}, path, FIELDS)
        if spec is not None and spec.name != info.task:
            raise TaskMismatchError(path, "attrs['task']",
                                    f"expected {spec.name!r}, got {info.task!r}")  # fmt: skip
        spec = spec or _task_for(info.task, path)
        check_against_task(shapes, spec, path)
        arrays, stored_sums = {}, {}
        for name in FIELDS:
            reading.field = name
            arrays[name] = handle[name][()]
            stored_sums[name] = attr_text(handle[name].attrs.get("sha256", ""))
        reading.field = None
    data = ContinuousEpisodeData(**arrays)
    _check_masks(data, spec, path)
    if verify:
        checksum, per_field = field_checksums(data.arrays(), FIELDS)
        if checksum != info.checksum:
            changed = [n for n in FIELDS if stored_sums[n] and stored_sums[n] != per_field[n]]
            raise ChecksumMismatchError(
                path, changed[0] if changed else "checksum",
                f"expected sha256 {info.checksum}, got {checksum} (the decoded arrays differ "
                "from the ones written)",
            )  # fmt: skip
    return data, info


def read_mujoco_datasets(
    task_set: TaskSet | str,
    quality: str,
    data_dir: str | os.PathLike[str],
    tasks: Sequence[str] = (),
) -> tuple[list[tuple[MujocoTaskSpec, ContinuousEpisodeData]], dict[str, str]]:
    """``(task spec, episodes)`` of every task of ``tasks`` (default: the MaMuJoCo task set's
    source tasks) in our files, each read strictly against its task
    (:func:`~hissd.mamujoco.data.read_continuous_dataset`: sizes, action dimension,
    masks, checksum), and each task's verified sha256.

    Raises:
        DatasetNotFoundError: an unknown quality, or naming the first missing file and the
            command that writes it.
        DatasetError: a file that does not hold that task's data (one line naming the file
            and the field: :class:`~hissd.data.errors.TaskMismatchError`,
            :class:`~hissd.data.errors.ShapeMismatchError`, ...).
    """
    if isinstance(task_set, str):
        task_set = get_task_set(task_set)
    if quality not in MUJOCO_QUALITIES:
        raise DatasetNotFoundError(data_dir, "quality", f"expected one of "
                                   f"{', '.join(MUJOCO_QUALITIES)}, got {quality!r}")  # fmt: skip
    datasets, checksums = [], {}
    for name in list(tasks) or list(task_set.source):
        path = dataset_path(data_dir, name, quality)
        try:
            spec = get_mujoco_task(name)
        except UnknownMujocoTaskError as error:
            raise TaskMismatchError(path, "task", str(error)) from None
        if not path.exists():
            which = f"--maps {name} " if tasks else ""
            raise DatasetNotFoundError(
                path, None, f"no {quality} dataset for {name}; collect it with "
                f"`hissd data collect --task-set {task_set.name} {which}--quality {quality}`",
            )  # fmt: skip
        data, info = read_continuous_dataset(path, spec)
        datasets.append((spec, data))
        checksums[name] = info.checksum
    return datasets, checksums
