"""The registry of multi-task sets (the paper's section 5, docs/design.md section 2): source
tasks for training, unseen
tasks for zero-shot evaluation. Task sets only name tasks and their benchmark
(:mod:`hissd.benchmarks`); sizes come from the benchmark's tasks
(:func:`hissd.envs.maps.get_map`, :func:`hissd.mamujoco.env.get_mujoco_task`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from hissd.envs.maps import MapSpec, UnknownMapError, get_map
from hissd.errors import HissdError
from hissd.mamujoco.env import UnknownMujocoTaskError, get_mujoco_task

if TYPE_CHECKING:
    from hissd.mamujoco.env import MujocoTaskSpec


class UnknownTaskSetError(HissdError):
    """A task-set name that is not in :data:`TASK_SETS`."""


@dataclass(frozen=True)
class TaskSet:
    """A named group of tasks: SMAX maps with the same unit types and different unit
    counts, or MaMuJoCo tasks of one robot with different disabled joints."""

    name: str
    source: tuple[str, ...]
    unseen: tuple[str, ...]
    # the benchmark it belongs to (hissd.benchmarks.BENCHMARKS): "smax" (SMAX maps) or
    # "mamujoco" (continuous MaMuJoCo tasks)
    benchmark: str = "smax"

    @property
    def tasks(self) -> tuple[str, ...]:
        """Every task, source tasks first."""
        return self.source + self.unseen

    def maps(self) -> tuple[MapSpec, ...]:
        """The SMAX maps of a SMAX set.

        Raises:
            HissdError: for a MaMuJoCo set, whose tasks are no maps (:meth:`mujoco_tasks`).
        """
        try:
            return tuple(get_map(name) for name in self.tasks)
        except UnknownMapError:
            raise HissdError(f"task set {self.name!r} holds {self.benchmark} tasks, not SMAX "
                             "maps") from None

    def mujoco_tasks(self) -> tuple[MujocoTaskSpec, ...]:
        """The task specs of a MaMuJoCo set (:mod:`hissd.mamujoco.env`).

        Raises:
            HissdError: for a SMAX set.
        """
        try:
            return tuple(get_mujoco_task(name) for name in self.tasks)
        except UnknownMujocoTaskError:
            raise HissdError(f"task set {self.name!r} holds {self.benchmark} maps, not "
                             "MaMuJoCo tasks") from None

    def is_source(self, task: str) -> bool:
        return task in self.source

    @property
    def max_allies(self) -> int:
        """Largest number of controlled agents over all tasks (the padded agent count)."""
        return max(m.num_allies for m in self.maps())

    @property
    def max_enemies(self) -> int:
        """Largest number of enemies over all tasks (the padded enemy count)."""
        return max(m.num_enemies for m in self.maps())


TASK_SETS: dict[str, TaskSet] = {
    "marine-easy": TaskSet(
        "marine-easy",
        source=("3m", "5m", "10m"),
        unseen=("4m", "6m", "7m", "8m", "9m", "11m", "12m"),
    ),
    "marine-hard": TaskSet(
        "marine-hard",
        source=("3m", "5m_vs_6m", "9m_vs_10m"),
        unseen=(
            "4m", "5m", "10m", "12m", "7m_vs_8m", "8m_vs_9m",
            "10m_vs_11m", "10m_vs_12m", "13m_vs_15m",
        ),
    ),
    "stalker-zealot": TaskSet(
        "stalker-zealot",
        source=("2s3z", "2s4z", "3s5z"),
        unseen=(
            "1s3z", "1s4z", "1s5z", "2s5z", "3s3z",
            "3s4z", "4s3z", "4s4z", "4s5z", "4s6z",
        ),
    ),
    # the paper's MAMuJoCo benchmark (docs/design.md section 2): HalfCheetah 6x1, one joint disabled
    "halfcheetah": TaskSet(
        "halfcheetah",
        source=(
            "halfcheetah-complete", "halfcheetah-back-thigh", "halfcheetah-back-foot",
            "halfcheetah-front-thigh", "halfcheetah-front-shin",
        ),
        unseen=("halfcheetah-back-shin", "halfcheetah-front-foot"),
        benchmark="mamujoco",
    ),
}  # fmt: skip


def get_task_set(name: str) -> TaskSet:
    """Return a registered task set.

    Raises:
        UnknownTaskSetError: naming the known task sets.
    """
    try:
        return TASK_SETS[name]
    except KeyError:
        raise UnknownTaskSetError(
            f"unknown task set {name!r}: expected one of {', '.join(TASK_SETS)}"
        ) from None
