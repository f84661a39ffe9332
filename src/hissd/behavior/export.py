"""Exporting a behaviour run into the committed policies: its expert and medium actors,
learning curve, expert selection and subsampled training episodes (medium-replay)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
from flax import serialization

from hissd.behavior.collect import collect_episodes
from hissd.behavior.families import (
    describe_initialisation,
    family_of,
    initialisation_of,
    is_from_scratch,
    known_history,
    run_step,
)
from hissd.behavior.policies import (
    DEFAULT_POLICY_DIR,
    MEDIUM_BAND,
    REEVALUATION_EPISODES,
    SELECTION_FILE,
    BehaviorCheckpoints,
    in_medium_band,
    read_curve,
    reevaluate_expert,
    run_checkpoint_label,
    select_checkpoints,
)
from hissd.behavior.replay import ReplayWriter, read_replay
from hissd.envs.maps import DEFAULT_EPISODE_LIMIT, get_map
from hissd.errors import HissdError
from hissd.io import atomic_write_bytes, write_json
from hissd.runs import CONFIG, SUMMARY, read_json, segments_wall


def _run_totals(run_dir: Path, curve: list[dict]) -> dict:
    """Updates, env steps and wall time of a run, finished (summary.json) or stopped, and
    the checkpoint it started from (``init_from``: ``RUN/ckpt_N.msgpack``, or None)."""
    config = read_json(run_dir / CONFIG, "behaviour run config")["config"]
    init = config.get("init_from")
    started = {"init_from": run_checkpoint_label(init) if init else None}
    summary_path = run_dir / SUMMARY
    if summary_path.exists():
        summary = read_json(summary_path, "behaviour run summary")
        return ({k: summary[k] for k in ("updates", "env_steps", "wall_s")}
                | {"finished": True} | started)  # fmt: skip
    last = curve[-1]
    return {"updates": last["update"], "env_steps": last["env_steps"],
            "wall_s": segments_wall(curve), "finished": False} | started  # fmt: skip


def _export_replay(chosen: BehaviorCheckpoints, out: Path, budget_mb: float, seed: int) -> dict:
    """The training episodes up to the medium checkpoint, subsampled to fit ``budget_mb``."""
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
    keep_medium: bool = False,
) -> Path:
    """Copy a run's expert and medium actors and its learning curve to ``out_dir``, with
    the training episodes up to the medium checkpoint (the medium-replay source),
    subsampled to about ``replay_budget_mb`` so that the files can be committed.

    ``keep_medium``: replace only the expert of an ``out_dir`` exported before, keeping
    its medium actor and medium-replay episodes (for a stronger expert from a new run,
    e.g. one fine-tuned from another map, when the medium's run is no longer at hand);
    the kept medium must still lie in the band around the new expert data's win rate.

    Each checkpoint's initialisation history is recorded (``"initialisation"``, see
    :mod:`hissd.behavior.families`); into the ``independent`` family
    (``behavior_policies/independent/MAP``) only checkpoints learnt on MAP from random
    weights are exported, anything else is a one-line error before a file is written."""
    run_dir, out_dir = Path(run_dir), Path(out_dir)
    previous = None
    if keep_medium:
        previous = _exported_medium(out_dir)
        expert_only = True
    if not (run_dir / SELECTION_FILE).exists():
        reevaluate_expert(run_dir)
    played = searched_win_rate = None
    if search:  # the expert data's win rate, which the medium is chosen against
        expert = select_checkpoints(run_dir, expert_only=True)
        played = collect_episodes(expert.expert, get_map(expert.map), REEVALUATION_EPISODES,
                                  seed=2, search=search)  # fmt: skip
        searched_win_rate = float(np.mean(played.won))
    chosen = select_checkpoints(run_dir, medium_run, expert_only, searched_win_rate)
    if previous is not None:
        reference = chosen.expert_win_rate if played is None else searched_win_rate
        _check_medium_band(previous["medium"]["sampled_win_rate"], reference, out_dir)
    initialisation = {"expert": _history(run_dir, chosen.expert, out_dir)}
    if chosen.medium is not None and previous is None:
        initialisation["medium"] = _history(Path(medium_run or run_dir), chosen.medium, out_dir)
    elif previous is not None:
        initialisation["medium"] = initialisation_of(previous, "medium")
    _check_family(out_dir, chosen.map, initialisation)
    out_dir.mkdir(parents=True, exist_ok=True)
    curve = read_curve(run_dir)
    medium_curve = read_curve(Path(medium_run)) if medium_run else curve
    meta = {"map": chosen.map, "medium": None, "family": family_of(out_dir) or None,
            "initialisation": initialisation}
    for quality, ckpt in (("expert", chosen.expert), ("medium", chosen.medium)):
        if ckpt is None:
            continue
        by_update = {e["update"]: e for e in (curve if quality == "expert" else medium_curve)}
        ckpt_meta = read_json(ckpt.with_suffix(".json"), "behaviour checkpoint record")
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
        meta["selection"] = read_json(run_dir / SELECTION_FILE, "expert selection record")
    if chosen.replay is not None and chosen.replay.exists():
        meta["replay"] = _export_replay(chosen, out_dir / "replay", replay_budget_mb, seed=0)
    config = read_json(run_dir / CONFIG, "behaviour run config")["config"]
    if "agent" in config:
        meta["learner"] = f"PPO, {config['agent'].upper()}"
    meta["run"] = _run_totals(run_dir, curve)
    meta["curve"] = curve
    if medium_run:
        meta["medium_run"] = _run_totals(Path(medium_run), medium_curve)
        meta["medium_curve"] = medium_curve
    if played is not None:
        meta["search"] = {**search, "episodes": REEVALUATION_EPISODES,
                          "win_rate": searched_win_rate,
                          "mean_return": float(np.mean(played.episode_return))}  # fmt: skip
    if previous is not None:  # the medium's files stay; its record moves across
        meta["medium"] = previous["medium"]
        meta["medium_run"] = previous.get("medium_run", previous["run"])
        meta["medium_curve"] = previous.get("medium_curve", previous["curve"])
        if "replay" in previous:
            meta["replay"] = previous["replay"]
    write_json(out_dir / "behavior.json", meta)
    return out_dir


def _history(run_dir: Path, checkpoint: Path, out_dir: Path) -> list[dict]:
    """The initialisation history of one of a run's checkpoints: the run itself, after the
    history of the committed policy's run it started from (``init_from``) where an exported
    ``behavior.json`` records it."""
    config = read_json(run_dir / CONFIG, "behaviour run config")["config"]
    ckpt = read_json(checkpoint.with_suffix(".json"), "behaviour checkpoint record")
    init = config.get("init_from")
    learner = f"PPO, {config['agent'].upper()}" if "agent" in config else "MAPPO (episode batches)"
    step = run_step(config["map"], run_dir.name, learner, ckpt["env_steps"],
                    run_checkpoint_label(init) if init else None)  # fmt: skip
    if not init:
        return [step]
    roots = [DEFAULT_POLICY_DIR, Path(out_dir).resolve().parent.parent]
    parent = Path(init).parent.name if Path(init).suffix else Path(init).name  # a run's dir
    return [*(known_history(parent, roots) or []), step]


def _check_family(out_dir: Path, map_name: str, initialisation: dict) -> None:
    if family_of(out_dir) != "independent":
        return
    for quality, history in initialisation.items():
        if not is_from_scratch(history, map_name):
            raise HissdError(
                f"{out_dir}: the independent family takes only policies learnt on {map_name} "
                f"from random weights; the {quality} checkpoint's history is "
                f"{describe_initialisation(history)}; export it with --family shared"
            )


def _exported_medium(out_dir: Path) -> dict:
    """The ``behavior.json`` of an exported map whose medium is to be kept."""
    path = out_dir / "behavior.json"
    if not path.exists():
        raise HissdError(f"{path}: no exported behaviour policy whose medium could be kept")
    meta = read_json(path, "exported behaviour record")
    if not meta.get("medium") or not (out_dir / "medium.msgpack").exists():
        raise HissdError(f"{path}: field 'medium' is empty or medium.msgpack is missing; "
                         "nothing to keep")  # fmt: skip
    return meta


def _check_medium_band(medium: float, expert: float, out_dir: Path) -> None:
    if not in_medium_band(medium, expert):
        raise HissdError(
            f"{out_dir / 'behavior.json'}: the kept medium's win rate {medium:.3f} is not "
            f"within {MEDIUM_BAND[0]}-{MEDIUM_BAND[1]} of the new expert's {expert:.3f}"
        )
