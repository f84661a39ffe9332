"""The trainer's config (:class:`TrainConfig`), apart from the trainer so that the method
registry's presets can name it without importing the training loop."""

from __future__ import annotations

from dataclasses import dataclass

EVAL_TASK_CHOICES = ("all", "source", "none")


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
    # all: the task set's source and unseen tasks; source: the tasks trained on; none
    eval_tasks: str = "all"
    checkpoint_every: int = 500
    log_every: int = 10
    data_dir: str = "data"
    # "hissd": our files <data_dir>/<map>/<quality>.h5; "pymarl": the authors' ODIS tree
    # <data_dir>/<map>/<quality>/part_*.h5 of SMAC observations (hissd.data.catalog)
    data_format: str = "hissd"
    # the maps trained on (default: the task set's source tasks)
    source_maps: tuple[str, ...] = ()
    # "fast" compiles ~4x faster and runs ~3.5x slower, for compile-bound tiny runs; the
    # numbers agree to float precision, not bit for bit (hissd.compilation)
    compile: str = "optimized"
    # MaMuJoCo sets: steps per evaluation episode (0: the task's own, 1000); shorter only
    # for smoke runs and tests
    eval_episode_limit: int = 0
