"""A run directory's files: the one module that knows their names and how they are read
and written, for offline training runs and behaviour-policy runs alike.

Every run directory holds:

- ``config.json``: the full config, the sha256 of each task's training data (offline
  runs: ``datasets``, the checksum the file and its card give) and its provenance
  (package versions, git revision);
- ``metrics.jsonl`` and ``evaluations.jsonl``: one JSON object per line, appended as the
  run goes (see :mod:`hissd.io`: an interruption can cut only the last line, which
  :func:`read_jsonl` skips; a resumed run first rewrites them up to its checkpoint);
- a checkpoint: ``checkpoint.msgpack`` (offline trainer: a flax msgpack tree plus a JSON
  record of the configs it belongs to), or the behaviour learner's ``ckpt_*`` files;
- ``summary.json`` once the run has finished.

Loading never runs code: JSON and msgpack only. Importing this module does not import
JAX (a sweep's workers read run directories without it). :class:`RunResult` is what the reports,
statistics, plots and marl-eval export read from a finished offline run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import numpy as np
from flax import serialization

from hissd.errors import HissdError
from hissd.io import (
    atomic_write_files,
    atomic_write_text,
    to_json,
    writing,
)

CONFIG = "config.json"
SUMMARY = "summary.json"
CHECKPOINT = "checkpoint.msgpack"
# The layout of a method's training state in its checkpoint. 2: optimiser moments as one
# flat vector per optimiser (hissd.methods.common.flat); a record without the field was
# written with per-array moments (1) and cannot be restored into today's state.
STATE_FORMAT = 2
# written instead of a summary when a run stops at a non-finite value (the reason, the
# update, the term, the last finite checkpoint): the sweep and the report list it, and
# --resume refuses it
STOPPED = "stopped.json"
METRICS = "metrics.jsonl"
EVALUATIONS = "evaluations.jsonl"
LOGS = (METRICS, EVALUATIONS)


class CheckpointMismatchError(HissdError):
    """A checkpoint written by a run with another config."""


# ------------------------------------------------------------------------------ JSON files
def read_json(path: Path, what: str = "JSON file") -> dict:
    """A JSON object, or a one-line error naming the file and what it should have been."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise HissdError(f"{path}: cannot read the {what} ({e})") from None


def read_jsonl(path: Path) -> list[dict]:
    """Every complete line of a JSON-lines log ([] when there is none). A last line that
    does not parse was cut by an interruption and is skipped; a bad line before it is an
    error."""
    path = Path(path)
    if not path.exists():
        return []
    lines = [line for line in path.read_text().splitlines() if line.strip()]
    records = []
    for i, line in enumerate(lines):
        try:
            records.append(json.loads(line))
        except ValueError as e:
            if i == len(lines) - 1:
                break
            raise HissdError(f"{path}: line {i + 1} is not JSON ({e})") from None
    return records


def append_jsonl(path: Path, record: dict) -> None:
    """Append one record as one line of strict JSON (the only write that is not atomic,
    see above; a failed write is a :class:`~hissd.errors.WriteError`)."""
    line = to_json(record) + "\n"
    with writing(path), open(path, "a") as f:
        f.write(line)


def truncate_logs(run_dir: Path, last: int, key: str = "step") -> None:
    """Keep only the log lines with ``record[key] <= last`` (a resumed run's checkpoint),
    rewritten atomically, so the resumed run's lines follow without a gap or a repeat."""
    for name in LOGS:
        path = Path(run_dir) / name
        if path.exists():
            kept = [to_json(r) for r in read_jsonl(path) if r[key] <= last]
            atomic_write_text(path, "".join(line + "\n" for line in kept))


def remove_logs(run_dir: Path, *also: str) -> None:
    """Forget the logs (and ``also``) of a run that starts afresh in this directory."""
    for name in (*LOGS, *also):
        (Path(run_dir) / name).unlink(missing_ok=True)


# ------------------------------------------------------------------------- configs, state
def jsonable_config(config: Any) -> dict:
    """A config dataclass as the JSON that run records store."""
    return json.loads(json.dumps(dataclasses.asdict(config), default=str))


