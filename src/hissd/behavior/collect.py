"""Collection of the offline datasets from behaviour policies (the paper's section 5.1 and
appendix on datasets, following ODIS).

- expert: 2000 episodes sampled from the behaviour run's best checkpoint;
- medium: 2000 episodes from the checkpoint whose win rate is closest to half the
  expert's (it must lie within 0.4 to 0.6 of it);
- medium-expert: the union of the two;
- medium-replay: the training episodes the learner kept until it reached the medium
  checkpoint, subsampled to a recorded size.

Collection is the episode-batch rollout of :mod:`hissd.rollout`, jit-compiled
and vmapped over episodes, in chunks. Which checkpoints are used is
:mod:`hissd.behavior.policies`'s decision; where the files go, :mod:`hissd.data.catalog`'s.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jax
import numpy as np

from hissd.behavior.families import describe_initialisation, family_of, initialisation_of
from hissd.behavior.policies import (
    DEFAULT_POLICY_DIR,
    checkpoint_name,
    describe_behaviour_policy,
    expert_search,
    load_actor,
    select_checkpoints,
)
from hissd.behavior.replay import read_replay
from hissd.behavior.search import RolloutSearch
from hissd.compilation import jit
from hissd.cores import available_cores
from hissd.data import DatasetInfo, EpisodeData, dataset_path, read_dataset, write_dataset
from hissd.data.cards import write_card
from hissd.data.hdf5 import compact
from hissd.envs.maps import MapSpec, get_map
from hissd.envs.smax import SmaxTask
from hissd.errors import HissdError
from hissd.io import collection_machine
from hissd.progress import progress_bar
from hissd.rollout import make_episode_rollout
from hissd.runs import read_json

DEFAULT_EPISODES = 2000
# Episodes per compiled chunk. A chunk runs until its longest episode ends; with rollout
# search every step simulates C x H steps for every episode, and small chunks are much
# faster: 500 searched 3m episodes (MAT, C = 8, H = 24, one core, with compilation) took
# 424 s in chunks of 500, 312 s of 256, 196 s of 128, 188 s of 64 and 125 s of 32.
# The chunking decides which keys the episodes get, so it is part of a dataset's recipe
# (the cards record it).
DEFAULT_CHUNK = 500
SEARCH_CHUNK = 32


def collection_chunk(episodes: int, search: dict | None, chunk: int | None = None) -> int:
    """Episodes per chunk: ``chunk``, else :data:`SEARCH_CHUNK` with search and
    :data:`DEFAULT_CHUNK` without, never more than ``episodes``."""
    return min(chunk or (SEARCH_CHUNK if search else DEFAULT_CHUNK), episodes)


def episodes_to_data(arrays: dict[str, np.ndarray]) -> EpisodeData:
    """Rollout arrays (see :data:`hissd.rollout.EpisodeArrays`) as :class:`EpisodeData`."""
    filled = arrays["filled"].astype(np.int64)
    return EpisodeData(
        obs=arrays["obs"],
        state=arrays["state"],
        actions=arrays["actions"][..., None].astype(np.int64) * filled[..., None, None],
        avail_actions=arrays["avail_actions"].astype(np.int32),
        reward=(arrays["reward"] * filled)[..., None],
        terminated=(arrays["terminated"] & (filled > 0))[..., None].astype(np.uint8),
        filled=filled[..., None],
        won=arrays["won"],
        episode_return=(arrays["reward"] * filled).sum(1),
        episode_length=arrays["length"],
    )


def collect_episodes(
    checkpoint: str | Path,
    spec: MapSpec,
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    chunk: int | None = None,
    progress: bool = True,
    compile_mode: str = "optimized",
    search: dict | None = None,
) -> EpisodeData:
    """Sample ``episodes`` episodes of ``spec`` from a behaviour checkpoint (stochastic;
    ``compile_mode``: see :mod:`hissd.compilation`). ``search`` (``{"candidates": C,
    "horizon": H}``) improves the checkpoint's policy by :class:`RolloutSearch`.
    ``chunk``: default :data:`SEARCH_CHUNK` with search, else :data:`DEFAULT_CHUNK`.

    The episodes are played in chunks of ``chunk``, one compiled program; each chunk's key
    is drawn in order from ``seed``, so the episodes do not depend on how many chunks run
    at once: one per core this process may use (JAX releases the GIL while a program
    runs, and one chunk's rollout keeps about one core busy).
    """
    policy, params = load_actor(checkpoint)
    task = SmaxTask(spec)
    if search:
        policy = RolloutSearch(policy, task, **search)
    chunk = collection_chunk(episodes, search, chunk)
    rollout = jit(make_episode_rollout(policy, task, chunk, greedy=False), compile_mode)
    sizes = [min(chunk, episodes - start) for start in range(0, episodes, chunk)]
    keys, key = [], jax.random.PRNGKey(seed)
    for _ in sizes:
        key, sub = jax.random.split(key)
        keys.append(sub)
    with progress_bar(enabled=progress, unit="episodes") as bar:
        job = bar.add_task(f"collecting {spec.name}", total=episodes)
        compiled = rollout.lower(params, keys[0]).compile()

        def play(i: int) -> dict[str, np.ndarray]:
            out = jax.device_get(compiled(params, keys[i]))
            bar.advance(job, sizes[i])
            return {k: v[: sizes[i]] for k, v in out.items()}

        workers = min(len(available_cores()), len(sizes))
        with ThreadPoolExecutor(workers) as pool:
            parts = list(pool.map(play, range(len(sizes))))
    return episodes_to_data({k: np.concatenate([p[k] for p in parts]) for k in parts[0]})


# ------------------------------------------------------------------------------ datasets
def _histories(map_dir: Path) -> dict[str, str]:
    """The expert's and the medium's initialisation histories in words (the cards')."""
    meta_path = map_dir / "behavior.json"
    meta = read_json(meta_path, "exported behaviour record") if meta_path.exists() else {}
    return {q: describe_initialisation(initialisation_of(meta, q)) for q in ("expert", "medium")}


def collect_quality(
    task: str,
    quality: str,
    data_dir: str | Path,
    policy_dir: str | Path = DEFAULT_POLICY_DIR,
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    progress: bool = True,
    compile_mode: str = "optimized",
) -> Path:
    """Write ``<data_dir>/<task>/<quality>.h5`` and its card; returns the file."""
    spec = get_map(task)
    map_dir = Path(policy_dir) / task
    chosen = select_checkpoints(map_dir)
    family, history = family_of(map_dir), _histories(map_dir)
    path = dataset_path(data_dir, task, quality)
    if quality != "expert":
        chosen.require_medium()
    if quality in ("expert", "medium"):
        ckpt = chosen.expert if quality == "expert" else chosen.medium
        win = chosen.expert_win_rate if quality == "expert" else chosen.medium_win_rate
        search = expert_search(Path(policy_dir) / task) if quality == "expert" else None
        chunk = collection_chunk(episodes, search)  # recorded on the card
        # distinct seeds so medium-expert never holds the same battle twice
        data = collect_episodes(ckpt, spec, episodes, seed * 2 + (quality == "medium"),
                                chunk=chunk, progress=progress, compile_mode=compile_mode,
                                search=search)  # fmt: skip
        description = f"{describe_behaviour_policy(ckpt)}, sampled actions"
        if search:
            description += (
                f", improved by rollout search ({search['candidates']} candidate joint actions "
                f"per step, each scored by a simulated rollout of up to {search['horizon']} "
                "steps; the search reads the environment state, so the data maker is "
                "centralised and privileged)"
            )
        else:
            description += f", evaluated win rate {win:.3f}"
        info = DatasetInfo(
            task=task, quality=quality,
            behaviour_policy=description,
            behaviour_checkpoint=checkpoint_name(ckpt),
            behaviour_family=family, behaviour_initialisation=history[quality],
            seed=seed, extras={"compile": compile_mode, "chunk": chunk,
                               "collected_on": collection_machine()},
        )  # fmt: skip
    elif quality == "medium-expert":
        parts = []
        for part in ("expert", "medium"):
            part_path = dataset_path(data_dir, task, part)
            if not part_path.exists():
                collect_quality(task, part, data_dir, policy_dir, episodes, seed, progress,
                                compile_mode)
            parts.append(read_dataset(part_path, spec))
            if parts[-1][1].behaviour_family != family:  # a union of two families' data
                raise HissdError(
                    f"{part_path}: field 'behaviour_family' is "
                    f"{parts[-1][1].behaviour_family!r}, expected {family!r} (the family of "
                    f"{map_dir}); collect it again or use another data directory")  # fmt: skip
        data = EpisodeData.concatenate([p[0] for p in parts])
        info = DatasetInfo(
            task=task, quality=quality,
            behaviour_policy="union of the expert and medium datasets",
            behaviour_checkpoint=f"{parts[0][1].behaviour_checkpoint} + "
                                 f"{parts[1][1].behaviour_checkpoint}",
            behaviour_family=family,
            behaviour_initialisation=f"expert: {history['expert']}; medium: "
                                     f"{history['medium']}",
            seed=seed, extras={"parts": [str(dataset_path(data_dir, task, q))
                                         for q in ("expert", "medium")]},
        )  # fmt: skip
    elif quality == "medium-replay":
        if chosen.replay is None or not chosen.replay.exists():
            raise HissdError(f"{Path(policy_dir) / task}: no replay episodes kept for {task}")
        arrays = read_replay(chosen.replay, chosen.medium_update)
        if not arrays:
            raise HissdError(f"{chosen.replay}: no replay episodes up to update "
                             f"{chosen.medium_update}")  # fmt: skip
        rng = np.random.default_rng(seed)
        n = len(arrays["won"])
        keep = np.sort(rng.choice(n, min(n, episodes), replace=False))
        data = episodes_to_data({k: v[keep] for k, v in arrays.items() if k != "update"})
        info = DatasetInfo(
            task=task, quality=quality,
            behaviour_policy="the medium run's training episodes up to its medium checkpoint",
            behaviour_checkpoint=checkpoint_name(chosen.medium), seed=seed,
            behaviour_family=family, behaviour_initialisation=history["medium"],
            extras={"kept_episodes": n, "subsampled_to": len(keep),
                    "up_to_update": chosen.medium_update},
        )  # fmt: skip
    else:
        raise HissdError(f"unknown quality {quality!r}: expected expert, medium, "
                         "medium-expert, medium-replay or all")  # fmt: skip
    data = compact(data)  # what the file holds, so the card describes it
    info = write_dataset(path, data, info)
    write_card(data, info, path)
    return path

