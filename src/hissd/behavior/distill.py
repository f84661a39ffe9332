"""Distil a behaviour policy from episodes: the imitation step of expert iteration.

:class:`~hissd.behavior.search.RolloutSearch` plays better than the policy it searches
with (9m_vs_10m: 0.53 -> 0.72), but its ceiling is set by that policy's own play, which
fills the simulated futures. Expert iteration (Anthony et al., 2017, "Thinking Fast and
Slow"; the policy target of Silver et al., 2017) lifts the ceiling: train the policy to
imitate the search's actions, then search again with the stronger policy.
:func:`distill` is that imitation step for the PPO learner's agents: behaviour cloning
(the mean negative log-likelihood of the data's actions over the living agents of every
recorded step, ``agent.evaluate``, so MAT's decoder is teacher-forced on the data's joint
action) from a starting checkpoint, on one or more datasets of the checkpoint's map. It
writes a checkpoint of the PPO learner's format (``distilled.msgpack``), which
``hissd behavior train --init-from`` continues with PPO and ``load_policy`` plays.

Only the policy learns: MAPPO's critic is not in a policy checkpoint and starts afresh
under PPO (as for any ``init_from``); MAT's shared encoder learns, its value head does not.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import serialization

from hissd.behavior.ppo_checkpoints import CHECKPOINT_FORMAT, checkpoint_config
from hissd.behavior.ppo_config import agent_for
from hissd.behavior.ppo_update import init_state
from hissd.compilation import jit
from hissd.data import read_dataset
from hissd.envs.maps import get_map
from hissd.envs.smax import SmaxTask
from hissd.envs.tokens import (
    observation_tokens,
    pad_avail_actions,
    previous_actions,
    state_tokens,
)
from hissd.errors import HissdError
from hissd.evaluation import make_evaluator, task_key
from hissd.io import atomic_write_bytes, provenance, write_json
from hissd.progress import progress_bar

DISTILLED = "distilled.msgpack"


@dataclass(frozen=True)
class DistillConfig:
    """Behaviour-cloning settings (``hissd behavior distill ... key=value``)."""

    epochs: int = 10
    minibatch: int = 1024  # recorded steps (each with all its agents) per gradient step
    lr: float = 3e-4
    max_grad_norm: float = 0.5
    # weight of the agent-steps whose recorded action is not the starting policy's greedy
    # one (the decisions a search changed), against 1 for the others
    changed_weight: float = 1.0
    seed: int = 0
    eval_episodes: int = 256  # sampled-action episodes of the distilled policy; 0: none
    compile: str = "optimized"


def recorded_steps(datasets: list[Path], map_name: str) -> dict[str, np.ndarray]:
    """Every recorded step of the datasets (``[M, ...]``): observations, the previous
    joint action (``-1`` at an episode's first step), availability, world state, actions."""
    spec = get_map(map_name)
    parts = []
    for path in datasets:
        data, info = read_dataset(path, spec)
        if info.task != map_name:
            raise HissdError(f"{path}: field 'task' is {info.task!r}, expected {map_name!r} "
                             "(the starting checkpoint's map)")  # fmt: skip
        actions = data.actions[..., 0].astype(np.int32)
        last = np.asarray(previous_actions(actions))
        real = data.filled[..., 0] > 0
        parts.append(dict(obs=data.obs[real], last=last[real],
                          avail=data.avail_actions[real], state=data.state[real],
                          actions=actions[real]))  # fmt: skip
    return {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}


def make_epoch(agent: Any, task: SmaxTask, config: DistillConfig, steps: int):
    """``epoch(params, opt_state, data, key) -> (params, opt_state, metrics)``: one pass
    over ``steps`` recorded steps in shuffled minibatches (one compiled program)."""
    layout = task.layout()
    optimizer = optax.chain(optax.clip_by_global_norm(config.max_grad_norm),
                            optax.adam(config.lr))  # fmt: skip
    batches = max(1, steps // config.minibatch)
    size = min(config.minibatch, steps)

    def one_step(obs, last, avail, state):
        tokens = observation_tokens(layout, obs, last)
        return tokens, pad_avail_actions(layout, avail), state_tokens(layout, state)

    def loss_fn(params, batch):
        """Mean negative log-likelihood of the data's actions over the living agents."""
        tokens, avail, states = jax.vmap(one_step)(batch["obs"], batch["last"], batch["avail"],
                                                   batch["state"])  # fmt: skip
        actions = jnp.pad(batch["actions"], ((0, 0), (0, layout.max_agents - task.num_agents)))
        log_prob, _, _ = jax.vmap(agent.evaluate, in_axes=(None, 0, 0, 0, 0))(
            params, tokens, avail, states, actions)
        weight = tokens.agent_alive * jnp.pad(batch["weight"], ((0, 0), (0, actions.shape[1]
                                                                         - task.num_agents)))
        return -(log_prob * weight).sum() / jnp.maximum(weight.sum(), 1e-6)

    def epoch(params, opt_state, data, key):
        order = jax.random.permutation(key, steps)[: batches * size].reshape(batches, size)

        def minibatch(carry, idx):
            params, opt_state = carry
            loss, grads = jax.value_and_grad(loss_fn)(params,
                                                      jax.tree.map(lambda x: x[idx], data))
            updates, opt_state = optimizer.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), loss

        (params, opt_state), losses = jax.lax.scan(minibatch, (params, opt_state), order)
        return params, opt_state, {"nll": losses.mean()}

    return optimizer, jit(epoch, config.compile)


def greedy_actions(policy: Any, policy_params: Any, task: SmaxTask,
                   steps: dict) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """``(actions, alive)``, ``[M, K]`` each: the policy's greedy action at every recorded
    step of :func:`recorded_steps`, and which agents were alive to take it."""
    layout = task.layout()

    def greedy(obs, last, avail):
        tokens = observation_tokens(layout, obs, last)
        action, _ = policy.act(policy_params, policy.initial_carry(layout), tokens,
                               pad_avail_actions(layout, avail), jax.random.PRNGKey(0), True)
        return action[: task.num_agents], tokens.agent_alive[: task.num_agents]

    actions, alive = jax.jit(jax.vmap(greedy))(steps["obs"], steps["last"], steps["avail"])
    return np.asarray(actions), np.asarray(alive)


def step_weights(agent: Any, task: SmaxTask, params: Any, data: dict,
                 changed_weight: float) -> np.ndarray:  # fmt: skip
    """``[M, K]`` weights of the recorded agent-steps in the imitation loss:
    ``changed_weight`` where the recorded action is not the starting policy's greedy one,
    1 elsewhere (all 1 when ``changed_weight`` is 1)."""
    weight = np.ones(data["actions"].shape, np.float32)
    if changed_weight != 1.0:
        greedy, _ = greedy_actions(agent.policy(), agent.policy_params(params), task, data)
        weight[greedy != data["actions"]] = changed_weight
    return weight


def distill(
    init: str | Path, datasets: list[str | Path], out_dir: str | Path,
    config: DistillConfig = DistillConfig(), progress: bool = True,
) -> dict:  # fmt: skip
    """Behaviour-clone the agent of checkpoint ``init`` on ``datasets``; write
    ``out_dir/distilled.msgpack`` (+ ``.json``) and return its metadata."""
    init, out_dir = Path(init), Path(out_dir)
    meta, ppo_config = checkpoint_config(init)
    task = SmaxTask(get_map(ppo_config.map))
    agent = agent_for(ppo_config)
    data = recorded_steps([Path(p) for p in datasets], ppo_config.map)
    steps = len(data["actions"])
    if steps == 0:
        raise HissdError(f"{datasets[0]}: no recorded steps to distil from")
    key = jax.random.PRNGKey(config.seed)
    # the learner's parameters as PPO would start from the checkpoint (MAPPO: a fresh critic)
    params = init_state(dataclasses.replace(ppo_config, init_from=str(init), num_envs=1),
                        task, agent).params  # fmt: skip
    data["weight"] = step_weights(agent, task, params, data, config.changed_weight)
    optimizer, epoch = make_epoch(agent, task, config, steps)
    opt_state = optimizer.init(params)
    device_data = jax.device_put(data)
    history, started = [], time.perf_counter()
    with progress_bar(enabled=progress, unit="epochs") as bar:
        job = bar.add_task(f"distil {ppo_config.map}", total=config.epochs)
        for i in range(config.epochs):
            params, opt_state, metrics = epoch(params, opt_state, device_data,
                                               jax.random.fold_in(key, i))  # fmt: skip
            history.append({"epoch": i + 1, "nll": float(metrics["nll"])})
            bar.update(job, advance=1, description=f"distil {ppo_config.map} "
                                                   f"nll {history[-1]['nll']:.3f}")  # fmt: skip
    evaluation = None
    if config.eval_episodes:
        evaluate = make_evaluator(agent.policy(), task, config.eval_episodes, greedy=False)
        result = jax.device_get(evaluate(agent.policy_params(params),
                                         task_key(config.seed, ppo_config.map)))  # fmt: skip
        evaluation = {"episodes": config.eval_episodes,
                      "sampled_win_rate": float(np.mean(result["won"]))}  # fmt: skip
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / DISTILLED
    policy_params = jax.device_get(agent.policy_params(params))
    atomic_write_bytes(path, serialization.msgpack_serialize(
        serialization.to_state_dict(policy_params)))  # fmt: skip
    record = {
        "format": CHECKPOINT_FORMAT, "update": 0, "env_steps": 0, "agent": ppo_config.agent,
        "centralised": agent.centralised, "config": meta["config"],
        "distilled": {"from": str(init), "datasets": [str(p) for p in datasets],
                      "recorded_steps": steps, "config": dataclasses.asdict(config),
                      "curve": history, "wall_s": time.perf_counter() - started},
        "evaluation": evaluation, "provenance": provenance(),
    }  # fmt: skip
    write_json(path.with_suffix(".json"), record)
    return record