def config_differences(
    got: dict, want: dict, defaults: dict | None = None, ignore: tuple[str, ...] = ()
) -> list[str]:
    """The fields where two JSON configs differ. A field missing from ``got`` (written
    before the field existed) counts as its default, so adding a config field with a
    default does not orphan older checkpoints."""
    defaults = defaults or {}
    missing = object()
    fields = []
    for k in sorted(got.keys() | want.keys()):
        if k in ignore:
            continue
        if got.get(k, defaults.get(k, missing)) != want.get(k, defaults.get(k, missing)):
            fields.append(k)
    return fields


def save_checkpoint(
    run_dir: Path, state: Any, step: int, record: dict, wall_s: float | None = None
) -> None:
    """The training state as a msgpack tree and its JSON record (configs + step, and the
    training time of the ``step`` updates so far: a resumed run's time goes on from it).
    Both are written in full before either replaces the previous checkpoint's (a full
    disk leaves that one whole), the state first; the record holds the state's sha256, so
    a kill between the two renames is found on loading, not resumed from the wrong step."""
    path = Path(run_dir) / CHECKPOINT
    data = serialization.to_bytes(jax.device_get(state))
    timing = {} if wall_s is None else {"wall_s": wall_s}
    meta = {**record, "step": step, "state_format": STATE_FORMAT,
            "state_sha256": hashlib.sha256(data).hexdigest(), **timing}  # fmt: skip
    atomic_write_files({path: data, checkpoint_record_path(run_dir): (to_json(meta, indent=2)
                                                                      + "\n").encode()})


def checkpoint_record_path(run_dir: Path) -> Path:
    """``checkpoint.json``: the record beside a run's checkpoint state."""
    return (Path(run_dir) / CHECKPOINT).with_suffix(".json")


def read_checkpoint_record(run_dir: Path) -> dict:
    """The JSON record beside a run's checkpoint (configs, step, training time, datasets);
    an unreadable one raises :class:`HissdError` naming the file."""
    return read_json(checkpoint_record_path(run_dir), "checkpoint record")


def checkpoint_wall(run_dir: Path) -> float:
    """Training seconds spent on a checkpoint's updates (its record's ``wall_s``; a record
    written before the field existed: the last kept metrics line's, else 0)."""
    run_dir = Path(run_dir)
    meta = read_checkpoint_record(run_dir)
    if "wall_s" in meta:
        return float(meta["wall_s"])
    metrics = run_dir / METRICS
    kept = [r for r in read_jsonl(metrics) if r["step"] <= meta["step"]] if metrics.exists() else []
    return float(kept[-1].get("wall_s", 0.0)) if kept else 0.0


# record fields added after checkpoints were first written (``datasets``: the sha256 of each
# task's data); a checkpoint without one resumes, one with it must match
LATER_RECORD_FIELDS = ("datasets",)


