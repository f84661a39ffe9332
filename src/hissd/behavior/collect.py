"""Collection of the offline datasets from behaviour policies (SPEC section 3).

- expert: 2000 episodes sampled from the behaviour run's best checkpoint;
- medium: 2000 episodes from the checkpoint whose win rate is closest to half the
  expert's (it must lie within 0.4 to 0.6 of it);
- medium-expert: the union of the two;
- medium-replay: the training episodes the learner kept until it reached the medium
  checkpoint, subsampled to a recorded size.

Collection is the episode-batch rollout of :mod:`hissd.behavior.rollout`, jit-compiled
and vmapped over episodes, in chunks. The behaviour policies themselves live in
``behavior_policies/<map>/`` (committed) or in a run directory of
``hissd behavior train``.
"""

from __future__ import annotations

import io
import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np
from flax import serialization

from hissd.behavior.mappo import load_actor
from hissd.behavior.replay import read_replay
from hissd.behavior.rollout import make_episode_rollout
from hissd.compilation import jit
from hissd.data import DatasetInfo, EpisodeData, read_dataset, write_dataset
from hissd.envs.maps import DEFAULT_EPISODE_LIMIT, MapSpec, get_map
from hissd.envs.smax import SmaxTask
from hissd.errors import HissdError
from hissd.io import atomic_write_bytes, write_json

DEFAULT_EPISODES = 2000
MEDIUM_BAND = (0.4, 0.6)  # medium win rate as a fraction of the expert's


def repository_root() -> Path:
    return Path(__file__).resolve().parents[3]


DEFAULT_POLICY_DIR = repository_root() / "behavior_policies"


def episodes_to_data(arrays: dict[str, np.ndarray]) -> EpisodeData:
    """Rollout arrays (see :data:`hissd.behavior.rollout.EpisodeArrays`) as :class:`EpisodeData`."""
    filled = arrays["filled"].astype(np.int64)
    return EpisodeData(
        obs=arrays["obs"],
        state=arrays["state"],
        actions=arrays["actions"][..., None].astype(np.int64) * filled[..., None, None],
        avail_actions=arrays["avail_actions"].astype(np.int32),
        reward=(arrays["reward"] * filled)[..., None],
        terminated=(arrays["terminated"] & (filled > 0))[..., None].astype(np.uint8),
        filled=filled[..., None],
        won=arrays["won"],
        episode_return=(arrays["reward"] * filled).sum(1),
        episode_length=arrays["length"],
    )


def collect_episodes(
    checkpoint: str | Path,
    spec: MapSpec,
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    chunk: int = 500,
    progress: bool = True,
    compile_mode: str = "optimized",
    search: dict | None = None,
) -> EpisodeData:
    """Sample ``episodes`` episodes of ``spec`` from a behaviour checkpoint (stochastic;
    ``compile_mode``: see :mod:`hissd.compilation`). ``search`` (``{"candidates": C,
    "horizon": H}``) improves the checkpoint's policy by :class:`RolloutSearch`."""
    from hissd.behavior.search import RolloutSearch
    from hissd.progress import progress_bar

    policy, params = load_actor(checkpoint)
    task = SmaxTask(spec)
    if search:
        policy = RolloutSearch(policy, task, **search)
    chunk = min(chunk, episodes)
    rollout = jit(make_episode_rollout(policy, task, chunk, greedy=False), compile_mode)
    parts = []
    key = jax.random.PRNGKey(seed)
    with progress_bar(enabled=progress, unit="episodes") as bar:
        job = bar.add_task(f"collecting {spec.name}", total=episodes)
        done = 0
        while done < episodes:
            key, sub = jax.random.split(key)
            out = jax.device_get(rollout(params, sub))
            take = min(chunk, episodes - done)
            parts.append({k: v[:take] for k, v in out.items()})
            done += take
            bar.update(job, completed=done)
    return episodes_to_data({k: np.concatenate([p[k] for p in parts]) for k in parts[0]})


