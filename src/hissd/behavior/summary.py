"""The committed behaviour policies at a glance: ``behavior_policies/README.md`` (a table
of every map's run, targets, expert and medium) and each map's ``curve.png``."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from hissd.behavior.families import FAMILIES, initialisation_of, is_from_scratch
from hissd.behavior.policies import DEFAULT_POLICY_DIR, EXPERT_TARGETS
from hissd.io import atomic_write_bytes
from hissd.runs import read_json


def _sparkline(curve: list[dict], points: int = 8) -> str:
    """Sampled win rate at ``points`` evenly spaced evaluations: ``0.12 0.35 ...``."""
    if not curve:
        return "-"
    idx = np.unique(np.linspace(0, len(curve) - 1, min(points, len(curve))).round().astype(int))
    return " ".join(f"{curve[i]['sampled_win_rate']:.2f}" for i in idx)


def plot_curve(meta: dict, path: Path) -> None:
    """``curve.png``: sampled (and greedy) win rate against environment steps."""
    # imported here: this module is on the path of every `hissd train` start (through the
    # MaMuJoCo benchmark's export), which plots nothing, and pyplot costs ~0.5 s to import
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curve = meta["curve"]
    returns = meta.get("metric") == "return"  # a MaMuJoCo run (hissd.mamujoco.export)
    metric = "return" if returns else "win_rate"
    scale, unit = (1e3, "k") if returns else (1e6, "M")
    steps = np.array([e["env_steps"] for e in curve]) / scale
    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=100)
    ax.plot(steps, [e[f"sampled_{metric}"] for e in curve], label="sampled")
    if all(f"greedy_{metric}" in e for e in curve):
        ax.plot(steps, [e[f"greedy_{metric}"] for e in curve], label="greedy", alpha=0.6)
    if returns:
        for quality, style in (("expert", "o"), ("medium", "s")):
            if meta.get(quality):
                ax.plot(meta[quality]["env_steps"] / scale, meta[quality]["reevaluated_return"],
                        style, color="black", label=f"{quality} (re-evaluated)")  # fmt: skip
    target = EXPERT_TARGETS.get(meta["map"])
    if target is not None:
        ax.axhline(target, color="grey", linestyle=":", label=f"target {target:.2f}")
    ax.set(xlabel=f"environment steps ({unit})", ylabel=metric.replace("_", " "),
           title=f"{meta['map']}: {meta.get('learner', 'MAPPO (episode batches)')}")  # fmt: skip
    if not returns:
        ax.set_ylim(0, 1.02)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())


def summarise_policies(policy_dir: str | Path = DEFAULT_POLICY_DIR, plot: bool = True) -> str:
    """A Markdown table per behaviour family of the committed SMAX behaviour policies (each
    run's initialisation, steps, wall time, win-rate curve, expert and medium checkpoints,
    against the expert targets), then the MaMuJoCo policies; ``plot``: also (re)write each
    map's ``curve.png``."""
    policy_dir = Path(policy_dir)
    lines = [
        "# Behaviour policies", "",
        "Written by `hissd behavior summary` from each map's `behavior.json`. Win rates are",
        "of the sampling (stochastic) policy, the one the datasets are collected with: on",
        "the learning curve 128 (episode-batch MAPPO learner) or 256 (PPO learner) episodes",
        "per checkpoint; the expert of a PPO run is re-evaluated on 1024 fresh episodes and",
        "chosen on that (`selection.json`), so its number is not the curve's luckiest. The",
        "curve column lists the sampled win rate at 8 evenly spaced evaluations; `curve.png`",
        "beside each map's files plots every evaluation against environment steps.",
        "Initialisation: the runs behind the expert checkpoint, oldest first (`from",
        "scratch`: random weights on that map; `A -> B`: learnt on A from scratch, then",
        "fine-tuned on B). Env steps and wall time are those of the expert's own run.",
    ]  # fmt: skip
    metas = _read(policy_dir.glob("*/behavior.json"))
    for family, what in FAMILIES.items():
        family_metas = _read((policy_dir / family).glob("*/behavior.json"))
        if not family_metas:
            continue
        missing = sorted(set(EXPERT_TARGETS) - {meta["map"] for _, meta in family_metas})
        lines += ["", f"## Family `{family}`", "", f"{what[0].upper()}{what[1:]}."
                  + (f" No policy yet for {', '.join(missing)}." if missing else ""), ""]
        lines += _win_rate_table(family_metas, plot)
    own = [(path, meta) for path, meta in metas if meta.get("metric") != "return"]
    if own:  # exported outside any family (a user's own directory)
        lines += ["", "## Outside the families", "", *_win_rate_table(own, plot)]
    mujoco = [(path, meta) for path, meta in metas if meta.get("metric") == "return"]
    if mujoco:
        lines += _returns_table(mujoco, plot)
    return "\n".join(lines) + "\n"


