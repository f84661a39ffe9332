"""Vectorised, jit-compiled evaluation of any :class:`~hissd.policy.Policy` on SMAX tasks.

All episodes of a task run in parallel in the one episode loop of :mod:`hissd.rollout`
(dead agents take *stop*; an action the environment marks unavailable is replaced by stop
and counted, so a policy bug shows up in ``invalid_actions`` instead of silently changing
the battle). This module never trains anything.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from typing import Any

import jax
import numpy as np

from hissd.compilation import jit
from hissd.cores import available_cores
from hissd.envs.maps import MapSpec, get_map
from hissd.envs.smax import SmaxTask
from hissd.envs.task_sets import TaskSet
from hissd.envs.tokens import TokenLayout
from hissd.policy import Params, Policy
from hissd.progress import progress_bar
from hissd.rollout import make_episode_loop


@dataclass(frozen=True)
class EvalResult:
    """Outcome of ``episodes`` parallel episodes of one task (per-episode arrays included)."""

    task: str
    win_rate: float
    mean_return: float
    mean_length: float
    won: np.ndarray  # [episodes] bool
    returns: np.ndarray  # [episodes]
    lengths: np.ndarray  # [episodes] env steps
    invalid_actions: int  # unavailable actions the policy chose (replaced by stop)
    # the headline metric: "win_rate" on SMAX; "return" on MaMuJoCo, which has no wins
    # (hissd.mamujoco.evaluation; won is then all False)
    metric: str = "win_rate"

    @property
    def episodes(self) -> int:
        return len(self.won)

    @property
    def score(self) -> float:
        """The value of :attr:`metric`: the win rate, or the mean return."""
        return self.mean_return if self.metric == "return" else self.win_rate

    @classmethod
    def from_arrays(cls, task: str, out: dict[str, jax.Array]) -> EvalResult:
        """The result of an evaluator's per-episode arrays (:func:`make_evaluator`)."""
        out = jax.device_get(out)
        return cls(
            task=task,
            win_rate=float(np.mean(out["won"])),
            mean_return=float(np.mean(out["returns"])),
            mean_length=float(np.mean(out["lengths"])),
            won=np.asarray(out["won"]),
            returns=np.asarray(out["returns"]),
            lengths=np.asarray(out["lengths"]),
            invalid_actions=int(np.sum(out["invalid"])),
        )

    def summary(self) -> dict[str, Any]:
        """JSON-ready scalars (no per-episode arrays)."""
        d = asdict(self)
        for key in ("won", "returns", "lengths"):
            d.pop(key)
        d["episodes"] = self.episodes
        return d


def make_evaluator(
    policy: Policy,
    task: SmaxTask,
    episodes: int,
    greedy: bool = True,
    layout: TokenLayout | None = None,
    compile_mode: str = "optimized",
) -> Callable[[Params, jax.Array], dict[str, jax.Array]]:
    """Build ``run(params, key) -> per-episode arrays``, jit-compiled once and reusable.

    Args:
        policy: any policy; ``act`` is vmapped over episodes.
        task: the SMAX task to play.
        episodes: parallel episodes per call.
        greedy: passed to ``policy.act`` (the paper's protocol, docs/design.md section 7,
            uses greedy actions).
        layout: token padding (default: the task's own sizes, no padding).
        compile_mode: see :mod:`hissd.compilation`.
    """
    loop = make_episode_loop(policy, task, episodes, greedy, layout)
    return jit(loop, compile_mode)


def task_key(seed: int, task: str) -> jax.Array:
    """The evaluation key of one task: depends on the seed and the task name only, so adding
    a task to a set never changes the episodes of the others."""
    return jax.random.fold_in(jax.random.PRNGKey(seed), zlib.crc32(task.encode()))


