"""Where the behaviour policies live and which of a run's checkpoints make the data.

The committed policies ship inside the package (SMAX maps in
``hissd/behavior_policies/<family>/<map>/``, see :mod:`hissd.behavior.families`; MaMuJoCo
tasks in ``hissd/behavior_policies/<task>/``: ``expert.msgpack``, ``medium.msgpack``,
their JSON records, ``behavior.json`` with the learning curve and the choices,
``replay/`` chunks for medium-replay), so an installed ``hissd`` finds them as well as a
clone. Selection rules:

- expert: the best of the learning curve, or, once :func:`reevaluate_expert` has run,
  the best of the curve's few best checkpoints re-evaluated on 1024 fresh episodes
  (``selection.json``), which avoids choosing the luckiest evaluation;
- medium: the checkpoint whose win rate is closest to half the expert's, within
  :data:`MEDIUM_BAND` of it (from the same run, or from a from-scratch ``medium_run``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import numpy as np

from hissd.behavior import mappo, ppo
from hissd.behavior.families import DEFAULT_POLICY_DIR
from hissd.envs.maps import get_map
from hissd.envs.smax import SmaxTask
from hissd.errors import HissdError
from hissd.evaluation import make_evaluator, task_key
from hissd.io import write_json
from hissd.progress import progress_bar
from hissd.runs import CONFIG, EVALUATIONS, read_json, read_jsonl

MEDIUM_BAND = (0.4, 0.6)  # medium win rate as a fraction of the expert's
SELECTION_FILE = "selection.json"
REEVALUATION_EPISODES = 1024

def checkpoint_name(checkpoint: Path) -> str:
    """``behavior_policies/<family>/<map>/<quality>.msgpack`` for a committed policy (the same on
    every machine and install), else the path: what a dataset card names."""
    root = DEFAULT_POLICY_DIR.parent
    resolved = Path(checkpoint).resolve()
    return str(resolved.relative_to(root)) if resolved.is_relative_to(root) else str(checkpoint)


def run_checkpoint_label(path: str | Path) -> str:
    """``RUN/ckpt_N.msgpack``: how cards and summaries name the checkpoint a run started
    from (``init_from``), without the machine's own directories."""
    path = Path(path)
    if not path.suffix:  # the episode-batch learner starts from a run directory's last one
        return f"{path.name} (its last checkpoint)"
    return f"{path.parent.name}/{path.name}"


def in_medium_band(medium: float, expert: float) -> bool:
    """Whether a medium win rate is within :data:`MEDIUM_BAND` of the expert's."""
    low, high = (f * expert for f in MEDIUM_BAND)
    return low <= medium <= high


def load_actor(path: str | Path) -> tuple[Any, Any]:
    """The policy and its parameters of a behaviour checkpoint of either learner (the PPO
    learner's ``hissd-ppo-v2`` or the episode-batch learner's ``hissd-mappo-v1``), ready
    for the evaluator and the collector."""
    path = Path(path)
    meta = read_json(path.with_suffix(".json"), "behaviour checkpoint record")
    if meta.get("format") == ppo.CHECKPOINT_FORMAT:
        return ppo.load_policy(path)
    if meta.get("format") == mappo.CHECKPOINT_FORMAT:
        return mappo.load_mappo_actor(path, meta)
    raise HissdError(
        f"{path.with_suffix('.json')}: field 'format' is {meta.get('format')!r}, expected "
        f"{ppo.CHECKPOINT_FORMAT!r} or {mappo.CHECKPOINT_FORMAT!r}"
    )


# Expert win-rate targets (docs/design.md section 3, from the paper's expert data).
EXPERT_TARGETS = {"3m": 0.95, "5m": 0.95, "10m": 0.95, "2s3z": 0.95, "2s4z": 0.95,
                  "3s5z": 0.95, "9m_vs_10m": 0.90, "5m_vs_6m": 0.70}  # fmt: skip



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


def read_curve(run_dir: Path) -> list[dict]:
    """A behaviour run's evaluations (its learning curve), oldest first."""
    path = Path(run_dir) / EVALUATIONS
    curve = read_jsonl(path)
    if not curve:
        raise HissdError(f"{path}: no behaviour evaluations (train with `hissd behavior train`)")
    return curve



