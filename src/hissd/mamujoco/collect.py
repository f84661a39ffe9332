"""Datasets of MaMuJoCo tasks: play a continuous policy and record its episodes in our HDF5
format (:mod:`hissd.mamujoco.data`) with a card.

Qualities (the paper's MAMuJoCo data: 100 trajectories of 1000 steps per source task):

- ``expert`` and ``medium``: sampled actions of the SAC behaviour policies committed in
  ``behavior_policies/<task>/`` (:mod:`hissd.mamujoco.sac`, chosen by
  :mod:`hissd.mamujoco.export`), played with the actor their checkpoint's config
  names (decentralised or centralised), which the card states;
- ``medium-expert``: the union of the two;
- ``random``: uniform-random actions (:mod:`hissd.mamujoco.policy`'s reference).

There is no ``medium-replay`` here: the SAC learner's replay ring keeps transitions, not
the episodes of a medium run, and the paper's MAMuJoCo table uses expert and medium only.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hissd.behavior.policies import DEFAULT_POLICY_DIR, checkpoint_name
from hissd.data.cards import write_card
from hissd.data.catalog import dataset_path
from hissd.data.info import DatasetInfo
from hissd.errors import HissdError
from hissd.io import collection_machine
from hissd.layouts import MAMUJOCO_LAYOUT
from hissd.mamujoco.data import (
    ContinuousEpisodeData,
    from_rollout,
    read_continuous_dataset,
    write_continuous_dataset,
)
from hissd.mamujoco.env import MujocoTaskSpec, environment_version, get_mujoco_task
from hissd.mamujoco.evaluation import DEFAULT_VECTORISATION, run_episodes
from hissd.mamujoco.policy import ContinuousPolicy, reference_policy
from hissd.mamujoco.sac_checkpoints import load_policy
from hissd.mamujoco.sac_config import config_from_record
from hissd.runs import read_json

# The paper's MAMuJoCo data: 100 trajectories of 1000 steps per source task
# (docs/design.md section 3).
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
    spec = get_mujoco_task(task)
    info = DatasetInfo(
        task=spec.name, quality=quality, layout=MAMUJOCO_LAYOUT,
        behaviour_policy=behaviour_policy, behaviour_checkpoint=behaviour_checkpoint,
        seed=seed, smax_version=environment_version(), win_known=False,
        extras={"environment": f"mamujoco_v1 {spec.scenario} {spec.agent_conf}, agent_obsk="
                               f"{spec.agent_obsk} (HalfCheetah-v5; the paper used v2)",
                "disabled_agent": spec.disabled_name or "none",
                "episode_limit": spec.episode_limit, "collected_on": collection_machine(),
                **(extras or {})},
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


BEHAVIOUR_QUALITIES = ("expert", "medium", "medium-expert")
# what made the data, for the card (hissd.mamujoco.sac's two actors; the critic is
# centralised with either)
ACTOR_TEXT = {
    "centralised": "centralised: all agents' observations -> the joint action",
    "decentralised": "decentralised actor: one shared MLP, each agent's own observation -> "
                     "its joint; centralised critic",
}  # fmt: skip


def collect_behaviour_dataset(
    task: MujocoTaskSpec | str,
    quality: str,
    data_dir: str | Path,
    policy_dir: str | Path = DEFAULT_POLICY_DIR,
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    vector: str = DEFAULT_VECTORISATION,
) -> Path:
    """``<data_dir>/<task>/<quality>.h5`` (and its card) from the committed SAC behaviour
    policy of ``task`` (``expert``, ``medium``) or the union of those two files
    (``medium-expert``, collecting a missing part first)."""

    spec = get_mujoco_task(task)
    path = dataset_path(data_dir, spec.name, quality)
    if quality == "medium-expert":
        parts = []
        for part in ("expert", "medium"):
            part_path = dataset_path(data_dir, spec.name, part)
            if not part_path.exists():
                collect_behaviour_dataset(spec, part, data_dir, policy_dir, episodes, seed,
                                          vector)  # fmt: skip
            parts.append(read_continuous_dataset(part_path, spec))
        data = ContinuousEpisodeData.concatenate([d for d, _ in parts])
        return write_mujoco_dataset(
            path, data, spec, quality, "union of the expert and medium datasets",
            f"{parts[0][1].behaviour_checkpoint} + {parts[1][1].behaviour_checkpoint}", seed,
            {"parts": [str(dataset_path(data_dir, spec.name, q)) for q in ("expert", "medium")]},
        )  # fmt: skip
    if quality not in ("expert", "medium"):
        raise HissdError(f"quality {quality!r}: expected one of "
                         f"{', '.join(BEHAVIOUR_QUALITIES)} or random")  # fmt: skip
    checkpoint = Path(policy_dir) / spec.name / f"{quality}.msgpack"
    if not checkpoint.exists():
        raise HissdError(f"{checkpoint}: no {quality} behaviour policy for {spec.name} (train "
                         f"one: hissd behavior train --map {spec.name}, then hissd behavior "
                         "export)")  # fmt: skip
    policy, actor = load_policy(checkpoint, stochastic=True)
    record = read_json(checkpoint.with_suffix(".json"), "behaviour checkpoint record")
    # distinct seeds so medium-expert never holds the same episode twice
    data = collect_mujoco_episodes(policy, actor, spec, episodes, seed * 2 + (quality == "medium"),
                                   vector)  # fmt: skip
    description = (f"SAC ({ACTOR_TEXT[config_from_record(record['config']).actor]}; "
                   f"hissd.mamujoco.sac) after {record['env_steps']:,} environment steps, "
                   f"sampled actions, re-evaluated return "
                   f"{record['reevaluation']['return']:,.0f}")  # fmt: skip
    return write_mujoco_dataset(path, data, spec, quality, description,
                                checkpoint_name(checkpoint), seed,
                                {"behaviour_env_steps": record["env_steps"]})  # fmt: skip

