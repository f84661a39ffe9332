"""The episode-batch MAPPO learner's checkpoints: ``ckpt_<update>.msgpack`` (actor and
critic) with its ``.json`` record, the resume file, the best checkpoint of a finished
run, and reading a checkpoint back as parameters or as a policy."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
from flax import serialization

from hissd.behavior.mappo_networks import Actor, MappoPolicy
from hissd.envs.maps import get_map
from hissd.envs.smax import SmaxTask
from hissd.envs.tokens import observation_tokens
from hissd.errors import HissdError
from hissd.io import atomic_write_bytes
from hissd.learner_checkpoints import read_params_tree, restore_params, write_params_checkpoint
from hissd.runs import SUMMARY

if TYPE_CHECKING:  # the learner starts from a checkpoint; saving one needs only its types
    from hissd.behavior.mappo import MappoConfig, TrainState


# ----------------------------------------------------------------------------- checkpoints
CHECKPOINT_FORMAT = "hissd-mappo-v1"


def save_checkpoint(
    directory: Path, state: TrainState, config: MappoConfig, evaluation: dict
) -> Path:
    """``ckpt_<update>.msgpack`` (actor + critic) and ``ckpt_<update>.json`` (metadata)."""
    update = int(state.update)
    record = {"format": CHECKPOINT_FORMAT, "update": update, "env_steps": int(state.env_steps),
              "config": dataclasses.asdict(config), "evaluation": evaluation}  # fmt: skip
    return write_params_checkpoint(directory / f"ckpt_{update:05d}.msgpack",
                                   {"actor": state.actor, "critic": state.critic}, record)


def save_resume_state(directory: Path, state: TrainState) -> None:
    """Everything needed to continue training (optimizer state and key included)."""
    atomic_write_bytes(directory / "resume.msgpack", serialization.to_bytes(jax.device_get(state)))


def best_checkpoint(run_dir: str | Path) -> Path:
    """The checkpoint of a finished run with the highest sampled win rate."""
    run_dir = Path(run_dir)
    try:
        best = json.loads((run_dir / SUMMARY).read_text())["best"]
    except (OSError, ValueError, KeyError) as e:
        raise HissdError(f"{run_dir / SUMMARY}: no finished MAPPO run here ({e})") from None
    return run_dir / f"ckpt_{best['update']:05d}.msgpack"


def load_params(path: str | Path, actor_template, critic_template=None):
    """Actor (and critic) parameters of a checkpoint file (msgpack, no code is run).

    ``path`` may also be a finished run directory (its best checkpoint is used). Without
    a critic template only the actor is read. Exported behaviour policies hold no critic;
    starting from one (a curriculum) keeps the template's fresh critic.
    """
    path = Path(path)
    if path.is_dir():
        path = best_checkpoint(path)
    raw = read_params_tree(path, "MAPPO checkpoint")
    critic_kept = critic_template is not None and isinstance(raw, dict) and "critic" not in raw
    restored = {"critic": critic_template} if critic_kept else {}
    wanted = {"actor": actor_template}
    if critic_template is not None and not critic_kept:
        wanted["critic"] = critic_template
    for name, template in wanted.items():
        if not isinstance(raw, dict) or name not in raw:
            raise HissdError(f"{path}: field {name!r} is missing from the MAPPO checkpoint")
        restored[name] = restore_params(path, template, "MAPPO checkpoint", raw[name], name)
    return restored["actor"], restored.get("critic")


def load_mappo_actor(path: str | Path, meta: dict) -> tuple[Any, Any]:
    """The policy and actor parameters of one of this learner's checkpoints (``meta``: its
    JSON record); :func:`hissd.behavior.policies.load_actor` reads either learner's."""
    path = Path(path)
    hidden = meta["config"]["hidden"]
    spec = get_map(meta["config"]["map"])
    task = SmaxTask(spec)

    def actor_template():
        _, tr = task.reset(jax.random.PRNGKey(0))
        tokens = observation_tokens(task.layout(), tr.obs, jnp.full((task.num_agents,), -1))
        return Actor(hidden).init(jax.random.PRNGKey(0), tokens)

    # shapes only: running the reset and init op by op would compile each op (~6 s)
    actor, _ = load_params(path, jax.eval_shape(actor_template))
    return MappoPolicy(hidden), actor
