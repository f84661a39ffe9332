"""Datasets of MaMuJoCo tasks: play a continuous policy and record its episodes in our HDF5
format (:mod:`hissd.data.continuous`) with a card.

Phase 1 of the MAMuJoCo benchmark (issue 15) has no behaviour learner yet, so the policies
here are the references of :mod:`hissd.continuous_policy` (uniform-random: quality
``random``; zero actions). A learned behaviour policy (phase 2) plugs in through the same
``(policy, params)`` pair and a description for the card.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hissd.continuous_policy import ContinuousPolicy, reference_policy
from hissd.data.catalog import dataset_path
from hissd.data.continuous import (
    MAMUJOCO_LAYOUT,
    ContinuousEpisodeData,
    from_rollout,
    write_continuous_dataset,
)
from hissd.data.info import DatasetInfo
from hissd.envs.mamujoco import MujocoTaskSpec, environment_version, get_mujoco_task
from hissd.evaluation_mamujoco import DEFAULT_VECTORISATION, run_episodes

# The paper's MAMuJoCo data: 100 trajectories of 1000 steps per source task (SPEC section 3).
DEFAULT_EPISODES = 100


def collect_mujoco_episodes(
    policy: ContinuousPolicy,
    params: Any,
    task: MujocoTaskSpec | str,
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    vector: str = DEFAULT_VECTORISATION,
) -> ContinuousEpisodeData:
    """``episodes`` episodes of ``task`` played by ``policy``, as dataset arrays (the
    applied actions: the disabled joint's are 0)."""
    spec = get_mujoco_task(task)
    out = run_episodes(policy, params, spec, episodes, seed, vector, record=True)
    return from_rollout(out, spec)


def write_mujoco_dataset(
    path: str | Path,
    data: ContinuousEpisodeData,
    task: MujocoTaskSpec | str,
    quality: str,
    behaviour_policy: str,
    behaviour_checkpoint: str = "",
    seed: int = -1,
    extras: dict[str, Any] | None = None,
) -> Path:
    """Write ``data`` of ``task`` to ``path`` with its info and Markdown card; returns
    the file. The card names the environment's versions (HalfCheetah-v5 here)."""
    from hissd.data.cards import write_card

    spec = get_mujoco_task(task)
    info = DatasetInfo(
        task=spec.name, quality=quality, layout=MAMUJOCO_LAYOUT,
        behaviour_policy=behaviour_policy, behaviour_checkpoint=behaviour_checkpoint,
        seed=seed, smax_version=environment_version(), win_known=False,
        extras={"environment": f"mamujoco_v1 {spec.scenario} {spec.agent_conf}, agent_obsk="
                               f"{spec.agent_obsk} (HalfCheetah-v5; the paper used v2)",
                "disabled_agent": spec.disabled_name or "none",
                "episode_limit": spec.episode_limit, **(extras or {})},
    )  # fmt: skip
    info = write_continuous_dataset(path, data, info)
    write_card(data, info, path)
    return Path(path)


def collect_reference_dataset(
    task: MujocoTaskSpec | str,
    data_dir: str | Path,
    policy_name: str = "random",
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    quality: str = "random",
    vector: str = DEFAULT_VECTORISATION,
) -> Path:
    """``<data_dir>/<task>/<quality>.h5`` (and its card) of a reference policy (``random``:
    uniform actions; ``zero``: joints at rest)."""
    spec = get_mujoco_task(task)
    policy = reference_policy(policy_name, spec)
    data = collect_mujoco_episodes(policy, None, spec, episodes, seed, vector)
    path = dataset_path(data_dir, spec.name, quality)
    description = {"random": "uniform-random actions in [-1, 1] (reference policy)",
                   "zero": "zero actions (reference policy)"}[policy_name]  # fmt: skip
    return write_mujoco_dataset(path, data, spec, quality, description, seed=seed)
