"""MaMuJoCo (gymnasium-robotics' multi-agent MuJoCo): the HalfCheetah task set of the
paper's section 6.2, continuous actions, per-agent MLP methods, scored by average return
(no episode is won)."""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import h5py

from hissd.behavior.policies import DEFAULT_POLICY_DIR
from hissd.benchmarks.base import Benchmark, Datasets, Score, TaskEvaluator
from hissd.config import apply_overrides
from hissd.errors import HissdError
from hissd.evaluation import EvalResult
from hissd.layouts import MAMUJOCO_LAYOUT
from hissd.mamujoco.collect import (
    BEHAVIOUR_QUALITIES,
    DEFAULT_EPISODES,
    collect_behaviour_dataset,
    collect_reference_dataset,
)
from hissd.mamujoco.data import (
    FIELDS,
    MUJOCO_QUALITIES,
    read_mujoco_datasets,
    read_open_continuous_dataset,
)
from hissd.mamujoco.env import MujocoTaskSpec, get_mujoco_task, is_mujoco_task
from hissd.mamujoco.evaluation import evaluate_mujoco_tasks, make_actor
from hissd.mamujoco.export import export_sac_run
from hissd.mamujoco.policy import reference_policy
from hissd.mamujoco.sac import train as train_sac
from hissd.mamujoco.sac_config import SACConfig
from hissd.mamujoco.sampler import TransitionSampler, example_transition_batch
from hissd.runs import read_json

if TYPE_CHECKING:
    from hissd.envs.task_sets import TaskSet
    from hissd.methods.base import Method
    from hissd.training import TrainConfig


