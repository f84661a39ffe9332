"""SMAX (jaxmarl's SMAC-style unit battles): the SMAC-style task sets, played and evaluated
in SMAX, trained from our files (:data:`~hissd.layouts.SMAX_LAYOUT`) or from the authors'
SMAC data (:data:`~hissd.layouts.PYMARL_LAYOUT`, which trains but cannot act in SMAX:
``hissd evaluate --env smac`` plays it on StarCraft II)."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import h5py

from hissd.behavior.collect import DEFAULT_EPISODES, collect_quality
from hissd.behavior.export import export_behavior
from hissd.behavior.families import family_data_dir, family_policy_dir, require_family_policies
from hissd.behavior.mappo import MappoConfig
from hissd.behavior.mappo import train as train_mappo
from hissd.behavior.policies import select_checkpoints
from hissd.behavior.ppo import train as train_ppo
from hissd.behavior.ppo_config import PPOConfig
from hissd.benchmarks.base import Benchmark, Datasets, Score, TaskEvaluator
from hissd.config import apply_overrides
from hissd.data.catalog import DATA_FORMATS, read_smax_datasets
from hissd.data.episodes import FIELDS, QUALITIES
from hissd.data.hdf5 import read_open_dataset
from hissd.data.sampler import MultiTaskSampler, example_batch
from hissd.envs.maps import MapSpec, UnknownMapError, get_map
from hissd.envs.smac_maps import get_smac_map
from hissd.envs.smax import SmaxTask
from hissd.errors import HissdError
from hissd.evaluation import (
    EvalResult,
    compile_evaluators,
    evaluate_tasks,
    make_evaluator,
    task_key,
)
from hissd.layouts import PYMARL_LAYOUT, SMAC_LAYOUT, SMAX_LAYOUT
from hissd.policy import scripted_policy
from hissd.runs import CONFIG, read_json

if TYPE_CHECKING:
    from hissd.envs.task_sets import TaskSet
    from hissd.methods.base import Method
    from hissd.training import TrainConfig


class SmaxBenchmark(Benchmark):
    name: ClassVar[str] = "smax"
    title: ClassVar[str] = "SMAX"
    layouts: ClassVar[tuple[str, ...]] = (SMAX_LAYOUT, PYMARL_LAYOUT)
    qualities: ClassVar[tuple[str, ...]] = QUALITIES
    data_formats: ClassVar[tuple[str, ...]] = DATA_FORMATS
    score: ClassVar[Score] = Score("win rate", 100.0, "%", has_win=True)
    collects_in_sweeps: ClassVar[bool] = True
    acting_layout: ClassVar[str] = SMAX_LAYOUT
    reference_policies: ClassVar[tuple[str, ...]] = ("heuristic", "random")

    def task(self, name: str) -> MapSpec:
        return get_map(name)

    def is_task(self, name: str) -> bool:
        try:
            get_map(name)
        except UnknownMapError:
            return False
        return True

    task_noun: ClassVar[str] = "map"
    task_columns: ClassVar[tuple[str, ...]] = ("allies", "enemies", "obs size", "state size",
                                               "actions")  # fmt: skip

    def task_row(self, name: str) -> Sequence[str]:
        spec = get_map(name)
        return [str(n) for n in (spec.num_allies, spec.num_enemies, spec.obs_size,
                                 spec.state_size, spec.num_actions)]  # fmt: skip

    def load_datasets(
        self, task_set: TaskSet, quality: str, data_dir: str | os.PathLike[str],
        data_format: str = "hissd", tasks: Sequence[str] = (),
    ) -> tuple[list[tuple[Any, Any]], dict[str, str]]:  # fmt: skip
        return read_smax_datasets(task_set, quality, data_dir, data_format, tasks)

    dataset_fields: ClassVar[dict[str, tuple]] = FIELDS

    def read_open(self, handle: h5py.File, path: Path, spec: Any = None,
                  verify: bool = True) -> tuple[Any, Any]:  # fmt: skip
        return read_open_dataset(handle, path, spec, verify)

    def make_sampler(self, datasets: Datasets, batch_per_task: int) -> MultiTaskSampler:
        return MultiTaskSampler(datasets, batch_per_task)

    def make_evaluator(
        self, method: Method, tasks: Sequence[str], config: TrainConfig
    ) -> TaskEvaluator:
        """Greedy SMAX episodes of every task (:mod:`hissd.evaluation`), each task's program
        compiled at its first evaluation and reused after."""
        evaluators: dict[str, Callable] = {}

        def evaluate(params: Any) -> dict[str, EvalResult]:
            missing = {name: make_evaluator(method.policy, SmaxTask(name), config.eval_episodes,
                                            greedy=True, compile_mode=config.compile)
                       for name in tasks if name not in evaluators}  # fmt: skip
            evaluators.update(compile_evaluators(missing, params, config.seed))
            return {name: EvalResult.from_arrays(
                        name, evaluators[name](params, task_key(config.seed, name)))
                    for name in tasks}  # fmt: skip

        return evaluate

    def collect(
        self, task_set: TaskSet | None, tasks: Sequence[str], quality: str, out: str, *,
        family: str, policies: str | None, episodes: int | None, seed: int,
        episode_limit: int | None = None,
    ) -> Iterator[Path]:  # fmt: skip
        """Our datasets of any SMAX maps (``task_set`` may be None: maps of any size),
        from the behaviour ``family``'s committed policies unless ``policies`` names a
        directory; ``episode_limit`` is MaMuJoCo's and not used here."""
        if quality not in (*QUALITIES, "all"):
            raise HissdError(f"data collect --quality {quality}: SMAX data come at "
                             f"{', '.join(QUALITIES)} (random: MaMuJoCo task sets only, "
                             "--task-set halfcheetah)")  # fmt: skip
        for name in tasks:
            get_map(name)  # an unknown name fails before anything is collected
        policy_dir = Path(policies) if policies else require_family_policies(family, tasks)
        for task in tasks:
            for each in QUALITIES if quality == "all" else (quality,):
                yield collect_quality(task, each, out, policy_dir, episodes or DEFAULT_EPISODES,
                                      seed)  # fmt: skip

    def default_data_dir(self, family: str) -> str:
        # the two behaviour families' files of a map must not overwrite each other
        return str(family_data_dir(family))

    def evaluate(
        self, policy: Any, params: Any, tasks: Sequence[str], episodes: int, seed: int,
        episode_limit: int | None = None, greedy: bool = True, progress: bool = True,
    ) -> dict[str, EvalResult]:  # fmt: skip
        for name in tasks:
            get_map(name)  # fail on an unknown name before compiling anything
        return evaluate_tasks(policy, params, tasks, episodes, seed, greedy=greedy,
                              progress=progress)  # fmt: skip

    def evaluate_reference(
        self, name: str, tasks: Sequence[str], episodes: int, seed: int,
        episode_limit: int | None = None,
    ) -> dict[str, EvalResult]:  # fmt: skip
        if name not in self.reference_policies:
            raise HissdError(f"evaluate --policy {name}: SMAX's reference policies are "
                             f"{', '.join(self.reference_policies)} ({name}: MaMuJoCo task "
                             "sets, --task-set halfcheetah)")  # fmt: skip
        for task in tasks:
            get_map(task)
        return evaluate_tasks(lambda spec: scripted_policy(name, spec), None, tasks, episodes,
                              seed, greedy=True)  # fmt: skip

    def train_behavior(self, task: str, out: str | None, *, seed: int, steps: int,
                       init_from: str | None, target: float | None, overrides: Sequence[str],
                       resume: bool, learner: str = "ppo") -> str:  # fmt: skip
        """The PPO learner (MAT or MAPPO-size, ``agent=``), or the earlier episode-batch
        MAPPO (``learner="episodes"``); ``target`` is a sampled win rate."""
        get_map(task)
        config_type, train = (PPOConfig, train_ppo) if learner == "ppo" else (
            MappoConfig, train_mappo)  # fmt: skip
        config = apply_overrides(config_type(map=task, seed=seed, total_env_steps=steps,
                                             init_from=init_from, target_win_rate=target),
                                 overrides)  # fmt: skip
        out = Path(out or f"runs/behavior/{task}")
        summary = train(config, out, resume=resume)
        best = summary["best"]
        return (f"{task}: {summary['updates']} updates, {summary['env_steps']:,} env steps, "
                f"{summary['wall_s'] / 60:.1f} min; best sampled win rate "
                f"{best['sampled_win_rate']:.3f} (greedy {best['greedy_win_rate']:.3f}) at "
                f"update {best['update']}; wrote {out}")  # fmt: skip

    def export_behavior(self, run: Path, out: str | None, *, family: str,
                        options: dict[str, Any]) -> str:  # fmt: skip
        """Into ``behavior_policies/FAMILY/MAP`` (``options``: medium_run, expert_only,
        keep_medium, search as ``"C,H"``)."""
        config = read_json(run / CONFIG, "behaviour run config")["config"]
        out_dir = Path(out) if out else family_policy_dir(family) / config.get("map", run.name)
        search = None
        if options.get("search"):
            try:
                candidates, horizon = (int(x) for x in options["search"].split(","))
            except ValueError:
                raise HissdError(f"--search {options['search']!r}: expected "
                                 "CANDIDATES,HORIZON, e.g. 8,24") from None  # fmt: skip
            search = {"candidates": candidates, "horizon": horizon}
        exported = export_behavior(run, out_dir, medium_run=options.get("medium_run"),
                                   expert_only=options.get("expert_only", False),
                                   search=search,
                                   keep_medium=options.get("keep_medium", False))  # fmt: skip
        chosen = select_checkpoints(exported)  # what was exported
        medium = ("no medium" if chosen.medium is None else
                  f"medium {chosen.medium.name} (win {chosen.medium_win_rate:.3f})")  # fmt: skip
        searched = read_json(exported / "behavior.json", "behaviour record").get("search")
        data = (f", its data with search {searched['candidates']},{searched['horizon']} win "
                f"{searched['win_rate']:.3f}" if searched else "")  # fmt: skip
        return (f"{chosen.map}: expert {chosen.expert.name} (win "
                f"{chosen.expert_win_rate:.3f}{data}), {medium} -> {exported}")

    def example_batch(self, task_names: Sequence[str], layout: str) -> Any:
        spec_of = get_smac_map if layout == SMAC_LAYOUT else get_map
        return example_batch([spec_of(name) for name in task_names])

    def evaluation_refusal(self, layout: str) -> str | None:
        if layout == SMAX_LAYOUT:
            return None
        return (f"the policy was trained on {layout!r} (SMAC) observations and cannot act in "
                f"SMAX (expected {SMAX_LAYOUT!r}); evaluate it on StarCraft II with "
                "`hissd evaluate --env smac --checkpoint RUN`")  # fmt: skip

    def collect_hint(self, task_set: str, task: str, quality: str, family: str,
                     data_dir: str) -> str:  # fmt: skip
        return (f"`hissd data collect --maps {task} --quality {quality} --family {family} "
                f"--out {data_dir}`")  # fmt: skip


SMAX = SmaxBenchmark()
