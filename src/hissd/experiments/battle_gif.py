"""An animated GIF of one greedy episode of a trained policy on any map.

The episode is played by the same jit-compiled rollout as data collection, recording
every unit's position, health and whether it is alive at each step (including the state
after the final step). Allies are blue, enemies red; a unit's opacity is its remaining
health, dead units are grey crosses.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import jax
import numpy as np
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.colors import to_rgb

from hissd.envs import SmaxTask, get_map
from hissd.evaluation import task_key
from hissd.experiments.plots import pyplot
from hissd.rollout import make_episode_rollout
from hissd.trained import load_trained_policy


def record_episode(policy, params, task_name: str, seed: int = 0) -> dict[str, np.ndarray]:
    """``positions [T, N, 2]``, ``health [T, N]`` (fraction of the maximum), ``alive
    [T, N]`` for ``T = length + 1`` frames, plus ``won``, ``length`` and ``num_allies``."""
    task = SmaxTask(task_name)
    max_health = task.env.unit_type_health

    def extras(params, carry, env_state, tokens, avail):
        units = env_state.state
        return {"positions": units.unit_positions, "alive": units.unit_alive,
                "health": units.unit_health / max_health[units.unit_types]}  # fmt: skip

    rollout = jax.jit(make_episode_rollout(policy, task, 1, greedy=True, extras=extras))
    out = jax.device_get(rollout(params, task_key(seed, task_name)))
    length = int(out["length"][0])
    frames = slice(0, length + 1)
    return {
        "positions": out["positions"][0, frames], "alive": out["alive"][0, frames].astype(bool),
        "health": np.clip(out["health"][0, frames], 0, 1), "won": bool(out["won"][0]),
        "length": length, "num_allies": task.num_agents,
        "size": (float(task.env.map_width), float(task.env.map_height)),
    }  # fmt: skip


def render_gif(episode: dict, title: str, path: str | Path, fps: int = 8) -> Path:
    """Draw the frames of :func:`record_episode` and write them as a GIF (atomically)."""
    plt = pyplot()
    k = episode["num_allies"]
    width, height = episode["size"]
    fig, ax = plt.subplots(figsize=(5, 5))
    # the battle happens in a small part of the map: frame the units' whole path
    low = np.maximum(episode["positions"].min((0, 1)) - 2.0, 0.0)
    high = np.minimum(episode["positions"].max((0, 1)) + 2.0, (width, height))
    side = (high - low).max()
    centre = (low + high) / 2
    ax.set_xlim(centre[0] - side / 2, centre[0] + side / 2)
    ax.set_ylim(centre[1] - side / 2, centre[1] + side / 2)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    colours = np.array(["tab:blue"] * k + ["tab:red"] * (episode["alive"].shape[1] - k))
    living = ax.scatter([], [], s=60)
    dead = ax.scatter([], [], s=30, marker="x", c="grey")

    def draw(t: int):
        pos, alive, health = episode["positions"][t], episode["alive"][t], episode["health"][t]
        living.set_offsets(pos[alive] if alive.any() else np.empty((0, 2)))
        rgb = [to_rgb(c) for c in colours[alive]]
        opacity = 0.25 + 0.75 * health[alive]
        living.set_facecolor([(*c, a) for c, a in zip(rgb, opacity, strict=True)])
        dead.set_offsets(pos[~alive] if (~alive).any() else np.empty((0, 2)))
        last = t == len(episode["positions"]) - 1
        outcome = (" - won" if episode["won"] else " - lost") if last else ""
        ax.set_title(f"{title}\nstep {t}/{episode['length']}: allies {alive[:k].sum()}, "
                     f"enemies {alive[k:].sum()}{outcome}", fontsize=9)  # fmt: skip
        return living, dead

    frames = list(range(len(episode["positions"]))) + [len(episode["positions"]) - 1] * fps
    animation = FuncAnimation(fig, draw, frames=frames, blit=False)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".gif", dir=path.parent)
    os.close(fd)
    try:
        animation.save(tmp, writer=PillowWriter(fps=fps))
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)
        plt.close(fig)
    return path


def replay_gif(run_dir: str | Path, task_name: str, out: str | Path, seed: int = 0,
               fps: int = 8) -> tuple[Path, dict]:  # fmt: skip
    """Play one greedy episode of the run's final policy on ``task_name`` and write a GIF."""
    get_map(task_name)
    method, params, record = load_trained_policy(run_dir)
    episode = record_episode(method.policy, params, task_name, seed)
    title = f"{record['method']} on {task_name} (trained on {record['train_config']['task_set']})"
    return render_gif(episode, title, out, fps), episode