# --------------------------------------------------------------------- behaviour policies
@dataclass(frozen=True)
class BehaviorCheckpoints:
    """The checkpoints a map's datasets come from, with their evaluated win rates."""

    map: str
    expert: Path
    expert_win_rate: float
    medium: Path | None  # None: only the expert was exported (no medium run yet)
    medium_win_rate: float | None
    medium_update: int | None
    replay: Path | None  # directory of replay chunks, if kept

    def require_medium(self) -> None:
        if self.medium is None:
            raise HissdError(
                f"no medium behaviour policy for {self.map}: only its expert was exported; "
                "train a medium run (scripts/train_behavior_medium.sh) and export again"
            )


def _curve(run_dir: Path) -> list[dict]:
    path = run_dir / "evaluations.jsonl"
    if not path.exists():
        raise HissdError(f"{path}: no behaviour evaluations (train with `hissd behavior train`)")
    return [json.loads(line) for line in path.read_text().splitlines()]


def select_checkpoints(
    run_dir: str | Path, medium_run: str | Path | None = None, expert_only: bool = False
) -> BehaviorCheckpoints:
    """Expert = highest sampled win rate; medium = closest to half of it (within the band).

    ``medium_run`` is a second run on the same map trained from scratch, for experts
    trained from a neighbour's policy whose own curve starts above medium level; the
    medium checkpoint and the replay episodes then come from it. Works on a training run
    directory and on an exported ``behavior_policies/<map>``.
    """
    run_dir = Path(run_dir)
    exported = run_dir / "behavior.json"
    if exported.exists():
        meta = json.loads(exported.read_text())
        medium = meta.get("medium")
        return BehaviorCheckpoints(
            map=meta["map"], expert=run_dir / "expert.msgpack",
            expert_win_rate=meta["expert"]["sampled_win_rate"],
            medium=run_dir / "medium.msgpack" if medium else None,
            medium_win_rate=medium["sampled_win_rate"] if medium else None,
            medium_update=medium["update"] if medium else None,
            replay=(run_dir / "replay") if (run_dir / "replay").exists() else None,
        )  # fmt: skip
    curve = _curve(run_dir)
    expert = max(curve, key=lambda e: e["sampled_win_rate"])
    selection = run_dir / SELECTION_FILE
    if selection.exists():  # the re-evaluated choice (reevaluate_expert) overrides the curve
        chosen_update = json.loads(selection.read_text())["chosen"]
        expert = {"update": chosen_update["update"],
                  "sampled_win_rate": chosen_update["reevaluated_win_rate"]}  # fmt: skip
    config = json.loads((run_dir / "config.json").read_text())["config"]
    if expert_only:
        return BehaviorCheckpoints(
            map=config["map"], expert=run_dir / f"ckpt_{expert['update']:05d}.msgpack",
            expert_win_rate=expert["sampled_win_rate"], medium=None, medium_win_rate=None,
            medium_update=None, replay=None,
        )  # fmt: skip
    medium_dir = Path(medium_run) if medium_run else run_dir
    candidates = _curve(medium_dir) if medium_run else [
        e for e in curve if e["update"] <= expert["update"]
    ]
    target = expert["sampled_win_rate"] / 2
    medium = min(candidates, key=lambda e: abs(e["sampled_win_rate"] - target))
    low, high = (f * expert["sampled_win_rate"] for f in MEDIUM_BAND)
    if not low <= medium["sampled_win_rate"] <= high:
        raise HissdError(
            f"{medium_dir / 'evaluations.jsonl'}: no checkpoint has a win rate within "
            f"{MEDIUM_BAND[0]}-{MEDIUM_BAND[1]} of the expert's {expert['sampled_win_rate']:.3f}"
            f" (closest {medium['sampled_win_rate']:.3f} at update {medium['update']}); "
            "train a medium run from scratch (scripts/train_behavior_medium.sh)"
        )
    return BehaviorCheckpoints(
        map=config["map"], expert=run_dir / f"ckpt_{expert['update']:05d}.msgpack",
        expert_win_rate=expert["sampled_win_rate"],
        medium=medium_dir / f"ckpt_{medium['update']:05d}.msgpack",
        medium_win_rate=medium["sampled_win_rate"], medium_update=medium["update"],
        replay=medium_dir / "replay",
    )  # fmt: skip


SELECTION_FILE = "selection.json"
REEVALUATION_EPISODES = 1024


