"""The behaviour learner's own training episodes, kept for the medium-replay datasets.

Every update keeps a random subset of its episode batch; at each checkpoint the kept
episodes are written as one HDF5 chunk ``replay/chunk_<update>.h5`` (temporary name,
then rename), so a killed run never leaves a half-written chunk, and a resumed run drops
the chunks written after its last checkpoint.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from hissd.data.h5files import new_hdf5
from hissd.envs.maps import MapSpec


class ReplayWriter:
    """Buffers kept training episodes in memory and writes them at checkpoints."""

    def __init__(self, path: Path, spec: MapSpec, episode_limit: int):
        self.directory = Path(path).with_suffix("")  # .../replay
        self.directory.mkdir(parents=True, exist_ok=True)
        self.spec = spec
        self.episode_limit = episode_limit
        self._pending: list[dict[str, np.ndarray]] = []

    def truncate(self, update: int) -> None:
        """Forget chunks written after ``update`` (they will be produced again)."""
        for chunk in self.directory.glob("chunk_*.h5"):
            if int(chunk.stem.split("_")[1]) > update:
                chunk.unlink()

    def append(self, episodes: dict[str, np.ndarray], update: int) -> None:
        n = len(episodes["won"])
        self._pending.append({**episodes, "update": np.full((n,), update, np.int32)})

    def flush(self) -> None:
        if not self._pending:
            return
        arrays = {k: np.concatenate([p[k] for p in self._pending]) for k in self._pending[0]}
        last = int(arrays["update"].max())
        with new_hdf5(self.directory / f"chunk_{last:05d}.h5") as f:
            for name, value in arrays.items():
                f.create_dataset(name, data=value, compression="gzip", compression_opts=4)
            f.attrs["map"] = self.spec.name
            f.attrs["episode_limit"] = self.episode_limit
        self._pending.clear()

    def close(self) -> None:
        self.flush()


def read_replay(directory: Path, up_to_update: int) -> dict[str, np.ndarray]:
    """All kept training episodes of updates ``<= up_to_update``, in training order."""
    chunks = sorted(Path(directory).glob("chunk_*.h5"))
    parts = []
    for chunk in chunks:
        with h5py.File(chunk, "r") as f:
            update = f["update"][:]
            keep = update <= up_to_update
            if keep.any():
                parts.append({k: f[k][:][keep] for k in f})
    if not parts:
        return {}
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
