"""The method-agnostic offline trainer: sample, update, log, checkpoint, evaluate.

``train(method, config, run_dir)`` knows a method only through the
:class:`hissd.methods.base.Method` interface and reads the source datasets its config
names (``task_set``, ``quality``, ``data_dir``; :mod:`hissd.data.catalog`). One
jit-compiled step draws a multi-task batch with the sampler and applies
``method.update``; the key of step ``i`` is ``fold_in(key, i)``, so a run resumed from a
checkpoint (``resume=True``) ends with the same parameters as an uninterrupted one. The
run directory's files are :mod:`hissd.runs`'s.

The datasets' benchmark (:mod:`hissd.benchmarks`) supplies the parts that differ: its
reader, the sampler (:class:`Sampler`: SMAX/SMAC episodes as entity tokens,
:class:`~hissd.data.sampler.MultiTaskSampler`; MaMuJoCo transitions,
:class:`~hissd.mamujoco.sampler.TransitionSampler`) and the evaluator
(:class:`~hissd.benchmarks.TaskEvaluator`: SMAX's vmapped episodes, or MuJoCo's batched
policy, :mod:`hissd.mamujoco.evaluation`). Everything else is shared.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import jax
import jax.numpy as jnp

from hissd.benchmarks import benchmark_of_datasets, load_training_datasets_and_checksums
from hissd.benchmarks.base import Datasets
from hissd.compilation import jit
from hissd.config import ConfigError
from hissd.data.catalog import dataset_path
from hissd.data.episodes import field_checksums
from hissd.data.errors import LayoutMismatchError
from hissd.data.hdf5 import read_info
from hissd.envs import get_task_set
from hissd.finite import refuse_stopped, stop_run, term_name, watch_finite
from hissd.io import peak_memory_gb, provenance, write_json
from hissd.layouts import SMAX_LAYOUT
from hissd.locks import one_writer
from hissd.methods import METHODS, recorded_defaults
from hissd.progress import progress_bar
from hissd.runs import (
    CHECKPOINT,
    CONFIG,
    EVALUATIONS,
    METRICS,
    STOPPED,
    SUMMARY,
    append_jsonl,
    checkpoint_wall,
    jsonable_config,
    load_checkpoint,
    remove_logs,
    save_checkpoint,
    truncate_logs,
)
from hissd.train_config import EVAL_TASK_CHOICES, TrainConfig

if TYPE_CHECKING:  # methods import the trainer's config; the trainer needs only the type
    from hissd.methods.base import Method

def config_defaults(method: Method) -> dict[str, dict]:
    """The default method and trainer configs, as JSON: what a field missing from a record
    (written before the field existed) means on resume and in a sweep, as in reports
    (:func:`hissd.methods.recorded_defaults`: a registered variant's defaults carry its
    own values, e.g. ``planning=False`` for ``hissd-no-planning``); an unregistered
    method's are its config class's."""
    if method.name in METHODS:
        return recorded_defaults(method.name)
    return {"method_config": jsonable_config(type(method.config)()),
            "train_config": jsonable_config(TrainConfig())}  # fmt: skip


def run_record(
    method: Method,
    config: TrainConfig,
    tasks: Sequence[str],
    layout: str = SMAX_LAYOUT,
    datasets: dict[str, str] | None = None,
    data_provenance: dict[str, dict] | None = None,
) -> dict:
    """What a run's ``config.json``, checkpoint record and summary say it is; a run on
    another observation layout than SMAX's names it (``layout``: where its policy acts).
    ``datasets`` (task -> sha256, :func:`dataset_checksums`) names the data it trained on:
    the config names only a directory, whose files may be recollected or replaced.
    ``data_provenance`` (task -> what made the data, :func:`data_provenance`) names each
    dataset's behaviour family and its policy's initialisation history."""
    record = {"method": method.name, "method_config": jsonable_config(method.config),
              "train_config": jsonable_config(config), "tasks": list(tasks)}  # fmt: skip
    if layout != SMAX_LAYOUT:
        record["layout"] = layout
    if datasets is not None:
        record["datasets"] = dict(datasets)
    if data_provenance:
        record["data_provenance"] = dict(data_provenance)
    return record


def data_provenance(config: TrainConfig, tasks: Sequence[str]) -> dict[str, dict]:
    """Per task, what its dataset's attributes say made it: the behaviour family, the
    policy and its checkpoint, and the policy's initialisation history (our SMAX files;
    ``{}`` for the authors' files and for data handed in memory, which record none)."""
    if config.data_format != "hissd":
        return {}
    out = {}
    for task in tasks:
        path = dataset_path(config.data_dir, task, config.quality)
        if not path.exists():
            return {}
        info = read_info(path)
        out[task] = {"family": info.behaviour_family or "not recorded",
                     "behaviour_policy": info.behaviour_policy,
                     "behaviour_checkpoint": info.behaviour_checkpoint,
                     "initialisation": info.behaviour_initialisation or "not recorded"}
    return out


