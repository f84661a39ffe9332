"""The method-agnostic offline trainer: sample, update, log, checkpoint, evaluate.

``train(method, config, datasets, run_dir)`` knows a method only through the
:class:`hissd.methods.base.Method` interface. One jit-compiled step draws a multi-task
batch with the sampler and applies ``method.update``; the key of step ``i`` is
``fold_in(key, i)``, so a run resumed from a checkpoint (``resume=True``) ends with the
same parameters as an uninterrupted one. Checkpoints are flax msgpack trees written to a
temporary name and renamed, with a JSON record of the configs they belong to; loading a
checkpoint never runs code.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jax
from flax import serialization

from hissd.compilation import jit
from hissd.data import EpisodeData
from hissd.data.sampler import MultiTaskSampler
from hissd.envs.maps import MapSpec
from hissd.errors import HissdError
from hissd.io import atomic_write_bytes, atomic_write_text, provenance, write_json

if TYPE_CHECKING:  # methods import the trainer's config; the trainer needs only the type
    from hissd.methods.base import Method

CHECKPOINT = "checkpoint.msgpack"


@dataclass(frozen=True)
class TrainConfig:
    """What the trainer does; the method's own hyper-parameters live in its config."""

    task_set: str = "marine-hard"
    quality: str = "expert"
    seed: int = 0
    updates: int = 30_000  # the paper's 30000 steps
    batch_per_task: int = 32  # trajectories per task per batch (paper: 32)
    eval_every: int = 0  # updates between evaluations of every task (0: only at the end)
    eval_episodes: int = 32
    eval_tasks: str = "all"  # all (source and unseen), source, or none (smoke runs)
    checkpoint_every: int = 500
    log_every: int = 10
    data_dir: str = "data"
    # "fast" compiles ~4x faster and runs ~3.5x slower, for compile-bound tiny runs; the
    # numbers agree to float precision, not bit for bit (hissd.compilation)
    compile: str = "optimized"


class CheckpointMismatchError(HissdError):
    """A checkpoint written by a run with another config."""


def jsonable_config(config: Any) -> dict:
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


def config_defaults(method: Method) -> dict[str, dict]:
    """The default method and trainer configs, as JSON (what a missing field means)."""
    return {"method_config": jsonable_config(type(method.config)()),
            "train_config": jsonable_config(TrainConfig())}  # fmt: skip


def _load_checkpoint(
    run_dir: Path, template: Any, expected: dict, defaults: dict | None = None
) -> tuple[Any, int]:
    meta_path = (run_dir / CHECKPOINT).with_suffix(".json")
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as e:
        raise HissdError(f"{meta_path}: cannot read checkpoint record ({e})") from None
    for key in ("method", "method_config", "train_config"):
        got, want = meta.get(key), expected[key]
        if isinstance(got, dict) and isinstance(want, dict):
            # a resumed run may be made longer
            ignore = ("updates",) if key == "train_config" else ()
            fields = config_differences(got, want, (defaults or {}).get(key), ignore)
        else:
            fields = [] if got == want else [f"{got!r} != {want!r}"]
        if fields:
            raise CheckpointMismatchError(
                f"{meta_path}: field {key!r} differs from this run's config "
                f"({', '.join(fields)}); use another run directory"
            )
    try:
        state = serialization.from_bytes(template, (run_dir / CHECKPOINT).read_bytes())
    except (OSError, ValueError, KeyError) as e:
        path = run_dir / CHECKPOINT
        raise HissdError(f"{path}: cannot restore the training state ({e})") from None
    return state, int(meta["step"])


def _save_checkpoint(run_dir: Path, state: Any, step: int, record: dict) -> None:
    atomic_write_bytes(run_dir / CHECKPOINT, serialization.to_bytes(jax.device_get(state)))
    write_json((run_dir / CHECKPOINT).with_suffix(".json"), {**record, "step": step})


