"""The paper's skill figures: t-SNE of HiSSD's common skills and of its task-specific
skills in four time windows of the episodes, coloured by task.

For each map the trained policy plays greedy episodes (the same jit-compiled rollout as
data collection) and records, for every living agent at every step, its common skill
``c_t^k`` (the planner's own-token output) and its task-specific skill ``z_t^k``. Common
skills should mix across tasks (they are shared); task-specific skills should separate
by task. Beside the pictures, ``skills.json`` gives a number for that: the silhouette
score of the task labels (cosine distance, in the skill space itself, not the t-SNE
plane), from -1 (mixed) to 1 (separated).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import jax
import numpy as np
from sklearn.manifold import TSNE
from sklearn.metrics import silhouette_score

from hissd.envs import SmaxTask, get_map
from hissd.errors import HissdError
from hissd.evaluation import task_key
from hissd.experiments.plots import pyplot, save_figure
from hissd.io import provenance, write_json
from hissd.rollout import make_episode_rollout
from hissd.trained import load_trained_policy

WINDOWS = 4  # quarters of each episode's length


def record_skills(
    policy, params, task_name: str, episodes: int, seed: int
) -> dict[str, np.ndarray]:
    """``{"common_skill": [n, d], "task_skill": [n, d], "window": [n]}`` over the living
    agents of every step of ``episodes`` greedy episodes of ``task_name``."""
    def extras(params, carry, env_state, tokens, avail):
        return {**policy.skills(params, carry, tokens), "alive": tokens.agent_alive}

    task = SmaxTask(task_name)
    rollout = jax.jit(make_episode_rollout(policy, task, episodes, greedy=True, extras=extras))
    out = jax.device_get(rollout(params, task_key(seed, task_name)))
    k = task.num_agents
    filled = out["filled"].astype(bool)  # [B, T]
    alive = out["alive"][..., :k].astype(bool) & filled[..., None]  # [B, T, K]
    steps = np.arange(filled.shape[1])[None, :] / np.maximum(out["length"][:, None], 1)
    window = np.minimum((steps * WINDOWS).astype(int), WINDOWS - 1)  # [B, T]
    b, t, agent = np.nonzero(alive)
    return {
        "common_skill": out["common_skill"][b, t, agent],
        "task_skill": out["task_skill"][b, t, agent],
        "window": window[b, t],
    }


def _subsample(n: int, limit: int, rng: np.random.Generator) -> np.ndarray:
    return np.sort(rng.choice(n, size=limit, replace=False)) if n > limit else np.arange(n)


def _tsne(points: np.ndarray, seed: int) -> np.ndarray:
    perplexity = float(min(30, max(2, len(points) // 4)))
    return TSNE(n_components=2, perplexity=perplexity, init="pca", random_state=seed,
                metric="cosine").fit_transform(points)  # fmt: skip


def _silhouette(points: np.ndarray, labels: np.ndarray) -> float | None:
    if len(set(labels.tolist())) < 2 or len(points) <= len(set(labels.tolist())):
        return None
    return float(silhouette_score(points, labels, metric="cosine"))


def _scatter(ax, embedding: np.ndarray, labels: np.ndarray, names: Sequence[str]) -> None:
    for index, name in enumerate(names):
        chosen = labels == index
        ax.scatter(embedding[chosen, 0], embedding[chosen, 1], s=6, alpha=0.6, label=name)
    ax.set_xticks([])
    ax.set_yticks([])


def skill_figures(
    run_dir: str | Path,
    maps: Sequence[str],
    out: str | Path,
    episodes: int = 8,
    seed: int = 0,
    points_per_map: int = 400,
) -> dict[str, Path]:
    """Write ``skills_common.png``, ``skills_task.png`` and ``skills.json`` into ``out``."""
    for name in maps:
        get_map(name)
    method, params, record = load_trained_policy(run_dir)
    if not hasattr(method.policy, "skills"):
        raise HissdError(f"{Path(run_dir) / 'config.json'}: method {record['method']!r} has no "
                         "common and task-specific skills; expected a HiSSD run")  # fmt: skip
    rng = np.random.default_rng(seed)
    common, task, window, labels = [], [], [], []
    for index, name in enumerate(maps):
        skills = record_skills(method.policy, params, name, episodes, seed)
        keep = _subsample(len(skills["window"]), points_per_map, rng)
        common.append(skills["common_skill"][keep])
        task.append(skills["task_skill"][keep])
        window.append(skills["window"][keep])
        labels.append(np.full(len(keep), index))
    common, task = np.concatenate(common), np.concatenate(task)
    window, labels = np.concatenate(window), np.concatenate(labels)

    out = Path(out)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 4.6))
    _scatter(ax, _tsne(common, seed), labels, maps)
    ax.set_title(f"common skills ({record['method']}), t-SNE")
    ax.legend(fontsize="small", markerscale=2)
    paths = {"common": save_figure(fig, out / "skills_common.png")}

    fig, axes = plt.subplots(1, WINDOWS, figsize=(4 * WINDOWS, 4))
    silhouettes = {"common_skill": _silhouette(common, labels), "task_skill": {}}
    for w, ax in enumerate(axes):
        chosen = window == w
        if chosen.sum() > 5:
            _scatter(ax, _tsne(task[chosen], seed), labels[chosen], maps)
        ax.set_title(f"task-specific skills, episode quarter {w + 1}")
        silhouettes["task_skill"][f"quarter_{w + 1}"] = _silhouette(task[chosen], labels[chosen])
    axes[-1].legend(fontsize="small", markerscale=2)
    paths["task"] = save_figure(fig, out / "skills_task.png")
    silhouettes["task_skill_all_steps"] = _silhouette(task, labels)
    paths["json"] = write_json(out / "skills.json", {
        "checkpoint": str(run_dir), "maps": list(maps), "episodes_per_map": episodes,
        "points": {name: int((labels == i).sum()) for i, name in enumerate(maps)},
        "silhouette_by_task_cosine": silhouettes, "provenance": provenance(),
    })  # fmt: skip
    return paths