def dataset_checksums(datasets: Datasets) -> dict[str, str]:
    """Each task's sha256 over its episodes' arrays (:func:`~hissd.data.episodes.
    field_checksums`): the ``checksum`` its file's attributes and card give, as reading a
    file verifies that the decoded arrays hash to it. For datasets handed in memory: the
    trainer takes a read file's from the read (:func:`~hissd.benchmarks.
    load_training_datasets_and_checksums`), as this costs ~2.5 s per GB of episodes here
    (two sha256 passes; Stalker-Zealot expert data, 3 GB: ~7 s)."""
    fields = benchmark_of_datasets(datasets).dataset_fields
    return {spec.name: field_checksums(data.arrays(), fields)[0] for spec, data in datasets}


def run_layout(record: dict) -> str:
    """The observation layout a run's policy was trained on (runs before SMAC: SMAX's)."""
    return record.get("layout", SMAX_LAYOUT)


def evaluation_tasks(config: TrainConfig, trained_on: Sequence[str]) -> list[str]:
    """The maps a run evaluates (``config.eval_tasks``): ``source`` the tasks it trained
    on; ``all`` those and the task set's unseen tasks; ``none`` nothing (smoke runs)."""
    if config.eval_tasks not in EVAL_TASK_CHOICES:
        raise ConfigError(f"field 'eval_tasks' is {config.eval_tasks!r}, expected one of "
                          f"{', '.join(EVAL_TASK_CHOICES)}")  # fmt: skip
    if config.eval_tasks == "none":
        return []
    tasks = list(trained_on)
    if config.eval_tasks == "all":
        tasks += [t for t in get_task_set(config.task_set).unseen if t not in tasks]
    return tasks


class Sampler(Protocol):
    """What the trainer needs of a sampler: the device arrays it samples from (``data``,
    passed to the compiled programs as an argument), what its compiled sampling depends
    on besides their values (``signature``), the tasks in order, and the pure, jittable
    ``sample_tasks(data, key)`` whose batch ``method.init`` and ``method.update`` take.
    Samplers whose batches can be cut to a shorter horizon also have ``apply``
    (:meth:`~hissd.data.sampler.MultiTaskSampler.apply`)."""

    data: Any

    @property
    def signature(self) -> tuple: ...

    @property
    def task_names(self) -> tuple[str, ...]: ...

    def sample_tasks(self, data: Any, key: jax.Array) -> Any: ...


def make_sampler(datasets: Datasets, batch_per_task: int) -> Sampler:
    """The sampler of the datasets' benchmark (:meth:`hissd.benchmarks.Benchmark.
    make_sampler`): transitions for MaMuJoCo, episodes for SMAX and SMAC, ``batch_per_task``
    of them per task. Both refuse datasets of mixed layouts."""
    return benchmark_of_datasets(datasets).make_sampler(datasets, batch_per_task)


_PROGRAMS: dict[tuple, tuple[Method, Callable, Callable]] = {}


def sample_and_update(method: Method, sampler: Sampler) -> Callable:
    """The pure training step ``step(state, data, key, i)``: draw a batch with the key
    ``fold_in(key, i)`` and update (jit it, or vmap it over seeds).

    A method whose update is unchanged by trailing padded steps says so with a true
    ``horizon_invariant`` attribute; its batches are then cut to the sampler's smallest
    bucket that holds them (:meth:`MultiTaskSampler.apply`: the same episodes, the same
    numbers to float precision, fewer steps computed). Any other method gets the full
    horizons, as its update may draw random numbers shaped by them (HiSSD's contrastive
    agent-steps, ODIS's Gumbel noise), which the cut would change.
    """
    bucketed = method.horizon_invariant

    def step(state, data, key, i):
        sample_key, update_key = jax.random.split(jax.random.fold_in(key, i))
        if bucketed:
            return sampler.apply(method.update, state, data, sample_key, update_key)
        return method.update(state, sampler.sample_tasks(data, sample_key), update_key)

    return step


