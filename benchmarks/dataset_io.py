"""Size, write time and read time of a dataset file per compression, padded vs compact.

    python benchmarks/dataset_io.py                       # 2000 9m_vs_10m expert episodes
    python benchmarks/dataset_io.py --data data/9m_vs_10m/expert.h5
    python benchmarks/dataset_io.py --synthetic --episodes 2000

The episodes are, in order of preference: a dataset file (``--data``); else real SMAX
battles collected with the committed behaviour policy (behavior_policies/MAP/expert,
what ``hissd collect`` stores, observations as sparse as real ones); else (``--synthetic``)
random values at realistic sizes (episodes of 15 to 40 steps, zeros beyond them), a
worst case for compression. "padded" is the previous layout, every episode padded to
``T = episode_limit + 1``; "compact" is :func:`hissd.data.write_dataset`'s, cut to the
longest episode + 1. Write time is the whole ``write_dataset`` (validation, sha256,
compression); read time is ``read_dataset`` with its checksum verified, the median of
``--repeats`` reads (the file is in the page cache, so this is decoding, not the disk).
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path
from unittest import mock

import numpy as np

from hissd.data import DatasetInfo, EpisodeData, hdf5, read_dataset, write_dataset
from hissd.envs import get_map
from hissd.envs.maps import DEFAULT_EPISODE_LIMIT

RESULTS = Path(__file__).parent / "results" / "dataset_io.md"


def synthetic(task: str, episodes: int, seed: int = 0) -> EpisodeData:
    """Random episodes of ``task`` at the map's sizes, 15 to 40 steps, zero-padded to the
    step limit (random observations: less compressible than real ones)."""
    spec = get_map(task)
    rng = np.random.default_rng(seed)
    n, t, k = episodes, DEFAULT_EPISODE_LIMIT + 1, spec.num_allies
    lengths = rng.integers(15, 41, n)
    steps = np.arange(t)[None, :]
    inside = steps < lengths[:, None]
    observed = (steps <= lengths[:, None]).astype(np.float32)
    reward = (rng.uniform(0, 0.5, (n, t)) * inside).astype(np.float32)
    terminated = np.zeros((n, t, 1), np.uint8)
    terminated[np.arange(n), lengths - 1, 0] = 1
    return EpisodeData(
        obs=rng.uniform(0, 1, (n, t, k, spec.obs_size)).astype(np.float32)
        * observed[..., None, None],
        state=rng.uniform(0, 1, (n, t, spec.state_size)).astype(np.float32) * observed[..., None],
        actions=rng.integers(0, spec.num_actions, (n, t, k, 1)) * inside[..., None, None],
        avail_actions=rng.integers(0, 2, (n, t, k, spec.num_actions)).astype(np.int32)
        * observed[..., None, None].astype(np.int32),
        reward=reward[..., None], terminated=terminated, filled=inside[..., None],
        won=np.ones(n, bool), episode_return=reward.sum(1), episode_length=lengths,
    )  # fmt: skip


def collected(task: str, episodes: int) -> EpisodeData:
    from hissd.behavior.collect import collect_episodes
    from hissd.behavior.families import DEFAULT_FAMILY, family_policy_dir

    expert = family_policy_dir(DEFAULT_FAMILY) / task / "expert.msgpack"
    return collect_episodes(expert, get_map(task), episodes, seed=0, progress=False)  # fmt: skip


def measure(data: EpisodeData, info: DatasetInfo, path: Path, compression: str, compact: bool,
            repeats: int) -> dict:  # fmt: skip
    # the previous writer is today's without the cut
    cut = mock.patch.object(hdf5, "compact", lambda d: d) if not compact else mock.MagicMock()
    with cut:
        start = time.perf_counter()
        write_dataset(path, data, info, compression=compression)
        write_s = time.perf_counter() - start
    reads = []
    for _ in range(repeats):
        start = time.perf_counter()
        read, _ = read_dataset(path)
        reads.append(time.perf_counter() - start)
    size = path.stat().st_size
    steps = read.max_len
    path.unlink()
    layout = "compact" if compact else "padded"
    return dict(compression=compression, layout=layout, steps=steps, size_mb=size / 1e6,
                write_s=write_s, read_s=sorted(reads)[len(reads) // 2])  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="9m_vs_10m")
    parser.add_argument("--episodes", type=int, default=2000)
    parser.add_argument("--data", help="an existing dataset file to measure instead")
    parser.add_argument("--synthetic", action="store_true", help="random episodes")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--compressions", default=",".join(hdf5.COMPRESSIONS))
    parser.add_argument("--out", default=str(RESULTS), help="Markdown file ('' : print only)")
    args = parser.parse_args()
    if args.data:
        data, info = read_dataset(args.data)
        source = f"file {args.data}"
    else:
        info = DatasetInfo(task=args.map, quality="expert", behaviour_policy="benchmark")
        if args.synthetic:
            data = synthetic(args.map, args.episodes)
            source = f"synthetic, {args.episodes} episodes of {args.map}, random values"
        else:
            data = collected(args.map, args.episodes)
            source = (f"{args.episodes} {args.map} battles of the committed expert "
                      "behaviour policy")  # fmt: skip
    if data.max_len < DEFAULT_EPISODE_LIMIT + 1:  # a compact file: pad it back
        t = DEFAULT_EPISODE_LIMIT + 1
        data = EpisodeData(**{
            k: np.pad(v, [(0, 0), (0, t - v.shape[1])] + [(0, 0)] * (v.ndim - 2))
            if v.ndim > 1 else v for k, v in data.arrays().items()
        })  # fmt: skip
    lengths = data.episode_length
    raw = sum(a.nbytes for a in data.arrays().values())
    machine = (f"{platform.machine()}, {platform.processor() or platform.system()}, "
               f"{os.cpu_count()} cpus (affinity {len(os.sched_getaffinity(0))}), "
               f"h5py {hdf5.h5py.__version__} / HDF5 {hdf5.h5py.version.hdf5_version}")  # fmt: skip
    lines = [
        f"Data: {source}; episode length {lengths.mean():.1f} (min {lengths.min()}, max "
        f"{lengths.max()}), padded T = {data.max_len}, {raw / 1e6:.0f} MB of arrays padded.",
        f"Machine: {machine}.",
        "",
        "| compression | layout | T | size MB | write s | read s (verified) |",
        "|---|---|---|---|---|---|",
    ]
    print("\n".join(lines), flush=True)
    with tempfile.TemporaryDirectory(dir=Path(args.out).parent if args.out else None) as tmp:
        for compression in args.compressions.split(","):
            for compact in (False, True):
                r = measure(data, info, Path(tmp) / "x.h5", compression, compact, args.repeats)
                line = (f"| {r['compression']} | {r['layout']} | {r['steps']} "
                        f"| {r['size_mb']:.1f} | {r['write_s']:.2f} "
                        f"| {r['read_s']:.2f} |")  # fmt: skip
                lines.append(line)
                print(line, flush=True)
    if args.out:
        header = ("# Dataset file size and speed\n\n"
                  "`python benchmarks/dataset_io.py` (pinned to one core, `taskset -c 0`, "
                  "the other busy with a training run)\n\n")  # fmt: skip
        Path(args.out).write_text(header + "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