def compile_evaluators(
    evaluators: dict[str, Callable], params: Params, seed: int = 0
) -> Iterator[tuple[str, Callable]]:
    """Compile jitted evaluators (:func:`make_evaluator`, keyed by task name) for
    ``params``; yield ``(task, compiled evaluator)`` in order, each called like the
    evaluator with ``(params, task_key(seed, task))``.

    While this process may use one core, each task is traced and compiled in turn. Once
    it may use more (a sweep lends the cores of lanes that ran out of work), the other
    tasks are traced one after another (tracing holds the GIL) while XLA compiles them
    in one thread per core: six tiny BC-t evaluators on 2 cores take 16.3 s instead of
    20.1 s, six HiSSD ones 17.9 s instead of 23.3 s (threads on a single core would only
    take turns, ~8 % slower).
    """
    names = list(evaluators)
    lower = lambda name: evaluators[name].lower(params, task_key(seed, name))
    for i, name in enumerate(names):
        cores = len(available_cores())
        if cores > 1:
            with ThreadPoolExecutor(cores) as pool:
                futures = [(n, pool.submit(lower(n).compile)) for n in names[i:]]
                for n, future in futures:
                    yield n, future.result()
            return
        yield name, lower(name).compile()


def evaluate(
    policy: Policy,
    params: Params,
    task: SmaxTask | MapSpec | str,
    episodes: int = 32,
    seed: int = 0,
    greedy: bool = True,
    layout: TokenLayout | None = None,
) -> EvalResult:
    """Play ``episodes`` episodes of ``task`` in parallel and return win rate and returns.

    Same policy, parameters, task, episode count and seed give identical results.
    """
    if not isinstance(task, SmaxTask):
        task = SmaxTask(task)
    run = make_evaluator(policy, task, episodes, greedy, layout)
    return EvalResult.from_arrays(task.name, run(params, task_key(seed, task.name)))


PolicyForTask = Policy | Callable[[MapSpec], Policy]


def evaluate_tasks(
    policy: PolicyForTask,
    params: Params,
    tasks: Sequence[str],
    episodes: int = 32,
    seed: int = 0,
    greedy: bool = True,
    pad_to: tuple[int, int] | None = None,
    progress: bool = True,
) -> dict[str, EvalResult]:
    """Evaluate on several maps, one after another, with a progress bar.

    Args:
        policy: a policy, or a function from a map to a policy (for map-bound policies
            such as the SMAX heuristic).
        pad_to: ``(max_agents, max_enemies)`` token padding; default each task's own size.
    """
    runs = {}
    for name in tasks:
        spec = get_map(name)
        task_policy = policy if isinstance(policy, Policy) else policy(spec)
        layout = None
        if pad_to is not None:
            layout = TokenLayout.for_map(
                spec, max(pad_to[0], spec.num_allies), max(pad_to[1], spec.num_enemies)
            )
        runs[name] = make_evaluator(task_policy, SmaxTask(spec), episodes, greedy, layout)
    results: dict[str, EvalResult] = {}
    with progress_bar(enabled=progress) as bar:
        job = bar.add_task("compiling the evaluators", total=len(tasks))
        for name, run in compile_evaluators(runs, params, seed):
            bar.update(job, description=f"evaluating {name}")
            results[name] = EvalResult.from_arrays(name, run(params, task_key(seed, name)))
            bar.advance(job)
    return results


def summarise(task_set: TaskSet | None, results: dict[str, EvalResult]) -> dict[str, Any]:
    """Per-task scalars plus source and unseen averages of the win rate (and of the mean
    return where that is the metric, MaMuJoCo's)."""
    out: dict[str, Any] = {"tasks": {name: r.summary() for name, r in results.items()}}
    if task_set is not None:
        for split, names in (("source", task_set.source), ("unseen", task_set.unseen)):
            rates = [results[n].win_rate for n in names if n in results]
            if rates:
                out[f"{split}_win_rate"] = float(np.mean(rates))
            returns = [results[n].mean_return for n in names
                       if n in results and results[n].metric == "return"]  # fmt: skip
            if returns:
                out[f"{split}_return"] = float(np.mean(returns))
    return out