def _read(paths) -> list[tuple[Path, dict]]:
    return [(path, read_json(path, "exported behaviour record")) for path in sorted(paths)]


def _initialisation(meta: dict, quality: str) -> str:
    """The table's short form of a checkpoint's initialisation history."""
    history = initialisation_of(meta, quality)
    if not history:
        return "not recorded"
    if is_from_scratch(history, meta["map"]):
        return "from scratch"
    return " -> ".join(step["map"] for step in history)


def _win_rate_table(metas: list[tuple[Path, dict]], plot: bool) -> list[str]:
    """One row per SMAX map (and its ``curve.png`` written beside it)."""
    lines = [
        "| map | learner | initialisation | target | expert (update) | medium (update) "
        "| env steps | wall min | finished | curve | medium-replay episodes |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for meta_path, meta in metas:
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
            medium_text += f" from another run ({_initialisation(meta, 'medium')})"
        replay = meta.get("replay", {}).get("exported_episodes", 0)
        finished = "yes" if run["finished"] else "stopped"
        learner = meta.get("learner", "MAPPO (episode batches)")
        steps = f"{run['env_steps']:,}"
        history = initialisation_of(meta, "expert")
        if len(history) > 1:  # what the maps before this one cost too
            steps += f" ({sum(h['env_steps'] for h in history) / 1e6:.2f} M with its history)"
        reevaluated = " re-evaluated" if "selection" in meta else ""
        if search:
            reevaluated = (f" with search {search['candidates']},{search['horizon']} (policy "
                           f"alone {meta['selection']['chosen']['reevaluated_win_rate']:.3f})")
        lines.append(
            f"| {name} | {learner} | {_initialisation(meta, 'expert')} "
            f"| {'-' if target is None else f'{target:.2f}'}{reached} "
            f"| {expert_rate:.3f}{reevaluated} ({expert['update']}) | {medium_text} "
            f"| {steps} | {run['wall_s'] / 60:.0f} | {finished} "
            f"| {_sparkline(meta['curve'])} | {replay or '-'} |"
        )
        if plot:
            plot_curve(meta, meta_path.parent / "curve.png")
    return lines


def _returns_table(metas: list[tuple[Path, dict]], plot: bool) -> list[str]:
    """The MaMuJoCo runs (returns, not win rates; :mod:`hissd.mamujoco.export`)."""
    lines = [
        "", "## MaMuJoCo (returns)", "",
        "Returns of the sampling policy (the one the datasets are collected with): 10",
        "episodes per checkpoint on the curve; expert and medium re-evaluated on 32 fresh",
        "episodes and chosen on that (`selection.json` of the run, `behavior.json` here).",
        "The expert target is the paper's HalfCheetah data (returns 2,000-3,050), not a",
        "converged SAC.", "",
        "| task | learner | expert return (k steps) | medium return (k steps) | env steps "
        "| wall min | finished | curve |",
        "|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for meta_path, meta in metas:
        expert, medium, run = meta["expert"], meta["medium"], meta["run"]
        points = np.unique(np.linspace(0, len(meta["curve"]) - 1, min(8, len(meta["curve"])))
                           .round().astype(int))  # fmt: skip
        curve = " ".join(f"{meta['curve'][i]['sampled_return']:,.0f}" for i in points)
        second = " from a second run" if meta.get("medium_run") else ""
        lines.append(
            f"| {meta['map']} | {meta['learner']} | {expert['reevaluated_return']:,.0f} "
            f"({expert['env_steps'] / 1e3:.0f}) | {medium['reevaluated_return']:,.0f} "
            f"({medium['env_steps'] / 1e3:.0f}){second} | {run['env_steps']:,} "
            f"| {run['wall_s'] / 60:.0f} | {'yes' if run['finished'] else 'stopped'} | {curve} |"
        )
        if plot:
            plot_curve(meta, meta_path.parent / "curve.png")
    return lines
