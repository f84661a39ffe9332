"""The PPO learner's checkpoints: ``ckpt_<update>.msgpack`` (the acting policy's
parameters) with its ``.json`` record, read back as a run's starting parameters
(``init_from``, also from an episode-batch MAPPO checkpoint), as the run's config, or as
a policy and its parameters for the evaluator."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp

from hissd.behavior.agents import ActorCritic
from hissd.behavior.mappo_checkpoints import load_params as load_mappo
from hissd.behavior.ppo_config import PPOConfig, agent_for
from hissd.envs.maps import get_map
from hissd.envs.smax import SmaxTask
from hissd.envs.tokens import observation_tokens, state_tokens
from hissd.errors import HissdError
from hissd.learner_checkpoints import (
    read_checkpoint_record,
    restore_params,
    write_params_checkpoint,
)

if TYPE_CHECKING:  # the learner state starts from a checkpoint; saving one needs only its type
    from hissd.behavior.ppo_update import LearnerState

CHECKPOINT_FORMAT = "hissd-ppo-v2"


# ----------------------------------------------------------------------------- checkpoints
def save_checkpoint(
    directory: Path, state: LearnerState, config: PPOConfig, agent: ActorCritic, evaluation: dict
) -> Path:
    """``ckpt_<update>.msgpack`` (the acting policy's parameters) and its ``.json``."""
    update = int(state.update)
    record = {"format": CHECKPOINT_FORMAT, "update": update, "env_steps": int(state.env_steps),
              "agent": config.agent, "centralised": agent.centralised,
              "config": dataclasses.asdict(config), "evaluation": evaluation}  # fmt: skip
    return write_params_checkpoint(directory / f"ckpt_{update:05d}.msgpack",
                                   agent.policy_params(state.params), record)


def _policy_template(agent: ActorCritic, task: SmaxTask):
    def init():
        _, tr = task.reset(jax.random.PRNGKey(0))
        layout = task.layout()
        tokens = observation_tokens(layout, tr.obs, jnp.full((task.num_agents,), -1))
        return agent.policy_params(agent.init(jax.random.PRNGKey(0), tokens,
                                              state_tokens(layout, tr.world_state)))  # fmt: skip

    return jax.eval_shape(init)


def load_params(path: str | Path, template: Any) -> Any:
    """Learner parameters from a checkpoint of this learner (policy params, plus a fresh
    critic where the agent's policy holds none) or of the episode-batch MAPPO learner."""
    path = Path(path)
    meta = read_checkpoint_record(path)
    if meta.get("format") != CHECKPOINT_FORMAT:  # a MAPPO-v1 checkpoint: actor + critic
        if set(template) != {"actor", "critic"}:
            raise HissdError(f"{path}: a MAPPO checkpoint cannot start a "
                             f"{meta.get('agent', 'MAT')} learner")  # fmt: skip
        actor, critic = load_mappo(path, template["actor"], template["critic"])
        return {"actor": actor, "critic": critic}
    if set(template) == {"actor", "critic"}:
        if meta.get("agent") != "mappo":
            raise HissdError(f"{path}: field 'agent' is {meta.get('agent')!r}, expected 'mappo'")
        return {"actor": restore_params(path, template["actor"]),
                "critic": template["critic"]}  # fmt: skip
    if meta.get("agent") != "mat":
        raise HissdError(f"{path}: field 'agent' is {meta.get('agent')!r}, expected 'mat'")
    return restore_params(path, template)


def checkpoint_config(path: str | Path) -> tuple[dict, PPOConfig]:
    """``(metadata, config of the run)`` of a checkpoint of this learner."""
    path = Path(path)
    meta = read_checkpoint_record(path, CHECKPOINT_FORMAT)
    fields = {f.name for f in dataclasses.fields(PPOConfig)}
    return meta, PPOConfig(**{k: v for k, v in meta["config"].items() if k in fields})


def load_policy(path: str | Path):
    """``(policy, params)`` of a checkpoint of this learner, ready for the evaluator."""
    path = Path(path)
    _, config = checkpoint_config(path)
    agent = agent_for(config)
    task = SmaxTask(get_map(config.map))
    params = restore_params(path, _policy_template(agent, task), "behaviour checkpoint")
    return agent.policy(), params
