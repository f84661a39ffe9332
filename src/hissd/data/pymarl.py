"""The authors' data (ODIS, PyMARL episode batches ``<map>/<quality>[/<run>]/part_*.h5``).

:func:`read_pymarl_dir` converts it to :class:`~hissd.data.episodes.EpisodeData`. Its SMAC
observations are not in the SMAX unit-list layout, so the result carries
:data:`~hissd.data.episodes.PYMARL_LAYOUT` and cannot be handed to a SMAX task.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from hissd.data.episodes import (
    QUALITIES,
    STEP_FIELDS,
    DatasetSummary,
    EpisodeData,
    bind_dims,
    compute_checksum,
)
from hissd.data.errors import DatasetNotFoundError, InconsistentDataError, ShapeMismatchError
from hissd.data.h5files import ReadingErrors, open_hdf5, require_fields
from hissd.data.info import DatasetInfo
from hissd.layouts import PYMARL_LAYOUT

# SMAC scales rewards so that the best possible episode (every enemy killed, plus the win
# bonus) returns exactly this much (smac.env.StarCraft2Env(reward_scale_rate=20)).
SMAC_REWARD_SCALE = 20.0
_WIN_RETURN_TOLERANCE = 1e-3

_PART = re.compile(r"part_(\d+)\.h5")
_PYMARL_WIN_RULE = (
    "derived: won = terminated at the last transition and return >= "
    f"{SMAC_REWARD_SCALE:g} - {_WIN_RETURN_TOLERANCE:g} (SMAC scales rewards so that a win, "
    "every enemy killed plus the win bonus, returns exactly the scale)"
)


def _normalise_quality(name: str) -> str:
    return name.replace("_", "-").lower()


def infer_task_quality(directory: Path) -> tuple[str, str]:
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
    with open_hdf5(file) as handle, ReadingErrors(file) as reading:
        require_fields(handle, file, STEP_FIELDS)
        bind_dims(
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
    task, quality = infer_task_quality(base)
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