def select_checkpoints(
    run_dir: str | Path,
    medium_run: str | Path | None = None,
    expert_only: bool = False,
    data_win_rate: float | None = None,
) -> BehaviorCheckpoints:
    """Expert = highest sampled win rate; medium = closest to half of it (within the band).

    ``medium_run`` is a second run on the same map trained from scratch, for experts
    trained from a neighbour's policy whose own curve starts above medium level; the
    medium checkpoint and the replay episodes then come from it. ``data_win_rate`` is the
    expert *data's* win rate where it is not the policy's own (the expert collected with
    rollout search): the medium is then chosen at half of the data's, since the datasets,
    not the policies, are what the medium is defined against. Works on a training run
    directory and on an exported ``behavior_policies/<family>/<map>``.
    """
    run_dir = Path(run_dir)
    exported = run_dir / "behavior.json"
    if exported.exists():
        meta = read_json(exported, "exported behaviour record")
        medium = meta.get("medium")
        # the re-evaluated win rate (1024 fresh episodes) where the export chose on it: the
        # curve's number of the chosen checkpoint is biased upwards (the winner's curse)
        chosen = meta.get("selection", {}).get("chosen", {})
        return BehaviorCheckpoints(
            map=meta["map"], expert=run_dir / "expert.msgpack",
            expert_win_rate=chosen.get("reevaluated_win_rate",
                                       meta["expert"]["sampled_win_rate"]),
            medium=run_dir / "medium.msgpack" if medium else None,
            medium_win_rate=medium["sampled_win_rate"] if medium else None,
            medium_update=medium["update"] if medium else None,
            replay=(run_dir / "replay") if (run_dir / "replay").exists() else None,
        )  # fmt: skip
    curve = read_curve(run_dir)
    expert = max(curve, key=lambda e: e["sampled_win_rate"])
    selection = run_dir / SELECTION_FILE
    if selection.exists():  # the re-evaluated choice (reevaluate_expert) overrides the curve
        chosen_update = read_json(selection, "expert selection record")["chosen"]
        expert = {"update": chosen_update["update"],
                  "sampled_win_rate": chosen_update["reevaluated_win_rate"]}  # fmt: skip
    config = read_json(run_dir / CONFIG, "behaviour run config")["config"]
    if expert_only:
        return BehaviorCheckpoints(
            map=config["map"], expert=run_dir / f"ckpt_{expert['update']:05d}.msgpack",
            expert_win_rate=expert["sampled_win_rate"], medium=None, medium_win_rate=None,
            medium_update=None, replay=None,
        )  # fmt: skip
    medium_dir = Path(medium_run) if medium_run else run_dir
    candidates = read_curve(medium_dir) if medium_run else [
        e for e in curve if e["update"] <= expert["update"]
    ]
    # a long run keeps only some checkpoints (the best, the latest, medium candidates)
    candidates = [e for e in candidates
                  if (medium_dir / f"ckpt_{e['update']:05d}.msgpack").exists()]  # fmt: skip
    if not candidates:
        raise HissdError(f"{medium_dir}: no checkpoint file (ckpt_*.msgpack) of any "
                         f"evaluation in {EVALUATIONS}")  # fmt: skip
    reference = expert["sampled_win_rate"] if data_win_rate is None else data_win_rate
    medium = min(candidates, key=lambda e: abs(e["sampled_win_rate"] - reference / 2))
    if not in_medium_band(medium["sampled_win_rate"], reference):
        raise HissdError(
            f"{medium_dir / EVALUATIONS}: no checkpoint has a win rate within "
            f"{MEDIUM_BAND[0]}-{MEDIUM_BAND[1]} of the expert's {reference:.3f}"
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
    run_dir = Path(run_dir)
    curve = read_curve(run_dir)
    config = read_json(run_dir / CONFIG, "behaviour run config")["config"]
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


def expert_search(policy_dir: Path) -> dict | None:
    """The rollout-search settings of a map's expert (``"search"`` in ``behavior.json``,
    set by ``hissd behavior export --search C,H``), or None."""
    meta_path = Path(policy_dir) / "behavior.json"
    if not meta_path.exists():
        return None
    search = read_json(meta_path, "exported behaviour record").get("search")
    return None if not search else {"candidates": int(search["candidates"]),
                                    "horizon": int(search["horizon"])}  # fmt: skip


def describe_behaviour_policy(checkpoint: Path) -> str:
    """What made the data, for the card; says when the policy is centralised."""
    meta = read_json(checkpoint.with_suffix(".json"), "behaviour checkpoint record")
    init = meta.get("config", {}).get("init_from")
    # a policy started from another map's is not a from-scratch learner of this one
    start = f", fine-tuned from {run_checkpoint_label(init)}" if init else ""
    if meta.get("format") == "hissd-mappo-v1":
        return f"MAPPO (hissd.behavior.mappo{start}, decentralised actor)"
    if meta.get("centralised"):
        return (f"{meta['agent'].upper()} (hissd.behavior.ppo{start}), centralised: each "
                "agent's action depends on every agent's observation and on the earlier "
                "agents' actions")  # fmt: skip
    return f"{meta['agent'].upper()} (hissd.behavior.ppo{start}, decentralised actor)"
