"""The SAC learner's checkpoints: ``ckpt_<env steps>.msgpack`` (actor and critic) with its
``.json`` record, read back as the actor and critic a run starts from (``init_from``) or as
a policy and its parameters (the evaluator, the collector, the export)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp

from hissd.learner_checkpoints import (
    read_checkpoint_record,
    read_params_tree,
    restore_params,
    write_params_checkpoint,
)
from hissd.mamujoco.env import MujocoTaskSpec, get_mujoco_task
from hissd.mamujoco.sac_config import SACConfig, config_from_record
from hissd.mamujoco.sac_networks import SACPolicy, TwinCritic, actor_for, policy_for

if TYPE_CHECKING:  # the learner state starts from a checkpoint; saving one needs only its type
    from hissd.mamujoco.sac_update import LearnerState

CHECKPOINT_FORMAT = "hissd-sac-v1"
WHAT = "SAC checkpoint"


# ------------------------------------------------------------------------------ checkpoints
def save_checkpoint(directory: Path, state: LearnerState, config: SACConfig, env_steps: int,
                    evaluation: dict) -> Path:  # fmt: skip
    """``ckpt_<env steps>.msgpack`` (actor and critic) and its ``.json``."""
    record = {"format": CHECKPOINT_FORMAT, "task": config.task, "env_steps": env_steps,
              "updates": int(state.updates), "config": dataclasses.asdict(config),
              "evaluation": evaluation}  # fmt: skip
    return write_params_checkpoint(directory / f"ckpt_{env_steps:08d}.msgpack",
                                   {"actor": state.actor, "critic": state.critic}, record)


def load_actor_critic(path: str | Path, actor: Any, critic: Any) -> tuple[Any, Any]:
    """Actor and critic parameters of a checkpoint, shaped like the templates."""
    path = Path(path)
    read_checkpoint_record(path, CHECKPOINT_FORMAT)
    restored = restore_params(path, {"actor": actor, "critic": critic}, WHAT)
    return restored["actor"], restored["critic"]


def load_policy(path: str | Path, stochastic: bool = True) -> tuple[SACPolicy, Any]:
    """``(policy, actor params)`` of a checkpoint (or an exported actor), for the evaluator
    and the collector. An exported ``expert.msgpack`` holds the actor only."""
    path = Path(path)
    meta = read_checkpoint_record(path, CHECKPOINT_FORMAT)
    config = config_from_record(meta["config"])
    spec = get_mujoco_task(config.task)
    joint = jnp.zeros((1, spec.num_agents * spec.feature_size))
    template = jax.eval_shape(lambda: actor_for(config, spec).init(jax.random.PRNGKey(0), joint))
    raw = read_params_tree(path, WHAT)
    target = {"actor": template}
    if "critic" in raw:
        target["critic"] = _critic_template(config, spec)
    return policy_for(config, spec, stochastic), restore_params(path, target, WHAT, raw)["actor"]


def _critic_template(config: SACConfig, spec: MujocoTaskSpec) -> Any:
    joint = jnp.zeros((1, spec.num_agents * spec.feature_size))
    actions = jnp.zeros((1, spec.num_agents * spec.action_dim))
    return jax.eval_shape(lambda: TwinCritic(config.hidden).init(jax.random.PRNGKey(0), joint,
                                                                  actions))