def reevaluate_expert(
    run_dir: str | Path,
    candidates: int = 5,
    episodes: int = REEVALUATION_EPISODES,
    seed: int = 1,
    progress: bool = True,
) -> dict:
    """Choose a run's expert without the winner's curse; writes ``selection.json``.

    The checkpoint with the best win rate on a 128-256-episode learning curve is, among
    many checkpoints of similar strength, mostly the luckiest one. The ``candidates`` best
    of the curve are therefore evaluated again on ``episodes`` fresh episodes (sampled
    actions, as the data is collected; another seed than the curve's) and the best of
    *that* evaluation is the expert. :func:`select_checkpoints` then uses this choice.
    """
    from hissd.evaluation import make_evaluator, task_key
    from hissd.progress import progress_bar

    run_dir = Path(run_dir)
    curve = _curve(run_dir)
    config = json.loads((run_dir / "config.json").read_text())["config"]
    best = sorted(curve, key=lambda e: -e["sampled_win_rate"])[:candidates]
    task = SmaxTask(get_map(config["map"]))
    key = task_key(seed + 1000, config["map"])  # the curve's evaluations used task_key(seed)
    evaluate = None
    rows = []
    with progress_bar(enabled=progress, unit="checkpoints") as bar:
        job = bar.add_task(f"re-evaluating {config['map']}", total=len(best))
        for entry in best:
            policy, params = load_actor(run_dir / f"ckpt_{entry['update']:05d}.msgpack")
            if evaluate is None:  # every checkpoint of a run has the same network
                evaluate = make_evaluator(policy, task, episodes, greedy=False)
            won = np.asarray(jax.device_get(evaluate(params, key))["won"])
            rows.append({"update": entry["update"], "curve_win_rate": entry["sampled_win_rate"],
                         "reevaluated_win_rate": float(won.mean())})  # fmt: skip
            bar.update(job, advance=1)
    chosen = max(rows, key=lambda r: r["reevaluated_win_rate"])
    record = {"rule": f"best of the {candidates} best curve checkpoints, re-evaluated on "
                      f"{episodes} sampled-action episodes", "episodes": episodes,
              "candidates": rows, "chosen": chosen}  # fmt: skip
    write_json(run_dir / SELECTION_FILE, record)
    return record


def _run_totals(run_dir: Path, curve: list[dict]) -> dict:
    """Updates, env steps and wall time of a run, finished (summary.json) or stopped."""
    summary_path = run_dir / "summary.json"
    if summary_path.exists():
        summary = json.loads(summary_path.read_text())
        return {k: summary[k] for k in ("updates", "env_steps", "wall_s")} | {"finished": True}
    last = curve[-1]
    return {"updates": last["update"], "env_steps": last["env_steps"], "wall_s": last["wall_s"],
            "finished": False}  # fmt: skip


def _export_replay(chosen: BehaviorCheckpoints, out: Path, budget_mb: float, seed: int) -> dict:
    """The training episodes up to the medium checkpoint, subsampled to fit ``budget_mb``."""
    from hissd.behavior.replay import ReplayWriter

    chunks = [c for c in sorted(chosen.replay.glob("chunk_*.h5"))
              if int(c.stem.split("_")[1]) <= chosen.medium_update]  # fmt: skip
    arrays = read_replay(chosen.replay, chosen.medium_update)
    kept = len(arrays.get("won", []))
    if out.exists():
        shutil.rmtree(out)
    if not kept:
        return {"kept_episodes": 0, "exported_episodes": 0}
    bytes_per_episode = sum(c.stat().st_size for c in chunks) / kept
    n = min(kept, max(1, int(budget_mb * 2**20 / bytes_per_episode)))
    keep = np.sort(np.random.default_rng(seed).choice(kept, n, replace=False))
    writer = ReplayWriter(out, get_map(chosen.map), DEFAULT_EPISODE_LIMIT)
    episodes = {k: v[keep] for k, v in arrays.items() if k != "update"}
    writer.append(episodes, chosen.medium_update)
    writer.flush()
    return {"kept_episodes": kept, "exported_episodes": n, "up_to_update": chosen.medium_update}