def _truncate_log(path: Path, step: int) -> None:
    if path.exists():
        lines = [ln for ln in path.read_text().splitlines() if json.loads(ln)["step"] <= step]
        atomic_write_text(path, "".join(ln + "\n" for ln in lines))


_PROGRAMS: dict[tuple, tuple[Method, Callable, Callable]] = {}


def sample_and_update(method: Method, sampler: MultiTaskSampler) -> Callable:
    """The pure training step ``step(state, data, key, i)``: draw a batch with the key
    ``fold_in(key, i)`` and update (jit it, or vmap it over seeds)."""

    def step(state, data, key, i):
        sample_key, update_key = jax.random.split(jax.random.fold_in(key, i))
        return method.update(state, sampler.sample_tasks(data, sample_key), update_key)

    return step


def sample_and_init(method: Method, sampler: MultiTaskSampler) -> Callable:
    """The pure ``init(data, key)``: the state of ``method`` for a batch drawn with ``key``."""
    return lambda data, key: method.init(key, sampler.sample_tasks(data, key))


def compiled_programs(
    method: Method, sampler: MultiTaskSampler, compile_mode: str = "optimized"
) -> tuple[Callable, Callable]:
    """``(init(data, key), step(state, data, key, i))`` jit-compiled once per method,
    sampler shape and compile mode (runs with the same shapes reuse the programs). One
    compiled ``init``: sampling and initialising op by op would compile every op."""
    signature = (id(method), compile_mode, *sampler.signature)
    cached = _PROGRAMS.get(signature)
    if cached is not None and cached[0] is method:
        return cached[1], cached[2]
    init = jit(sample_and_init(method, sampler), compile_mode)
    step = jit(sample_and_update(method, sampler), compile_mode)
    _PROGRAMS[signature] = (method, init, step)
    return init, step