class MujocoBenchmark(Benchmark):
    name: ClassVar[str] = "mamujoco"
    title: ClassVar[str] = "MaMuJoCo, continuous actions"
    layouts: ClassVar[tuple[str, ...]] = (MAMUJOCO_LAYOUT,)
    qualities: ClassVar[tuple[str, ...]] = MUJOCO_QUALITIES
    data_formats: ClassVar[tuple[str, ...]] = ("hissd",)  # no public offline data to read
    score: ClassVar[Score] = Score("average return")
    # the SAC behaviour policies' collector has its own sizes: made by `hissd data collect`
    collects_in_sweeps: ClassVar[bool] = False
    acting_layout: ClassVar[str] = MAMUJOCO_LAYOUT
    reference_policies: ClassVar[tuple[str, ...]] = ("random", "zero")

    def task(self, name: str) -> MujocoTaskSpec:
        return get_mujoco_task(name)

    def is_task(self, name: str) -> bool:
        return is_mujoco_task(name)

    task_columns: ClassVar[tuple[str, ...]] = ("agents", "disabled", "obs sizes", "state size",
                                               "action dims", "episode limit")  # fmt: skip
    text_columns: ClassVar[frozenset[str]] = frozenset({"disabled"})

    def task_row(self, name: str) -> Sequence[str]:
        spec = get_mujoco_task(name)
        return [str(spec.num_agents), spec.disabled_name or "none",
                "/".join(map(str, spec.obs_sizes)), str(spec.state_size),
                "/".join(map(str, spec.action_dims)), str(spec.episode_limit)]  # fmt: skip

    def load_datasets(
        self, task_set: TaskSet, quality: str, data_dir: str | os.PathLike[str],
        data_format: str = "hissd", tasks: Sequence[str] = (),
    ) -> tuple[list[tuple[Any, Any]], dict[str, str]]:  # fmt: skip
        return read_mujoco_datasets(task_set, quality, data_dir, tasks)

    dataset_fields: ClassVar[dict[str, tuple]] = FIELDS

    def read_open(self, handle: h5py.File, path: Path, spec: Any = None,
                  verify: bool = True) -> tuple[Any, Any]:  # fmt: skip
        return read_open_continuous_dataset(handle, path, spec, verify)

    def make_sampler(self, datasets: Datasets, batch_per_task: int) -> TransitionSampler:
        return TransitionSampler(datasets, batch_per_task)

    def make_evaluator(
        self, method: Method, tasks: Sequence[str], config: TrainConfig
    ) -> TaskEvaluator:
        """MaMuJoCo episodes of every task (:func:`~hissd.mamujoco.evaluation.
        evaluate_mujoco_tasks`, metric ``return``), the policy compiled once for the run;
        ``config.eval_episode_limit`` shortens the episodes."""
        actor = make_actor(method.policy)

        def evaluate(params: Any) -> dict[str, EvalResult]:
            return evaluate_mujoco_tasks(
                method.policy, params, tasks, config.eval_episodes, config.seed,
                episode_limit=config.eval_episode_limit or None, progress=False, actor=actor,
            )  # fmt: skip

        return evaluate

    def collect(
        self, task_set: TaskSet | None, tasks: Sequence[str], quality: str, out: str, *,
        family: str, policies: str | None, episodes: int | None, seed: int,
        episode_limit: int | None = None,
    ) -> Iterator[Path]:  # fmt: skip
        """The committed SAC behaviour policies' data (expert, medium, medium-expert; all
        of them for ``"all"``) or uniform-random data of the task set's tasks (default:
        its source tasks). Its policies are in no behaviour family (``family`` unused)."""
        if task_set is None:
            raise HissdError(f"data collect --maps {','.join(tasks)}: no MaMuJoCo task set "
                             "holds all of them")  # fmt: skip
        if quality not in (*self.qualities, "all") or quality == "medium-replay":
            raise HissdError(f"data collect --task-set {task_set.name}: no {quality} for "
                             "MaMuJoCo (expert, medium, medium-expert, random)")  # fmt: skip
        specs = {name: get_mujoco_task(name) for name in task_set.tasks}
        for task in tasks or task_set.source:
            if task not in specs:
                raise HissdError(f"data collect: {task!r} is not a task of {task_set.name}")
            spec = specs[task].with_episode_limit(episode_limit) if episode_limit else specs[task]
            for each in BEHAVIOUR_QUALITIES if quality == "all" else (quality,):
                if each == "random":
                    yield collect_reference_dataset(spec, out, "random",
                                                    episodes or DEFAULT_EPISODES, seed)
                else:
                    yield collect_behaviour_dataset(spec, each, out, policies or DEFAULT_POLICY_DIR,
                                                    episodes or DEFAULT_EPISODES, seed)

    def default_data_dir(self, family: str) -> str:
        return "data"  # its behaviour policies are in no family

    def evaluate(
        self, policy: Any, params: Any, tasks: Sequence[str], episodes: int, seed: int,
        episode_limit: int | None = None, greedy: bool = True, progress: bool = True,
    ) -> dict[str, EvalResult]:  # fmt: skip
        if not greedy:
            raise HissdError("evaluate --sample: a MaMuJoCo policy acts deterministically (its "
                             "act has no sampling mode); evaluate it without --sample")  # fmt: skip
        return evaluate_mujoco_tasks(policy, params, tasks, episodes, seed,
                                     episode_limit=episode_limit, progress=progress)  # fmt: skip

    def evaluate_reference(
        self, name: str, tasks: Sequence[str], episodes: int, seed: int,
        episode_limit: int | None = None,
    ) -> dict[str, EvalResult]:  # fmt: skip
        if name not in self.reference_policies:
            raise HissdError(f"evaluate --policy {name}: MaMuJoCo's reference policies are "
                             f"{', '.join(self.reference_policies)} (the SMAX heuristic has "
                             "no MaMuJoCo counterpart)")  # fmt: skip
        policy = reference_policy(name, get_mujoco_task(tasks[0]))
        return self.evaluate(policy, None, tasks, episodes, seed, episode_limit)

    def train_behavior(self, task: str, out: str | None, *, seed: int, steps: int,
                       init_from: str | None, target: float | None, overrides: Sequence[str],
                       resume: bool, learner: str = "ppo") -> str:  # fmt: skip
        """The SAC learner (:mod:`hissd.mamujoco.sac`, whatever ``learner``); ``target`` is
        a sampled return."""
        config = apply_overrides(SACConfig(task=task, seed=seed, total_env_steps=steps,
                                           init_from=init_from, target_return=target),
                                 overrides)  # fmt: skip
        out = Path(out or f"runs/behavior/sac_{task}")
        summary = train_sac(config, out, resume=resume)
        best = summary["best"]
        return (f"{task}: {summary['updates']:,} updates, {summary['env_steps']:,} env steps, "
                f"{summary['wall_s'] / 60:.1f} min; best sampled return "
                f"{best['sampled_return']:,.0f} (greedy {best['greedy_return']:,.0f}) at "
                f"{best['env_steps']:,} steps; wrote {out}")  # fmt: skip

    def export_behavior(self, run: Path, out: str | None, *, family: str,
                        options: dict[str, Any]) -> str:  # fmt: skip
        """Into ``behavior_policies/TASK`` (its policies are in no family; ``options``:
        medium_run, max_return, -1 for the best)."""
        max_return = options.get("max_return", -1)
        exported = export_sac_run(run, out, medium_run=options.get("medium_run"),
                                  max_return=None if max_return < 0 else max_return)
        meta = read_json(exported / "behavior.json", "behaviour record")
        expert, medium = meta["expert"], meta["medium"]
        return (f"{meta['map']}: expert {expert['reevaluated_return']:,.0f} at "
                f"{expert['env_steps']:,} steps, medium {medium['reevaluated_return']:,.0f} at "
                f"{medium['env_steps']:,} steps (32 re-evaluated episodes each) -> {exported}")

    def example_batch(self, task_names: Sequence[str], layout: str) -> Any:
        return example_transition_batch([get_mujoco_task(name) for name in task_names])

    def collect_hint(self, task_set: str, task: str, quality: str, family: str,
                     data_dir: str) -> str:  # fmt: skip
        return f"`hissd data collect --task-set {task_set} --maps {task} --quality {quality}`"


MAMUJOCO = MujocoBenchmark()