def load_checkpoint(
    run_dir: Path, template: Any, expected: dict, defaults: dict | None = None,
    ignore: dict[str, tuple[str, ...]] | None = None,
) -> tuple[Any, int]:  # fmt: skip
    """``(state, step)`` of a run's checkpoint, after checking that its record matches
    ``expected`` (``method``, ``method_config``, ``train_config``; a field in
    ``ignore[key]`` may differ). ``template`` gives the state's structure (shapes only
    suffice: nothing is compiled before a mismatch is refused).

    Raises:
        CheckpointMismatchError: naming the record file, the key and the fields.
        HissdError: an unreadable record or state.
    """
    run_dir = Path(run_dir)
    meta_path = checkpoint_record_path(run_dir)
    meta = read_checkpoint_record(run_dir)
    if meta.get("state_format", 1) != STATE_FORMAT:
        raise CheckpointMismatchError(
            f"{meta_path}: field 'state_format' is {meta.get('state_format', 1)}, expected "
            f"{STATE_FORMAT} (written by an earlier hissd whose optimiser state is laid out "
            "otherwise); retrain into another run directory"
        )
    for key, want in expected.items():
        if key in LATER_RECORD_FIELDS and key not in meta:
            continue  # written before runs recorded it: nothing to compare against
        got = meta.get(key)
        if isinstance(got, dict) and isinstance(want, dict):
            fields = config_differences(got, want, (defaults or {}).get(key),
                                        (ignore or {}).get(key, ()))  # fmt: skip
        else:
            fields = [] if got == want else [f"{got!r} != {want!r}"]
        if fields and key == "datasets":
            raise CheckpointMismatchError(
                f"{meta_path}: field 'datasets' differs from the data this run reads "
                f"(the sha256 of {', '.join(fields)}: the files were recollected or "
                "replaced since the checkpoint); use another run directory"
            )
        if fields:
            raise CheckpointMismatchError(
                f"{meta_path}: field {key!r} differs from this run's config "
                f"({', '.join(fields)}); use another run directory"
            )
    path = run_dir / CHECKPOINT
    try:
        data = path.read_bytes()
        state = serialization.from_bytes(template, data)
    except (OSError, ValueError, KeyError) as e:
        raise HissdError(f"{path}: cannot restore the training state ({e})") from None
    recorded = meta.get("state_sha256")  # records before the field: not checked
    if recorded and hashlib.sha256(data).hexdigest() != recorded:
        raise HissdError(f"{meta_path}: field 'state_sha256' does not match {path} (the run was "
                         "killed between writing the two; its last update is lost): start the "
                         "run over")  # fmt: skip
    return state, int(meta["step"])


# ------------------------------------------------------------------------- run progress
def run_status(run_dir: Path) -> str:
    """``finished`` (a summary), ``stopped`` (at a non-finite value, :data:`STOPPED`),
    ``partial`` (a checkpoint to resume) or ``pending``."""
    if (run_dir / SUMMARY).exists():
        return "finished"
    if (run_dir / STOPPED).exists():
        return "stopped"
    if (run_dir / CHECKPOINT).exists():
        return "partial"
    return "pending"


def resume_step(run_dir: Path) -> int:
    """The update a run goes on from: its checkpoint's step (0 without a checkpoint, or
    with an unreadable record). Its logs may run past it (the updates a killed run made
    after its last checkpoint), and are cut back to it when it resumes."""
    run_dir = Path(run_dir)
    if not (run_dir / CHECKPOINT).exists():
        return 0
    try:
        return int(read_checkpoint_record(run_dir)["step"])
    except (HissdError, KeyError, TypeError, ValueError):
        return 0


def last_step(run_dir: Path) -> int:
    """The last logged update of a run (0 before its first log line)."""
    try:
        records = read_jsonl(Path(run_dir) / METRICS)
        return int(records[-1]["step"]) if records else 0
    except (HissdError, KeyError, TypeError, ValueError):
        return 0


# ------------------------------------------------------------------------ finished runs
@dataclass(frozen=True)
class RunResult:
    """One finished run: final and best-during-training score per task (the win rate; the
    mean return on MaMuJoCo task sets, :func:`score`)."""

    path: str
    method: str
    task_set: str
    quality: str
    seed: int
    final: dict[str, float]
    best: dict[str, float]  # the evaluation with the highest mean win rate, if any
    best_step: int | None
    updates: int
    # every evaluation during training, ``(step, {task: win rate})``, the final one last
    curve: tuple[tuple[int, dict[str, float]], ...] = ()
    # per-episode outcomes of every evaluation where the run recorded them:
    # ``{step: {task: {"won": [...], "return": [...]}}}`` (the marl-eval export uses them)
    episodes: dict[int, dict[str, dict[str, list[float]]]] | None = None
    # the run's recorded ``{"method_config": ..., "train_config": ...}``
    # (:func:`distinguish_settings` tells runs of one method at other settings apart)
    settings: dict | None = None
    # the sha256 of each task's training data (``{task: sha256}``; None for runs recorded
    # before runs named their data): runs compared in one table should share them
    datasets: dict[str, str] | None = None
    # the run's training time in seconds (updates and evaluations, over every resumed
    # segment; None where the summary lacks it): what a cell of a grid cost
    wall_s: float | None = None
    # set by :func:`distinguish_settings` where ``method`` is a setting's label: the
    # registered method it is a setting of, and whether that setting is the method's
    # defaults in every field its runs differ by (the row the others are compared with)
    variant_of: str | None = None
    at_defaults: bool = False


