"""How alike two behaviour policies play: the greedy-action agreement matrix.

A multi-task dataset is as diverse as the policies that made it. For the source maps of a
task set, map ``B``'s expert data records, at every step, the action each agent of ``B``'s
expert *sampled*; map ``A``'s expert can act on the same observations (the entity-token
networks act on any map). The agreement of ``A`` on ``B`` is the share of ``B``'s living
agent-steps on which ``A``'s greedy action is the recorded one. The diagonal (``A = B``) is
the policy's own greedy-vs-sampled agreement (how far from deterministic its data is);
an off-diagonal entry near the diagonal says ``A`` would have made much the same data.

**Living agent-step**: a recorded step ``t < episode_length`` (``filled[t] = 1``, the
episode convention of :class:`hissd.data.EpisodeData`) and an agent whose entity tokens
mark it alive, ``ObservationTokens.agent_alive`` (the slot holds an agent and its own
observed health is positive, :func:`hissd.envs.tokens.observation_tokens`). It is the mask
of the offline sampler (``agent_mask = filled & tokens.agent_alive``,
:mod:`hissd.data.sampler`) and of the distillation loss (:mod:`hissd.behavior.distill`);
the collector records *stop* for the other agents, whose action nobody chose.

The policy acts as the collector played: tokens of the data's map at its own sizes
(``TokenLayout.for_map``, as ``SmaxTask.layout()``), the previous recorded joint action
as the last actions (``-1`` at an episode's first step), the recorded availability masks,
and ``policy.act(..., greedy=True)`` from ``policy.initial_carry`` (every behaviour policy
is feed-forward; a recurrent one is refused). MAT's greedy joint action is its own
autoregressive greedy decode of the step. The steps are vmapped and jit-compiled in
fixed-size chunks (the last one padded), one compiled program per (policy, map).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import numpy as np

from hissd.behavior.policies import checkpoint_name, load_actor
from hissd.compilation import jit
from hissd.data import DatasetNotFoundError, EpisodeData, dataset_path, read_dataset
from hissd.envs.maps import MapSpec, get_map
from hissd.envs.tokens import TokenLayout, observation_tokens, pad_avail_actions
from hissd.errors import HissdError
from hissd.experiments.plots import pyplot, save_figure
from hissd.io import atomic_write_text, provenance, write_json
from hissd.progress import progress_bar
from hissd.runs import read_json

DEFAULT_CHUNK = 4096  # recorded steps per compiled call
EXPERT_CHECKPOINT = "expert.msgpack"
AGREEMENT_FILES = ("agreement.json", "agreement.md", "agreement.png")

EXPLANATION = (
    "Each entry is the share of the living agent-steps of data B (the expert dataset of "
    "map B: its expert's sampled actions) on which the expert policy of map A, acting "
    "greedily on the same observations, chooses the action recorded in B's data. A living "
    "agent-step is a recorded step of an episode (filled) and an agent alive at it (its "
    "own observed health is positive); dead agents and padded steps do not count. The "
    "diagonal is each policy's own greedy-vs-sampled agreement (below 1 as far as its "
    "sampling departs from its greedy choice), the reference for its column: an entry A on "
    "B close to B's diagonal entry means policy A would have made much the same choices as "
    "B's expert on B's situations, so the datasets are less diverse than their maps; an "
    "entry far below it means the two policies play differently there."
)


@dataclass(frozen=True)
class AgreementCounts:
    """Living agent-steps of a dataset and those on which a policy's greedy action is the
    recorded one; ``share`` is their ratio (``None`` without living agent-steps)."""

    living: int
    agreeing: int

    @property
    def share(self) -> float | None:
        return self.agreeing / self.living if self.living else None


def _recorded(data: EpisodeData) -> dict[str, np.ndarray]:
    """The recorded steps (``filled``), flattened ``[M, ...]``: observations, the previous
    recorded joint action (``-1`` at an episode's first step), availability, actions."""
    actions = data.actions[..., 0].astype(np.int32)  # [N, T, K]
    last = np.concatenate([np.full_like(actions[:, :1], -1), actions[:, :-1]], axis=1)
    real = data.filled[..., 0] > 0
    return dict(obs=data.obs[real], last=last[real], avail=data.avail_actions[real] > 0,
                actions=actions[real])  # fmt: skip


def _check_feed_forward(policy: Any, layout: TokenLayout) -> None:
    if jax.tree.leaves(policy.initial_carry(layout)):
        raise HissdError(
            f"{type(policy).__name__} is recurrent: its greedy action depends on the episode's "
            "history, and the agreement is defined per recorded step for feed-forward policies"
        )


def greedy_step_actions(
    policy: Any, params: Any, data: EpisodeData, spec: MapSpec,
    chunk: int = DEFAULT_CHUNK, compile_mode: str = "optimized",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """``(greedy, living, recorded)``, ``[M, K]`` each over the ``M`` recorded steps of
    ``data`` (episode-major, ``filled`` steps only): the policy's greedy action, whether
    the agent was alive (module docstring) and the recorded action."""
    if data.num_agents != spec.num_allies or data.obs.shape[-1] != spec.obs_size:
        raise HissdError(f"data of {data.num_agents} agents and observations of "
                         f"{data.obs.shape[-1]} values are not {spec.name}'s "
                         f"({spec.num_allies}, {spec.obs_size})")  # fmt: skip
    layout = TokenLayout.for_map(spec)
    _check_feed_forward(policy, layout)
    k = spec.num_allies
    steps = _recorded(data)
    m = len(steps["actions"])
    if m == 0:
        empty = np.zeros((0, k), np.int32)
        return empty, empty.astype(bool), empty
    size = max(1, min(chunk, m))
    chunks = -(-m // size)

    def one_step(obs, last, avail):
        tokens = observation_tokens(layout, obs, last)
        action, _ = policy.act(params, policy.initial_carry(layout), tokens,
                               pad_avail_actions(layout, avail), jax.random.PRNGKey(0), True)
        return action[:k].astype(np.int32), tokens.agent_alive[:k]  # fmt: skip

    program = jit(jax.vmap(one_step), compile_mode)
    greedy, living = [], []
    for i in range(chunks):
        part = {name: steps[name][i * size: (i + 1) * size] for name in ("obs", "last", "avail")}
        pad = size - len(part["obs"])
        if pad:  # zero steps: no living agent, only stop available (padded agents' rule)
            part = {name: np.concatenate([x, np.zeros((pad, *x.shape[1:]), x.dtype)])
                    for name, x in part.items()}  # fmt: skip
        actions, alive = jax.device_get(program(part["obs"], part["last"], part["avail"]))
        greedy.append(actions[: size - pad])
        living.append(alive[: size - pad])
    return np.concatenate(greedy), np.concatenate(living), steps["actions"]


def policy_agreement_counts(
    policy: Any, params: Any, data: EpisodeData, spec: MapSpec,
    chunk: int = DEFAULT_CHUNK, compile_mode: str = "optimized",
) -> AgreementCounts:  # fmt: skip
    """:class:`AgreementCounts` of a loaded policy (``hissd.policy.Policy``) on ``data``."""
    greedy, living, recorded = greedy_step_actions(policy, params, data, spec, chunk,
                                                   compile_mode)  # fmt: skip
    return AgreementCounts(living=int(living.sum()),
                           agreeing=int(((greedy == recorded) & living).sum()))  # fmt: skip


def checkpoint_agreement(
    checkpoint: str | Path, data: EpisodeData, spec: MapSpec,
    chunk: int = DEFAULT_CHUNK, compile_mode: str = "optimized",
) -> AgreementCounts:  # fmt: skip
    """:class:`AgreementCounts` of the greedy policy of a behaviour checkpoint (any format
    :func:`hissd.behavior.policies.load_actor` reads) on ``data`` of map ``spec``."""
    checkpoint = Path(checkpoint)
    if not checkpoint.exists():
        raise HissdError(f"{checkpoint}: no behaviour checkpoint there")
    policy, params = load_actor(checkpoint)
    return policy_agreement_counts(policy, params, data, spec, chunk, compile_mode)


def _expert_checkpoint(policy_dir: Path, name: str) -> Path:
    path = policy_dir / name / EXPERT_CHECKPOINT
    for required in (path, path.with_suffix(".json")):
        if not required.exists():
            raise HissdError(
                f"{required}: no expert behaviour checkpoint for {name}; make it with "
                f"`hissd behavior train --map {name}` and `hissd behavior export --run "
                f"runs/behavior/{name} --out {policy_dir / name}`"
            )
    return path


def _expert_dataset(data_dir: Path, name: str) -> Path:
    path = dataset_path(data_dir, name, "expert")
    if not path.exists():
        raise DatasetNotFoundError(
            path, None, f"no expert dataset for {name}; collect it with "
            f"`hissd data collect --maps {name} --quality expert --out {data_dir}`",
        )  # fmt: skip
    return path


def agreement_matrix(
    maps: Sequence[str], policy_dir: str | Path, data_dir: str | Path,
    episodes: int | None = None, chunk: int = DEFAULT_CHUNK, compile_mode: str = "optimized",
    progress: bool = False,
) -> dict:  # fmt: skip
    """The agreement of every map's expert (``policy_dir/<A>/expert.msgpack``) on every
    map's expert data (``data_dir/<B>/expert.h5``), ``episodes``: only the first N
    episodes of each dataset (all: ``None``). Every file is checked before any is used.

    Returns a JSON-serialisable record: ``matrix[A][B]`` (shares), the counts
    (``living_agent_steps[B]``, ``agreeing_agent_steps[A][B]``), the episodes used, each
    dataset's sha256 and each checkpoint's name.
    """
    maps = list(maps)
    if not maps:
        raise HissdError("agreement: no maps given")
    if len(set(maps)) != len(maps):
        raise HissdError(f"agreement: a map is named twice in {', '.join(maps)}")
    if episodes is not None and episodes < 1:
        raise HissdError(f"agreement: episodes must be at least 1, got {episodes}")
    policy_dir, data_dir = Path(policy_dir), Path(data_dir)
    specs = {name: get_map(name) for name in maps}
    checkpoints = {name: _expert_checkpoint(policy_dir, name) for name in maps}
    data_paths = {name: _expert_dataset(data_dir, name) for name in maps}

    datasets, infos = {}, {}
    for name in maps:
        data, info = read_dataset(data_paths[name], specs[name])
        infos[name] = {"file": str(data_paths[name]), "sha256": info.checksum,
                       "episodes_in_file": data.num_episodes}  # fmt: skip
        datasets[name] = data if episodes is None else data.select(slice(0, episodes))
    counts: dict[str, dict[str, AgreementCounts]] = {}
    policies = {}
    with progress_bar(enabled=progress, unit="pairs") as bar:
        job = bar.add_task("agreement", total=len(maps) ** 2)
        for a in maps:
            meta = read_json(checkpoints[a].with_suffix(".json"), "behaviour checkpoint record")
            policies[a] = {"checkpoint": checkpoint_name(checkpoints[a]),
                           "format": meta.get("format"),
                           "agent": meta.get("agent", "mappo")}  # fmt: skip
            policy, params = load_actor(checkpoints[a])
            counts[a] = {}
            for b in maps:
                counts[a][b] = policy_agreement_counts(policy, params, datasets[b], specs[b],
                                                       chunk, compile_mode)  # fmt: skip
                bar.update(job, advance=1, description=f"agreement {a} on {b}")
    living = {b: counts[maps[0]][b].living for b in maps}
    for a in maps:  # the living agent-steps are the data's, whichever policy acts
        assert all(counts[a][b].living == living[b] for b in maps), (a, living)
    return {
        "kind": "greedy-action agreement of expert behaviour policies",
        "definition": EXPLANATION,
        "maps": maps,
        "matrix": {a: {b: counts[a][b].share for b in maps} for a in maps},
        "agreeing_agent_steps": {a: {b: counts[a][b].agreeing for b in maps} for a in maps},
        "living_agent_steps": living,
        "episodes_limit": episodes,
        "episodes": {b: datasets[b].num_episodes for b in maps},
        "recorded_steps": {b: int((datasets[b].filled > 0).sum()) for b in maps},
        "datasets": infos,
        "policies": policies,
        "provenance": provenance(),
    }


def _share_text(share: float | None) -> str:
    return "-" if share is None or not math.isfinite(share) else f"{share:.3f}"


def agreement_markdown(result: dict, title: str) -> str:
    """The Markdown report: the matrix (rows: acting policy A, columns: data B, 3
    decimals), what the numbers mean, and the data and policies they come from."""
    maps = result["maps"]
    limit = result.get("episodes_limit")
    lines = [f"# {title}", "", result.get("definition", EXPLANATION), "",
             "| policy A \\ data B | " + " | ".join(maps) + " |",
             "|---|" + "---:|" * len(maps)]  # fmt: skip
    for a in maps:
        row = [_share_text(result["matrix"][a][b]) for b in maps]
        lines.append(f"| {a} | " + " | ".join(row) + " |")
    lines += ["", "Data (B)" + (f", first {limit} episodes of each file" if limit else "") + ":",
              "", "| data B | episodes | recorded steps | living agent-steps | sha256 |",
              "|---|---:|---:|---:|---|"]  # fmt: skip
    for b in maps:
        lines.append(f"| {b} | {result['episodes'][b]:,} | {result['recorded_steps'][b]:,} | "
                     f"{result['living_agent_steps'][b]:,} | "
                     f"`{result['datasets'][b]['sha256'][:16]}` |")  # fmt: skip
    lines += ["", "Policies (A):", "", "| policy A | checkpoint | format | agent |",
              "|---|---|---|---|"]  # fmt: skip
    for a in maps:
        p = result["policies"][a]
        lines.append(f"| {a} | `{p['checkpoint']}` | {p['format']} | {p['agent']} |")
    return "\n".join(lines) + "\n"


def plot_agreement(result: dict, path: str | Path, title: str) -> Path:
    """``agreement.png``: the matrix as a heatmap (0 to 1), every value annotated."""
    plt = pyplot()
    maps = result["maps"]
    values = np.array([[np.nan if result["matrix"][a][b] is None else result["matrix"][a][b]
                        for b in maps] for a in maps], float)  # fmt: skip
    size = 1.2 + 1.1 * len(maps)
    fig, ax = plt.subplots(figsize=(size + 1.2, size))
    image = ax.imshow(values, vmin=0.0, vmax=1.0, cmap="viridis")
    for i in range(len(maps)):
        for j in range(len(maps)):
            v = values[i, j]
            ax.text(j, i, _share_text(None if np.isnan(v) else float(v)), ha="center",
                    va="center", color="black" if not np.isnan(v) and v > 0.6 else "white")
    ax.set_xticks(range(len(maps)), maps, rotation=30, ha="right")
    ax.set_yticks(range(len(maps)), maps)
    ax.set(xlabel="data B (expert dataset)", ylabel="acting policy A (expert, greedy)")
    ax.set_title(title, fontsize=10)
    fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04, label="agreement")
    return save_figure(fig, path)


def write_agreement(result: dict, out_dir: str | Path,
                    title: str = "Greedy-action agreement") -> dict[str, Path]:  # fmt: skip
    """Write ``agreement.json``, ``agreement.md`` and ``agreement.png`` to ``out_dir``
    (each atomically); returns their paths by kind."""
    out_dir = Path(out_dir)
    paths = {"json": out_dir / AGREEMENT_FILES[0], "markdown": out_dir / AGREEMENT_FILES[1],
             "plot": out_dir / AGREEMENT_FILES[2]}  # fmt: skip
    write_json(paths["json"], {"title": title, **result})
    atomic_write_text(paths["markdown"], agreement_markdown(result, title))
    plot_agreement(result, paths["plot"], title)
    return paths