def sample_and_init(method: Method, sampler: Sampler) -> Callable:
    """The pure ``init(data, key)``: the state of ``method`` for a batch drawn with ``key``.

    A method with a true ``uses_data_statistics`` attribute is also given the sampler's
    statistics of the whole dataset (:meth:`~hissd.mamujoco.sampler.
    TransitionSampler.statistics`: IQL's and ODIS's normalisations), which it keeps in its
    state, so in the checkpoint: a resumed run and ``hissd evaluate --checkpoint`` read
    them back instead of recomputing them.
    """
    if method.uses_data_statistics:
        return lambda data, key: method.init(key, sampler.sample_tasks(data, key),
                                             sampler.statistics(data))  # fmt: skip
    return lambda data, key: method.init(key, sampler.sample_tasks(data, key))


def compiled_programs(
    method: Method, sampler: Sampler, compile_mode: str = "optimized", watch: bool = False
) -> tuple[Callable, Callable]:
    """``(init(data, key), step(state, data, key, i))`` jit-compiled once per method,
    sampler shape and compile mode (runs with the same shapes reuse the programs). One
    compiled ``init``: sampling and initialising op by op would compile every op. With
    ``watch``, the step is :func:`watch_finite`'s, ``step(state, data, key, i, watch)``."""
    signature = (id(method), compile_mode, watch, *sampler.signature)
    cached = _PROGRAMS.get(signature)
    if cached is not None and cached[0] is method:
        return cached[1], cached[2]
    init = jit(sample_and_init(method, sampler), compile_mode)
    step = sample_and_update(method, sampler)
    step = jit(watch_finite(step) if watch else step, compile_mode)
    _PROGRAMS[signature] = (method, init, step)
    return init, step


def stop_nonfinite(run_dir: Path, method: Method, watch: jax.Array, metrics: dict,
                   checkpoint: int | None) -> None:  # fmt: skip
    """Stop the run (:func:`hissd.finite.stop_run`) if ``watch`` saw a non-finite value;
    ``checkpoint``: the last update saved."""
    update, term = (int(x) for x in jax.device_get(watch))
    if update >= 0:
        kept = None if checkpoint is None else f"update {checkpoint} in {run_dir / CHECKPOINT}"
        stop_run(run_dir, method.name, update + 1, term_name(sorted(metrics), term), kept)


