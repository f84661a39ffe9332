"""Exporting a SAC behaviour run (:mod:`hissd.mamujoco.sac`) of a MaMuJoCo task into the
committed policies, ``behavior_policies/<task>/``: the expert and medium actors, their
records, ``behavior.json`` (curve, choices, run totals) and ``curve.png``.

Selection, on fresh episodes rather than the learning curve's (so that neither choice
is the luckiest evaluation of many):

- expert: the :data:`TOP` best checkpoints of the curve (sampled return) re-evaluated on
  :data:`REEVALUATION_EPISODES` fresh sampled episodes; the best of them. With a
  ``max_return`` (default :data:`PAPER_EXPERT_RETURNS`' top: the paper's HalfCheetah
  experts are early-stopped, not converged), the candidates are the best checkpoints of
  the curve up to 10 % above it, and the choice the best re-evaluated at or below it
  (the lowest if none is);
- medium: the :data:`MEDIUM_CANDIDATES` checkpoints whose curve return is nearest
  ``MEDIUM_FRACTION`` of the expert's re-evaluated return, re-evaluated the same way; the
  nearest, which must lie in :data:`~hissd.behavior.policies.MEDIUM_BAND` of the expert
  (OMIGA's HalfCheetah data, which the paper follows: expert 2,785, medium 1,426). From
  the expert's run (earlier checkpoints) or from a ``medium_run`` of the same task.

The expert of a run that stopped at its target return is the paper's kind of expert
(its HalfCheetah data average 2,000-3,050), not a converged SAC (7,000 and more).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from flax import serialization

from hissd.behavior.policies import DEFAULT_POLICY_DIR, MEDIUM_BAND
from hissd.behavior.summary import plot_curve
from hissd.errors import HissdError
from hissd.io import atomic_write_bytes, write_json
from hissd.mamujoco.env import get_mujoco_task
from hissd.mamujoco.evaluation import run_episodes
from hissd.mamujoco.sac_checkpoints import load_policy
from hissd.mamujoco.sac_config import config_from_record
from hissd.runs import CONFIG, EVALUATIONS, SUMMARY, read_json, read_jsonl

TOP = 3
MEDIUM_CANDIDATES = 5  # more: the return is steep there, so the curve's order is noisy
REEVALUATION_EPISODES = 32  # the paper's evaluation protocol: 32 episodes per task
REEVALUATION_SEED = 7  # not a seed of the learning curve's evaluations
MEDIUM_FRACTION = 0.5
PAPER_EXPERT_RETURNS = (2000.0, 3050.0)  # the paper's MAMuJoCo data: average returns
SELECTION_FILE = "selection.json"
# the learner column of behavior.json / the summary table, by the run's actor
LEARNERS = {"centralised": "SAC, centralised joint action",
            "decentralised": "SAC, decentralised actor, centralised critic"}  # fmt: skip


def _checkpoint(run_dir: Path, env_steps: int) -> Path:
    return run_dir / f"ckpt_{env_steps:08d}.msgpack"


def reevaluate(checkpoint: Path, episodes: int = REEVALUATION_EPISODES) -> dict:
    """Mean and std of the sampled policy's return on ``episodes`` fresh episodes."""
    policy, actor = load_policy(checkpoint, stochastic=True)
    config = read_json(checkpoint.with_suffix(".json"), "SAC checkpoint record")["config"]
    spec = get_mujoco_task(config["task"]).with_episode_limit(config["episode_limit"])
    returns = run_episodes(policy, actor, spec, episodes, seed=REEVALUATION_SEED)["returns"]
    return {"episodes": episodes, "return": float(np.mean(returns)),
            "return_std": float(np.std(returns))}  # fmt: skip


def _curve(run_dir: Path) -> list[dict]:
    curve = read_jsonl(run_dir / EVALUATIONS)
    if not curve:
        raise HissdError(f"{run_dir / EVALUATIONS}: no evaluations (has the run started?)")
    return curve


