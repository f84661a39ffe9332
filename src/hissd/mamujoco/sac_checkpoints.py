"""The SAC learner's checkpoints: ``ckpt_<env steps>.msgpack`` (actor and critic) with its
``.json`` record, read back as the actor and critic a run starts from (``init_from``) or as
a policy and its parameters (the evaluator, the collector, the export)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from hissd.errors import HissdError
from hissd.io import atomic_write_bytes, write_json
from hissd.mamujoco.env import MujocoTaskSpec, get_mujoco_task
from hissd.mamujoco.sac_config import SACConfig, config_from_record
from hissd.mamujoco.sac_networks import SACPolicy, TwinCritic, actor_for, policy_for

if TYPE_CHECKING:  # the learner state starts from a checkpoint; saving one needs only its type
    from hissd.mamujoco.sac_update import LearnerState

CHECKPOINT_FORMAT = "hissd-sac-v1"


# ------------------------------------------------------------------------------ checkpoints
def save_checkpoint(directory: Path, state: LearnerState, config: SACConfig, env_steps: int,
                    evaluation: dict) -> Path:  # fmt: skip
    """``ckpt_<env steps>.msgpack`` (actor and critic) and its ``.json``."""
    path = directory / f"ckpt_{env_steps:08d}.msgpack"
    params = jax.device_get({"actor": state.actor, "critic": state.critic})
    atomic_write_bytes(path, serialization.msgpack_serialize(serialization.to_state_dict(params)))
    meta = {"format": CHECKPOINT_FORMAT, "task": config.task, "env_steps": env_steps,
            "updates": int(state.updates), "config": dataclasses.asdict(config),
            "evaluation": evaluation}  # fmt: skip
    write_json(path.with_suffix(".json"), meta)
    return path


def _read_meta(path: Path) -> dict:
    try:
        meta = json.loads(path.with_suffix(".json").read_text())
    except (OSError, ValueError) as e:
        raise HissdError(f"{path.with_suffix('.json')}: cannot read checkpoint metadata "
                         f"({e})") from None  # fmt: skip
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise HissdError(f"{path.with_suffix('.json')}: field 'format' is "
                         f"{meta.get('format')!r}, expected {CHECKPOINT_FORMAT!r}")  # fmt: skip
    return meta


def _restore(path: Path, template: Any) -> Any:
    try:
        raw = serialization.msgpack_restore(path.read_bytes())
        restored = serialization.from_state_dict(template, raw)
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise HissdError(f"{path}: cannot read the SAC checkpoint ({e})") from None
    for got, want in zip(jax.tree.leaves(restored), jax.tree.leaves(template), strict=True):
        if np.shape(got) != np.shape(want):
            raise HissdError(f"{path}: a parameter has shape {np.shape(got)}, expected "
                             f"{np.shape(want)} (checkpoint of another network size?)")  # fmt: skip
    return restored


def load_actor_critic(path: str | Path, actor: Any, critic: Any) -> tuple[Any, Any]:
    """Actor and critic parameters of a checkpoint, shaped like the templates."""
    path = Path(path)
    _read_meta(path)
    restored = _restore(path, {"actor": actor, "critic": critic})
    return restored["actor"], restored["critic"]


def load_policy(path: str | Path, stochastic: bool = True) -> tuple[SACPolicy, Any]:
    """``(policy, actor params)`` of a checkpoint (or an exported actor), for the evaluator
    and the collector. An exported ``expert.msgpack`` holds the actor only."""
    path = Path(path)
    meta = _read_meta(path)
    config = config_from_record(meta["config"])
    spec = get_mujoco_task(config.task)
    joint = jnp.zeros((1, spec.num_agents * spec.feature_size))
    template = jax.eval_shape(lambda: actor_for(config, spec).init(jax.random.PRNGKey(0), joint))
    try:
        stored = set(serialization.msgpack_restore(path.read_bytes()))
    except (OSError, ValueError) as e:
        raise HissdError(f"{path}: cannot read the SAC checkpoint ({e})") from None
    target = {"actor": template}
    if "critic" in stored:
        target["critic"] = _critic_template(config, spec)
    return policy_for(config, spec, stochastic), _restore(path, target)["actor"]


def _critic_template(config: SACConfig, spec: MujocoTaskSpec) -> Any:
    joint = jnp.zeros((1, spec.num_agents * spec.feature_size))
    actions = jnp.zeros((1, spec.num_agents * spec.action_dim))
    return jax.eval_shape(lambda: TwinCritic(config.hidden).init(jax.random.PRNGKey(0), joint,
                                                                  actions))