@one_writer("run", "run_dir")
def train(
    method: Method,
    config: TrainConfig,
    run_dir: str | Path,
    datasets: Datasets | None = None,
    resume: bool = False,
    progress: bool = True,
    evaluate_tasks: Sequence[str] | None = None,
    on_checkpoint: Callable[[int], None] | None = None,
) -> dict:
    """Train ``method`` offline on the source tasks and evaluate it.

    Args:
        datasets: ``(map, episodes)`` per source task (SMAX or SMAC maps and
            :class:`~hissd.data.episodes.EpisodeData`, or MaMuJoCo task specs and
            :class:`~hissd.mamujoco.data.ContinuousEpisodeData`); default the config's
            (:func:`hissd.benchmarks.load_training_datasets` of ``task_set``,
            ``quality``, ``data_dir``, ``data_format``, ``source_maps``).
        resume: continue from the run directory's checkpoint (refused when it belongs to
            another config).
        evaluate_tasks: the maps (or MaMuJoCo tasks) evaluated every ``eval_every``
            updates and at the end (default: :func:`evaluation_tasks` of the config).
        on_checkpoint: called with the step after each checkpoint is written.

    A run on SMAC data (:class:`~hissd.envs.smac_maps.SmacMapSpec` datasets) cannot be
    evaluated in SMAX, whose observations are laid out otherwise: it evaluates nothing
    (the summary's ``evaluation`` says why; ``hissd evaluate --env smac`` plays it on
    StarCraft II), and an explicit ``evaluate_tasks`` is refused.

    A run on MaMuJoCo data evaluates with the MaMuJoCo evaluator (average return); a
    method of another benchmark (``method.benchmark``) is refused.

    Returns the summary written to ``summary.json``.
    """
    checksums = None  # verified as the files are read; datasets passed in are hashed here
    if datasets is None:
        datasets, checksums = load_training_datasets_and_checksums(
            config.task_set, config.quality, config.data_dir, config.data_format,
            config.source_maps,
        )  # fmt: skip
    benchmark = benchmark_of_datasets(datasets)
    if benchmark.name != method.benchmark:
        raise ConfigError(f"method {method.name!r} trains on {method.benchmark} task sets, but "
                          f"the datasets hold {benchmark.name} tasks ({datasets[0][0].name}, "
                          "...)")  # fmt: skip
    sampler = benchmark.make_sampler(datasets, config.batch_per_task)  # refuses mixed layouts
    layout = datasets[0][0].data_layout
    tasks = [spec.name for spec, _ in datasets]
    record = run_record(method, config, tasks, layout, checksums or dataset_checksums(datasets),
                        data_provenance(config, tasks) if checksums else None)  # fmt: skip
    # the sampler holds its own copy of the episodes (device arrays): the host copy, as
    # large (3 GB of Marine-Hard expert data), is freed here unless the caller keeps it
    del datasets
    eval_names = (list(evaluate_tasks) if evaluate_tasks is not None
                  else evaluation_tasks(config, record["tasks"]))  # fmt: skip
    skipped, refusal = None, benchmark.evaluation_refusal(layout)
    if refusal is not None:
        if evaluate_tasks:
            raise LayoutMismatchError(f"<dataset of {record['tasks'][0]}>", "layout", refusal)
        if eval_names:
            skipped = f"skipped: {refusal}"
        eval_names = []
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    key = jax.random.PRNGKey(config.seed)
    init_key, loop_key = jax.random.split(key)
    init, step_fn = compiled_programs(method, sampler, config.compile, watch=True)
    start, prior_wall, saved = 0, 0.0, None
    if resume:
        refuse_stopped(run_dir)
    if resume and (run_dir / CHECKPOINT).exists():
        # shapes only: a checkpoint of another config is refused before anything compiles
        template = jax.eval_shape(init, sampler.data, init_key)
        # a resumed run may be made longer
        # what made the data is said, not compared: the sha256s already pin the episodes
        expected = {k: v for k, v in record.items() if k != "data_provenance"}
        state, start = load_checkpoint(run_dir, template, expected, config_defaults(method),
                                       ignore={"train_config": ("updates",)})  # fmt: skip
        prior_wall = checkpoint_wall(run_dir)  # before truncate_logs (its fallback)
        truncate_logs(run_dir, start)
        saved = start
    else:
        state = init(sampler.data, init_key)
        remove_logs(run_dir, STOPPED)
    write_json(run_dir / CONFIG, {**record, "provenance": provenance()})

    evaluator = benchmark.make_evaluator(method, eval_names, config)

    def evaluate_all(step: int) -> dict:
        results = {}
        for name, result in evaluator(method.policy_params(state)).items():
            # per-episode outcomes too: bootstrap statistics and marl-eval want them
            results[name] = {**result.summary(), "episode_won": result.won.tolist(),
                             "episode_return": result.returns.round(4).tolist()}  # fmt: skip
        entry = {"step": step, "tasks": results}
        append_jsonl(run_dir / EVALUATIONS, entry)
        return entry

    started = time.perf_counter()
    # wall_s counts the training time of the kept updates over every resumed segment (the
    # work a killed segment did after its last checkpoint is redone, not counted twice)
    def wall() -> float:
        return prior_wall + time.perf_counter() - started

    def peak_memory() -> float:
        # the process's peak resident memory so far: the metric lines show when it grows
        # (the first evaluation's compilation), the summary what a run needs, e.g. to
        # tell how many fit side by side
        return round(peak_memory_gb(), 3)

    with progress_bar(enabled=progress, unit="updates") as bar:
        title = f"{method.name} {config.task_set}"
        job = bar.add_task(title, total=config.updates, completed=start)
        watch = jnp.full((2,), -1, jnp.int32)
        for step in range(start, config.updates):
            state, metrics, watch = step_fn(state, sampler.data, loop_key, step, watch)
            done = step + 1
            logging = done % config.log_every == 0 or done == config.updates
            evaluating = bool(config.eval_every) and done % config.eval_every == 0
            checkpointing = done % config.checkpoint_every == 0 or done == config.updates
            if logging or evaluating or checkpointing:
                # before anything is written: no NaN in a log, a checkpoint or an episode
                stop_nonfinite(run_dir, method, watch, metrics, saved)
            if logging:
                values = {k: float(v) for k, v in jax.device_get(metrics).items()}
                append_jsonl(run_dir / METRICS,
                             {**values, "step": done, "wall_s": wall(),
                              "peak_memory_gb": peak_memory()})
            if evaluating and done != config.updates:
                evaluate_all(done)
            if checkpointing:
                save_checkpoint(run_dir, state, done, record, wall())
                saved = done
                if on_checkpoint is not None:
                    on_checkpoint(done)
            bar.update(job, completed=done)
    if not (run_dir / CHECKPOINT).exists():  # updates=0: the initial policy, e.g. a baseline
        save_checkpoint(run_dir, state, config.updates, record, wall())
    final = evaluate_all(config.updates) if eval_names else {"tasks": {}}
    summary = {
        **record,
        "updates": config.updates,
        "wall_s": wall(),
        "peak_memory_gb": peak_memory(),  # of this segment's process, if resumed
        "final": final["tasks"],
        **({"evaluation": skipped} if skipped else {}),
        "provenance": provenance(),
    }
    write_json(run_dir / SUMMARY, summary)
    return summary