def export_behavior(
    run_dir: str | Path,
    out_dir: str | Path,
    replay_budget_mb: float = 3.0,
    medium_run: str | Path | None = None,
    expert_only: bool = False,
    search: dict | None = None,
) -> Path:
    """Copy a run's expert and medium actors and its learning curve to ``out_dir``, with
    the training episodes up to the medium checkpoint (the medium-replay source),
    subsampled to about ``replay_budget_mb`` so that the files can be committed."""
    run_dir, out_dir = Path(run_dir), Path(out_dir)
    if not (run_dir / SELECTION_FILE).exists():
        reevaluate_expert(run_dir)
    chosen = select_checkpoints(run_dir, medium_run, expert_only)
    out_dir.mkdir(parents=True, exist_ok=True)
    curve = _curve(run_dir)
    medium_curve = _curve(Path(medium_run)) if medium_run else curve
    meta = {"map": chosen.map, "medium": None}
    for quality, ckpt in (("expert", chosen.expert), ("medium", chosen.medium)):
        if ckpt is None:
            continue
        by_update = {e["update"]: e for e in (curve if quality == "expert" else medium_curve)}
        ckpt_meta = json.loads(ckpt.with_suffix(".json").read_text())
        if ckpt_meta.get("format") == "hissd-mappo-v1":
            # the collector needs the actor only; the critic would double the committed size
            raw = serialization.msgpack_restore(ckpt.read_bytes())
            data = serialization.msgpack_serialize({"actor": raw["actor"]})
        else:  # the PPO learner's checkpoints already hold only the acting policy
            data = ckpt.read_bytes()
        atomic_write_bytes(out_dir / f"{quality}.msgpack", data)
        ckpt_meta["source"] = str(ckpt.name)
        write_json(out_dir / f"{quality}.json", ckpt_meta)
        meta[quality] = by_update[ckpt_meta["update"]]
    if (run_dir / SELECTION_FILE).exists():
        meta["selection"] = json.loads((run_dir / SELECTION_FILE).read_text())
    if chosen.replay is not None and chosen.replay.exists():
        meta["replay"] = _export_replay(chosen, out_dir / "replay", replay_budget_mb, seed=0)
    config = json.loads((run_dir / "config.json").read_text())["config"]
    if "agent" in config:
        meta["learner"] = f"PPO, {config['agent'].upper()}"
    meta["run"] = _run_totals(run_dir, curve)
    meta["curve"] = curve
    if medium_run:
        meta["medium_run"] = _run_totals(Path(medium_run), medium_curve)
        meta["medium_curve"] = medium_curve
    if search:
        played = collect_episodes(chosen.expert, get_map(chosen.map), REEVALUATION_EPISODES,
                                  seed=2, chunk=256, search=search)  # fmt: skip
        meta["search"] = {**search, "episodes": REEVALUATION_EPISODES,
                          "win_rate": float(np.mean(played.won)),
                          "mean_return": float(np.mean(played.episode_return))}  # fmt: skip
    write_json(out_dir / "behavior.json", meta)
    return out_dir


# Expert win-rate targets (SPEC section 3, from the paper's expert data).
EXPERT_TARGETS = {"3m": 0.95, "5m": 0.95, "10m": 0.95, "2s3z": 0.95, "2s4z": 0.95,
                  "3s5z": 0.95, "9m_vs_10m": 0.90, "5m_vs_6m": 0.70}  # fmt: skip


def _sparkline(curve: list[dict], points: int = 8) -> str:
    """Sampled win rate at ``points`` evenly spaced evaluations: ``0.12 0.35 ...``."""
    if not curve:
        return "-"
    idx = np.unique(np.linspace(0, len(curve) - 1, min(points, len(curve))).round().astype(int))
    return " ".join(f"{curve[i]['sampled_win_rate']:.2f}" for i in idx)