def train(
    method: Method,
    config: TrainConfig,
    datasets: Sequence[tuple[MapSpec, EpisodeData]],
    run_dir: str | Path,
    resume: bool = False,
    progress: bool = True,
    evaluate_tasks: Sequence[str] | None = None,
    on_checkpoint: Callable[[int], None] | None = None,
) -> dict:
    """Train ``method`` offline on ``datasets`` (the source tasks) and evaluate it.

    Args:
        evaluate_tasks: maps evaluated every ``eval_every`` updates and at the end
            (default: the datasets' tasks).
        on_checkpoint: called with the step after each checkpoint is written.

    Returns the summary written to ``summary.json``.
    """
    from hissd.envs.smax import SmaxTask
    from hissd.evaluation import _result, compile_evaluators, make_evaluator, task_key
    from hissd.progress import progress_bar

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    record = {
        "method": method.name,
        "method_config": jsonable_config(method.config),
        "train_config": jsonable_config(config),
        "tasks": [spec.name for spec, _ in datasets],
    }
    sampler = MultiTaskSampler(datasets, config.batch_per_task)
    key = jax.random.PRNGKey(config.seed)
    init_key, loop_key = jax.random.split(key)
    init, step_fn = compiled_programs(method, sampler, config.compile)
    start = 0
    if resume and (run_dir / CHECKPOINT).exists():
        # shapes only: a checkpoint of another config is refused before anything compiles
        template = jax.eval_shape(init, sampler.data, init_key)
        state, start = _load_checkpoint(run_dir, template, record, config_defaults(method))
        for name in ("metrics.jsonl", "evaluations.jsonl"):
            _truncate_log(run_dir / name, start)
    else:
        state = init(sampler.data, init_key)
        for name in ("metrics.jsonl", "evaluations.jsonl"):
            (run_dir / name).unlink(missing_ok=True)
    write_json(run_dir / "config.json", {**record, "provenance": provenance()})

    eval_names = list(evaluate_tasks) if evaluate_tasks is not None else record["tasks"]
    evaluators: dict[str, Callable] = {}

    def evaluate_all(step: int) -> dict:
        params = method.policy_params(state)
        missing = {name: make_evaluator(method.policy, SmaxTask(name), config.eval_episodes,
                                        greedy=True, compile_mode=config.compile)
                   for name in eval_names if name not in evaluators}  # fmt: skip
        evaluators.update(compile_evaluators(missing, params, config.seed))
        results = {}
        for name in eval_names:
            result = _result(name, evaluators[name](params, task_key(config.seed, name)))
            # per-episode outcomes too: bootstrap statistics and marl-eval want them
            results[name] = {**result.summary(), "episode_won": result.won.tolist(),
                             "episode_return": result.returns.round(4).tolist()}  # fmt: skip
        entry = {"step": step, "tasks": results}
        with open(run_dir / "evaluations.jsonl", "a") as f:
            f.write(json.dumps(entry) + "\n")
        return entry

    started = time.perf_counter()
    with progress_bar(enabled=progress, unit="updates") as bar:
        title = f"{method.name} {config.task_set}"
        job = bar.add_task(title, total=config.updates, completed=start)
        for step in range(start, config.updates):
            state, metrics = step_fn(state, sampler.data, loop_key, step)
            done = step + 1
            if done % config.log_every == 0 or done == config.updates:
                values = {k: float(v) for k, v in jax.device_get(metrics).items()}
                values.update(step=done, wall_s=time.perf_counter() - started)
                with open(run_dir / "metrics.jsonl", "a") as f:
                    f.write(json.dumps(values) + "\n")
            if config.eval_every and done % config.eval_every == 0 and done != config.updates:
                evaluate_all(done)
            if done % config.checkpoint_every == 0 or done == config.updates:
                _save_checkpoint(run_dir, state, done, record)
                if on_checkpoint is not None:
                    on_checkpoint(done)
            bar.update(job, completed=done)
    if not (run_dir / CHECKPOINT).exists():  # updates=0: the initial policy, e.g. a baseline
        _save_checkpoint(run_dir, state, config.updates, record)
    final = evaluate_all(config.updates) if eval_names else {"tasks": {}}
    summary = {
        **record,
        "updates": config.updates,
        "wall_s": time.perf_counter() - started,
        "final": final["tasks"],
        "provenance": provenance(),
    }
    write_json(run_dir / "summary.json", summary)
    return summary


def load_policy_params(method: Method, run_dir: str | Path, example_batch) -> Any:
    """The policy parameters of a run's checkpoint (config checked against the method)."""
    run_dir = Path(run_dir)
    template = jax.eval_shape(method.init, jax.random.PRNGKey(0), example_batch)
    meta = json.loads((run_dir / CHECKPOINT).with_suffix(".json").read_text())
    expected = {"method": method.name, "method_config": jsonable_config(method.config),
                "train_config": meta["train_config"]}  # fmt: skip
    state, _ = _load_checkpoint(run_dir, template, expected, config_defaults(method))
    return method.policy_params(state)



def load_trained_policy(run_dir: str | Path) -> tuple[Method, Any, dict]:
    """``(method, policy parameters, config record)`` of a training run directory, the
    method rebuilt from the run's own ``config.json`` (so any method or variant loads)."""
    from hissd.config import from_dict
    from hissd.data.sampler import example_batch
    from hissd.envs import get_map
    from hissd.methods import METHODS, make

    run_dir = Path(run_dir)
    path = run_dir / "config.json"
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise HissdError(f"{path}: not a training run directory ({e})") from None
    if record.get("method") not in METHODS:
        raise HissdError(f"{path}: field 'method' is {record.get('method')!r}, "
                         f"expected one of {', '.join(METHODS)}")  # fmt: skip
    config = from_dict(METHODS[record["method"]][1], record["method_config"])
    method = make(record["method"], config)
    batch = example_batch([get_map(name) for name in record["tasks"]])
    return method, load_policy_params(method, run_dir, batch), record