def select_sac_checkpoints(
    run_dir: str | Path, medium_run: str | Path | None = None,
    max_return: float | None = PAPER_EXPERT_RETURNS[1],
    episodes: int = REEVALUATION_EPISODES,
) -> dict:  # fmt: skip
    """Choose the expert and medium checkpoints of a run (module docstring), the medium from
    ``medium_run`` if given (a run of the same task evaluated more often: HalfCheetah's
    return can climb from 0 to 2,000 between two evaluations of the expert run). The
    choice and every re-evaluation are written to ``<run_dir>/selection.json``."""
    run_dir = Path(run_dir)
    medium_dir = Path(medium_run) if medium_run else run_dir
    curve, medium_curve = _curve(run_dir), _curve(medium_dir)

    def scored(directory: Path, entries: list[dict]) -> list[dict]:
        return [{"run": str(directory), "env_steps": e["env_steps"],
                 "curve_return": e["sampled_return"],
                 **reevaluate(_checkpoint(directory, e["env_steps"]), episodes)}
                for e in entries]  # fmt: skip

    allowed = [e for e in curve if max_return is None or e["sampled_return"] <= 1.1 * max_return]
    best = sorted(allowed or curve, key=lambda e: -e["sampled_return"])[:TOP]
    experts = scored(run_dir, best)
    capped = [e for e in experts if max_return is None or e["return"] <= max_return]
    expert = (max(capped, key=lambda e: e["return"]) if capped
              else min(experts, key=lambda e: e["return"]))  # fmt: skip
    target = MEDIUM_FRACTION * expert["return"]
    earlier = [e for e in medium_curve
               if medium_run or e["env_steps"] < expert["env_steps"]]  # fmt: skip
    near = sorted(earlier, key=lambda e: abs(e["sampled_return"] - target))[:MEDIUM_CANDIDATES]
    mediums = scored(medium_dir, near)
    medium = min(mediums, key=lambda e: abs(e["return"] - target)) if mediums else None
    low, high = (f * expert["return"] for f in MEDIUM_BAND)
    if medium is not None and not low <= medium["return"] <= high:
        medium = None  # reported below, with the candidates
    selection = {"expert": expert, "medium": medium, "expert_candidates": experts,
                 "medium_candidates": mediums, "medium_band": [low, high],
                 "max_return": max_return}  # fmt: skip
    write_json(run_dir / SELECTION_FILE, selection)
    return selection


def _run_totals(run_dir: Path, curve: list[dict]) -> dict:
    if (run_dir / SUMMARY).exists():
        summary = read_json(run_dir / SUMMARY, "behaviour run summary")
        return {k: summary[k] for k in ("updates", "env_steps", "wall_s")} | {"finished": True}
    last = curve[-1]
    return {"updates": last["updates"], "env_steps": last["env_steps"],
            "wall_s": last["wall_s"], "finished": False}  # fmt: skip


def export_sac_run(
    run_dir: str | Path, out_dir: str | Path | None = None,
    medium_run: str | Path | None = None,
    max_return: float | None = PAPER_EXPERT_RETURNS[1],
) -> Path:  # fmt: skip
    """Copy a SAC run's expert and medium actors (without critics: the collector needs the
    actor only) and its curve into ``out_dir`` (default ``behavior_policies/<task>``).

    Raises:
        HissdError: the run has no medium checkpoint in the band (the message gives the
            candidates' returns and the band).
    """
    run_dir = Path(run_dir)
    config = config_from_record(read_json(run_dir / CONFIG, "behaviour run config")["config"])
    task = config.task
    out_dir = Path(out_dir) if out_dir else DEFAULT_POLICY_DIR / task
    selection = select_sac_checkpoints(run_dir, medium_run, max_return)
    if selection["medium"] is None:
        low, high = selection["medium_band"]
        found = ", ".join(f"{m['return']:,.0f} at {m['env_steps']:,}"
                          for m in selection["medium_candidates"]) or "none"  # fmt: skip
        raise HissdError(f"{medium_run or run_dir}: no medium checkpoint with a return in "
                         f"[{low:,.0f}, {high:,.0f}] (about half the expert's); candidates: "
                         f"{found}. Give a run evaluated more often: --medium-run")  # fmt: skip
    out_dir.mkdir(parents=True, exist_ok=True)
    curves = {str(run_dir): _curve(run_dir)}
    if medium_run:
        curves[str(Path(medium_run))] = _curve(Path(medium_run))
    meta: dict = {"map": task, "metric": "return", "learner": LEARNERS[config.actor],
                  "actor": config.actor, "selection": selection}  # fmt: skip
    for quality in ("expert", "medium"):
        chosen = selection[quality]
        ckpt = _checkpoint(Path(chosen["run"]), chosen["env_steps"])
        raw = serialization.msgpack_restore(ckpt.read_bytes())
        atomic_write_bytes(out_dir / f"{quality}.msgpack",
                           serialization.msgpack_serialize({"actor": raw["actor"]}))
        record = read_json(ckpt.with_suffix(".json"), "SAC checkpoint record")
        write_json(out_dir / f"{quality}.json", {**record, "source": ckpt.name,
                                                 "reevaluation": chosen})
        point = next(e for e in curves[chosen["run"]] if e["env_steps"] == chosen["env_steps"])
        meta[quality] = {**point, "reevaluated_return": chosen["return"]}
    meta["run"] = _run_totals(run_dir, curves[str(run_dir)])
    meta["curve"] = curves[str(run_dir)]
    if medium_run:
        meta["medium_run"] = _run_totals(Path(medium_run), curves[str(Path(medium_run))])
        meta["medium_curve"] = curves[str(Path(medium_run))]
    write_json(out_dir / "behavior.json", meta)
    plot_curve(meta, out_dir / "curve.png")
    return out_dir