def score(record: dict) -> float:
    """An evaluation record's headline metric (:attr:`hissd.evaluation.EvalResult.metric`):
    the win rate, or the mean return where the record says ``"metric": "return"``
    (MaMuJoCo). Records written before the field existed are win rates."""
    return float(record["mean_return"] if record.get("metric") == "return"
                 else record["win_rate"])  # fmt: skip


def load_run(run_dir: str | Path) -> RunResult:
    """The :class:`RunResult` of a finished offline training run."""
    run_dir = Path(run_dir)
    path = run_dir / SUMMARY
    try:
        summary = json.loads(path.read_text())
        final = {task: score(r) for task, r in summary["final"].items()}
        train = summary["train_config"]
        method, task_set, quality, seed = (summary["method"], train["task_set"],
                                           train["quality"], int(train["seed"]))  # fmt: skip
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise HissdError(f"{path}: not a finished training run ({e})") from None
    updates = int(summary.get("updates", 0))
    best, best_step = final, None
    entries = read_jsonl(run_dir / EVALUATIONS)
    if entries:
        top = max(entries, key=lambda e: np.mean([score(t) for t in e["tasks"].values()]))
        best = {task: score(r) for task, r in top["tasks"].items()}
        best_step = int(top["step"])
    if not entries or int(entries[-1]["step"]) != updates:  # runs that evaluated only at the end
        entries.append({"step": updates, "tasks": summary["final"]})
    curve = tuple((int(e["step"]), {task: score(r) for task, r in e["tasks"].items()})
                  for e in entries)  # fmt: skip
    episodes = {int(e["step"]): {task: {"won": [float(w) for w in r["episode_won"]],
                                        "return": [float(x) for x in r["episode_return"]]}
                                 for task, r in e["tasks"].items() if "episode_won" in r}
                for e in entries}  # fmt: skip
    episodes = {step: tasks for step, tasks in episodes.items() if tasks} or None
    settings = {key: summary.get(key) or {} for key in ("method_config", "train_config")}
    return RunResult(str(run_dir), method, task_set, quality, seed, final, best, best_step,
                     updates, curve, episodes, settings, summary.get("datasets"),
                     summary.get("wall_s"))  # fmt: skip


def load_runs(root: str | Path) -> list[RunResult]:
    """Every finished run under ``root`` (directories holding a ``summary.json``)."""
    root = Path(root)
    if not root.is_dir():
        raise HissdError(f"{root}: no such results directory")
    return [load_run(p.parent) for p in sorted(root.rglob(SUMMARY))]


# trainer fields that say which runs or files a run is, or how often it logs, not what it
# learns: runs differing only in these are one setting
NOT_SETTINGS = ("seed", "task_set", "quality", "data_dir", "checkpoint_every", "log_every",
                "eval_every", "compile")  # fmt: skip
# method fields that say how an update is computed, not what it computes: HiSSD's gradient
# accumulated over micro-batches equals the whole batch's, a rematerialised scan's its
# stored one (to float precision, tests/methods/test_hissd_padding.py), as with `compile`
COMPUTE_ONLY = ("microbatches", "remat")


def stopped_runs(root: str | Path) -> list[dict]:
    """The runs under ``root`` that stopped at a non-finite value: each one's
    :data:`STOPPED` record with its ``path``, for a report to list beside (never inside)
    its averages."""
    root = Path(root)
    records = []
    for path in sorted(root.rglob(STOPPED)):
        if not (path.parent / SUMMARY).exists():
            records.append({**read_json(path, "record of a stopped run"),
                            "path": str(path.parent)})  # fmt: skip
    return records