def plot_curve(meta: dict, path: Path) -> None:
    """``curve.png``: sampled (and greedy) win rate against environment steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curve = meta["curve"]
    steps = np.array([e["env_steps"] for e in curve]) / 1e6
    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=100)
    ax.plot(steps, [e["sampled_win_rate"] for e in curve], label="sampled")
    if all("greedy_win_rate" in e for e in curve):
        ax.plot(steps, [e["greedy_win_rate"] for e in curve], label="greedy", alpha=0.6)
    target = EXPERT_TARGETS.get(meta["map"])
    if target is not None:
        ax.axhline(target, color="grey", linestyle=":", label=f"target {target:.2f}")
    ax.set(xlabel="environment steps (M)", ylabel="win rate", ylim=(0, 1.02),
           title=f"{meta['map']}: {meta.get('learner', 'MAPPO (episode batches)')}")  # fmt: skip
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())


def summarise_policies(policy_dir: str | Path = DEFAULT_POLICY_DIR) -> str:
    """A Markdown table of the committed behaviour policies: each run's steps, wall time,
    win-rate curve, expert and medium checkpoints, against the expert targets."""
    policy_dir = Path(policy_dir)
    lines = [
        "# Behaviour policies", "",
        "Written by `hissd behavior summary` from each map's `behavior.json`. Win rates are",
        "of the sampling (stochastic) policy, the one the datasets are collected with: on",
        "the learning curve 128 (episode-batch MAPPO learner) or 256 (PPO learner) episodes",
        "per checkpoint; the expert of a PPO run is re-evaluated on 1024 fresh episodes and",
        "chosen on that (`selection.json`), so its number is not the curve's luckiest. The",
        "curve column lists the sampled win rate at 8 evenly spaced evaluations; `curve.png`",
        "beside each map's files plots every evaluation against environment steps.", "",
        "| map | learner | target | expert (update) | medium (update) | env steps | wall min "
        "| finished | curve | medium-replay episodes |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for meta_path in sorted(policy_dir.glob("*/behavior.json")):
        meta = json.loads(meta_path.read_text())
        name, run = meta["map"], meta["run"]
        expert, medium = meta["expert"], meta.get("medium")
        target = EXPERT_TARGETS.get(name)
        expert_rate = meta.get("selection", {}).get("chosen", {}).get(
            "reevaluated_win_rate", expert["sampled_win_rate"])
        search = meta.get("search")
        if search and "win_rate" in search:  # the data is collected with the search
            expert_rate = search["win_rate"]
        reached = "" if target is None else (" (met)" if expert_rate >= target
                                             else " (not met)")  # fmt: skip
        medium_text = ("-" if not medium
                       else f"{medium['sampled_win_rate']:.3f} ({medium['update']})")  # fmt: skip
        if meta.get("medium_run"):
            medium_text += " from a from-scratch run"
        replay = meta.get("replay", {}).get("exported_episodes", 0)
        finished = "yes" if run["finished"] else "stopped"
        learner = meta.get("learner", "MAPPO (episode batches)")
        reevaluated = " re-evaluated" if "selection" in meta else ""
        if search:
            reevaluated = (f" with search {search['candidates']},{search['horizon']} (policy "
                           f"alone {meta['selection']['chosen']['reevaluated_win_rate']:.3f})")
        lines.append(
            f"| {name} | {learner} | {'-' if target is None else f'{target:.2f}'}{reached} "
            f"| {expert_rate:.3f}{reevaluated} ({expert['update']}) | {medium_text} "
            f"| {run['env_steps']:,} | {run['wall_s'] / 60:.0f} | {finished} "
            f"| {_sparkline(meta['curve'])} | {replay or '-'} |"
        )
        plot_curve(meta, meta_path.parent / "curve.png")
    return "\n".join(lines) + "\n"


def expert_search(policy_dir: Path) -> dict | None:
    """The rollout-search settings of a map's expert (``"search"`` in ``behavior.json``,
    set by ``hissd behavior export --search C,H``), or None."""
    meta_path = Path(policy_dir) / "behavior.json"
    if not meta_path.exists():
        return None
    search = json.loads(meta_path.read_text()).get("search")
    return None if not search else {"candidates": int(search["candidates"]),
                                    "horizon": int(search["horizon"])}  # fmt: skip


def describe_behaviour_policy(checkpoint: Path) -> str:
    """What made the data, for the card; says when the policy is centralised."""
    meta = json.loads(checkpoint.with_suffix(".json").read_text())
    if meta.get("format") == "hissd-mappo-v1":
        return "MAPPO (hissd.behavior.mappo, decentralised actor)"
    if meta.get("centralised"):
        return (f"{meta['agent'].upper()} (hissd.behavior.ppo), centralised: each agent's "
                "action depends on every agent's observation and on the earlier agents' "
                "actions")  # fmt: skip
    return f"{meta['agent'].upper()} (hissd.behavior.ppo, decentralised actor)"


# ------------------------------------------------------------------------------ datasets
def dataset_path(data_dir: str | Path, task: str, quality: str) -> Path:
    return Path(data_dir) / task / f"{quality}.h5"


def collect_quality(
    task: str,
    quality: str,
    data_dir: str | Path,
    policy_dir: str | Path = DEFAULT_POLICY_DIR,
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    progress: bool = True,
    compile_mode: str = "optimized",
) -> Path:
    """Write ``<data_dir>/<task>/<quality>.h5`` and its card; returns the file."""
    from hissd.data.cards import write_card

    spec = get_map(task)
    chosen = select_checkpoints(Path(policy_dir) / task)
    path = dataset_path(data_dir, task, quality)
    if quality != "expert":
        chosen.require_medium()
    if quality in ("expert", "medium"):
        ckpt = chosen.expert if quality == "expert" else chosen.medium
        win = chosen.expert_win_rate if quality == "expert" else chosen.medium_win_rate
        search = expert_search(Path(policy_dir) / task) if quality == "expert" else None
        # distinct seeds so medium-expert never holds the same battle twice
        data = collect_episodes(ckpt, spec, episodes, seed * 2 + (quality == "medium"),
                                progress=progress, compile_mode=compile_mode,
                                search=search)  # fmt: skip
        description = f"{describe_behaviour_policy(ckpt)}, sampled actions"
        if search:
            description += (
                f", improved by rollout search ({search['candidates']} candidate joint actions "
                f"per step, each scored by a simulated rollout of up to {search['horizon']} "
                "steps; the search reads the environment state, so the data maker is "
                "centralised and privileged)"
            )
        else:
            description += f", evaluated win rate {win:.3f}"
        info = DatasetInfo(
            task=task, quality=quality,
            behaviour_policy=description,
            behaviour_checkpoint=str(ckpt.relative_to(repository_root()))
            if ckpt.is_relative_to(repository_root()) else str(ckpt),
            seed=seed, extras={"compile": compile_mode},
        )  # fmt: skip
    elif quality == "medium-expert":
        parts = []
        for part in ("expert", "medium"):
            part_path = dataset_path(data_dir, task, part)
            if not part_path.exists():
                collect_quality(task, part, data_dir, policy_dir, episodes, seed, progress,
                                compile_mode)
            parts.append(read_dataset(part_path, spec))
        data = EpisodeData.concatenate([p[0] for p in parts])
        info = DatasetInfo(
            task=task, quality=quality,
            behaviour_policy="union of the expert and medium datasets",
            behaviour_checkpoint=f"{parts[0][1].behaviour_checkpoint} + "
                                 f"{parts[1][1].behaviour_checkpoint}",
            seed=seed, extras={"parts": [str(dataset_path(data_dir, task, q))
                                         for q in ("expert", "medium")]},
        )  # fmt: skip
    elif quality == "medium-replay":
        if chosen.replay is None or not chosen.replay.exists():
            raise HissdError(f"{Path(policy_dir) / task}: no replay episodes kept for {task}")
        arrays = read_replay(chosen.replay, chosen.medium_update)
        if not arrays:
            raise HissdError(f"{chosen.replay}: no replay episodes up to update "
                             f"{chosen.medium_update}")  # fmt: skip
        rng = np.random.default_rng(seed)
        n = len(arrays["won"])
        keep = np.sort(rng.choice(n, min(n, episodes), replace=False))
        data = episodes_to_data({k: v[keep] for k, v in arrays.items() if k != "update"})
        info = DatasetInfo(
            task=task, quality=quality,
            behaviour_policy="MAPPO training episodes up to the medium checkpoint",
            behaviour_checkpoint=str(chosen.medium), seed=seed,
            extras={"kept_episodes": n, "subsampled_to": len(keep),
                    "up_to_update": chosen.medium_update},
        )  # fmt: skip
    else:
        raise HissdError(f"unknown quality {quality!r}: expected expert, medium, "
                         "medium-expert, medium-replay or all")  # fmt: skip
    info = write_dataset(path, data, info)
    write_card(data, info, path)
    return path
