"""The PPO learner's checkpoints: ``ckpt_<update>.msgpack`` (the acting policy's
parameters) with its ``.json`` record, read back as a run's starting parameters
(``init_from``, also from an episode-batch MAPPO checkpoint), as the run's config, or as
a policy and its parameters for the evaluator."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from hissd.behavior.agents import ActorCritic
from hissd.behavior.mappo_checkpoints import load_params as load_mappo
from hissd.behavior.ppo_config import PPOConfig, agent_for
from hissd.envs.maps import get_map
from hissd.envs.smax import SmaxTask
from hissd.envs.tokens import observation_tokens, state_tokens
from hissd.errors import HissdError
from hissd.io import atomic_write_bytes, write_json

if TYPE_CHECKING:  # the learner state starts from a checkpoint; saving one needs only its type
    from hissd.behavior.ppo_update import LearnerState

CHECKPOINT_FORMAT = "hissd-ppo-v2"


# ----------------------------------------------------------------------------- checkpoints
def save_checkpoint(
    directory: Path, state: LearnerState, config: PPOConfig, agent: ActorCritic, evaluation: dict
) -> Path:
    """``ckpt_<update>.msgpack`` (the acting policy's parameters) and its ``.json``."""
    update = int(state.update)
    path = directory / f"ckpt_{update:05d}.msgpack"
    params = jax.device_get(agent.policy_params(state.params))
    atomic_write_bytes(path, serialization.msgpack_serialize(serialization.to_state_dict(params)))
    meta = {"format": CHECKPOINT_FORMAT, "update": update, "env_steps": int(state.env_steps),
            "agent": config.agent, "centralised": agent.centralised,
            "config": dataclasses.asdict(config), "evaluation": evaluation}  # fmt: skip
    write_json(path.with_suffix(".json"), meta)
    return path


def _policy_template(agent: ActorCritic, task: SmaxTask):
    def init():
        _, tr = task.reset(jax.random.PRNGKey(0))
        layout = task.layout()
        tokens = observation_tokens(layout, tr.obs, jnp.full((task.num_agents,), -1))
        return agent.policy_params(agent.init(jax.random.PRNGKey(0), tokens,
                                              state_tokens(layout, tr.world_state)))  # fmt: skip

    return jax.eval_shape(init)


def _restore(path: Path, template: Any, what: str) -> Any:
    try:
        raw = serialization.msgpack_restore(path.read_bytes())
        restored = serialization.from_state_dict(template, raw)
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise HissdError(f"{path}: cannot read {what} ({e})") from None
    for got, want in zip(jax.tree.leaves(restored), jax.tree.leaves(template), strict=True):
        if np.shape(got) != np.shape(want):
            raise HissdError(f"{path}: a parameter has shape {np.shape(got)}, expected "
                             f"{np.shape(want)} (checkpoint of another network size?)")  # fmt: skip
    return restored


def load_params(path: str | Path, template: Any) -> Any:
    """Learner parameters from a checkpoint of this learner (policy params, plus a fresh
    critic where the agent's policy holds none) or of the episode-batch MAPPO learner."""
    path = Path(path)
    meta = _read_meta(path.with_suffix(".json"))
    if meta.get("format") != CHECKPOINT_FORMAT:  # a MAPPO-v1 checkpoint: actor + critic
        if set(template) != {"actor", "critic"}:
            raise HissdError(f"{path}: a MAPPO checkpoint cannot start a "
                             f"{meta.get('agent', 'MAT')} learner")  # fmt: skip
        actor, critic = load_mappo(path, template["actor"], template["critic"])
        return {"actor": actor, "critic": critic}
    if set(template) == {"actor", "critic"}:
        if meta.get("agent") != "mappo":
            raise HissdError(f"{path}: field 'agent' is {meta.get('agent')!r}, expected 'mappo'")
        return {"actor": _restore(path, template["actor"], "checkpoint"),
                "critic": template["critic"]}  # fmt: skip
    if meta.get("agent") != "mat":
        raise HissdError(f"{path}: field 'agent' is {meta.get('agent')!r}, expected 'mat'")
    return _restore(path, template, "checkpoint")


def _read_meta(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise HissdError(f"{path}: cannot read checkpoint metadata ({e})") from None


def checkpoint_config(path: str | Path) -> tuple[dict, PPOConfig]:
    """``(metadata, config of the run)`` of a checkpoint of this learner."""
    path = Path(path)
    meta = _read_meta(path.with_suffix(".json"))
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise HissdError(f"{path.with_suffix('.json')}: field 'format' is "
                         f"{meta.get('format')!r}, expected {CHECKPOINT_FORMAT!r}")  # fmt: skip
    fields = {f.name for f in dataclasses.fields(PPOConfig)}
    return meta, PPOConfig(**{k: v for k, v in meta["config"].items() if k in fields})


def load_policy(path: str | Path):
    """``(policy, params)`` of a checkpoint of this learner, ready for the evaluator."""
    path = Path(path)
    _, config = checkpoint_config(path)
    agent = agent_for(config)
    task = SmaxTask(get_map(config.map))
    params = _restore(path, _policy_template(agent, task), "behaviour checkpoint")
    return agent.policy(), params