def distinguish_settings(
    runs: Sequence[RunResult], defaults: Callable[[str], dict] | None = None
) -> list[RunResult]:
    """``runs`` with the runs of one method, task set and quality at different settings
    told apart: each such run's ``method`` becomes ``"name (field=value, ...)"`` with the
    fields where that method's runs differ, so that tables, statistics and curves give
    every setting its own row instead of pooling them as seeds of one (e.g. ODIS at its
    authors' and at earlier settings in one results directory). Runs at one setting keep
    their name. Each relabelled run names its method (``variant_of``) and whether its
    setting is the method's defaults in every field told apart (``at_defaults``).

    ``defaults(method)`` gives the method's default ``{"method_config": ...,
    "train_config": ...}``: a field a run's record lacks (written before the field
    existed) counts as its default, as when a checkpoint is resumed.
    """
    groups: dict[tuple[str, str, str], list[RunResult]] = {}
    for run in runs:
        groups.setdefault((run.method, run.task_set, run.quality), []).append(run)
    labels: dict[str, tuple[str, str, bool]] = {}
    for (method, _, _), group in groups.items():
        flat = [flat_settings(r.settings or {}) for r in group]
        if all(f == flat[0] for f in flat):
            continue
        base = flat_settings(defaults(method)) if defaults is not None else {}
        flat = [{**base, **f} for f in flat]
        fields = differing_fields(flat)
        if not fields:  # the records differed only by fields they lack at their defaults
            continue
        for run, f in zip(group, flat, strict=True):
            label = setting_label(method, {k: f.get(k) for k in fields})
            defaults_kept = bool(base) and all(repr(f.get(k)) == repr(base.get(k)) for k in fields)
            labels[run.path] = (label, method, defaults_kept)
    return [dataclasses.replace(r, method=labels[r.path][0], variant_of=labels[r.path][1],
                                at_defaults=labels[r.path][2])
            if r.path in labels else r for r in runs]  # fmt: skip


def differing_fields(flat: Sequence[dict]) -> list[str]:
    """The fields, sorted, whose values differ between the flat settings ``flat``
    (:func:`flat_settings`; a field one of them lacks differs from one that has it)."""
    return sorted(k for k in set().union(*flat) if len({repr(f.get(k)) for f in flat}) > 1)


def setting_label(method: str, fields: dict[str, Any]) -> str:
    """The report's name for a method's runs at one setting: ``"bc (updates=200000)"``,
    the fields where the method's runs differ; :func:`method_of` reads the method back."""
    return f"{method} ({', '.join(f'{k}={v}' for k, v in fields.items())})"


def method_of(label: str) -> str:
    """The method a report label names: ``"bc (updates=200000)"`` and ``"bc"`` give
    ``"bc"`` (:func:`setting_label`; no method's name holds ``" ("``)."""
    return label.split(" (", 1)[0]


def flat_settings(settings: dict) -> dict:
    """What a run learns under: one dict of its method and trainer fields (the trainer's
    prefixed where a name is in both), less :data:`NOT_SETTINGS` and :data:`COMPUTE_ONLY`."""
    method = {k: v for k, v in (settings.get("method_config") or {}).items()
              if k not in COMPUTE_ONLY}  # fmt: skip
    train = {k: v for k, v in (settings.get("train_config") or {}).items()
             if k not in NOT_SETTINGS}  # fmt: skip
    return {**method, **{(f"train.{k}" if k in method else k): v for k, v in train.items()}}


def group_by_method(runs: Sequence[RunResult]) -> dict[str, list[RunResult]]:
    """Runs by method name, in first-seen order."""
    out: dict[str, list[RunResult]] = {}
    for run in runs:
        out.setdefault(run.method, []).append(run)
    return out


def segments_wall(evaluations: Sequence[dict]) -> float:
    """Wall time of a behaviour run over all its (resumed) segments: each segment's
    ``wall_s`` restarts from 0."""
    total, last = 0.0, 0.0
    for e in evaluations:
        if e["wall_s"] < last:
            total += last
        last = e["wall_s"]
    return total + last


def check_same_run(recorded: dict, config: Any, run_dir: Path, free: set[str]) -> None:
    """A behaviour run resumes only under the config it was started with, except the
    ``free`` fields (those that do not change the learner's state)."""
    for name, value in dataclasses.asdict(config).items():
        if name not in free and name in recorded and recorded[name] != value:
            raise HissdError(f"{run_dir / 'config.json'}: field {name!r} is {recorded[name]!r}, "
                             f"the resumed run asks for {value!r}")  # fmt: skip
