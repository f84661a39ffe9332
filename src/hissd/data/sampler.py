"""The multi-task sampler: the only path from offline data into a trainer.

The episodes of every source task are held as device arrays (one pytree argument, not
constants baked into the compiled program), each cut to its own longest episode plus
the final observation (SMAX battles are far shorter than the step limit, so holding the
full padded length would mostly move zeros). One call draws ``B`` episodes from each
task and turns them into entity tokens with :mod:`hissd.envs.tokens`, in one of two
layouts:

- :meth:`MultiTaskSampler.sample_tasks` (what the trainers use): one :class:`Batch` per
  task at that task's own sizes (agents, enemies, horizon). Nothing is padded across
  tasks, so a 3m batch does not pay for 9m_vs_10m's entities or its 141 steps; the
  networks are population-invariant, so the same parameters run on every shape.
- :meth:`MultiTaskSampler.sample`: the tasks padded to the set's common sizes and
  stacked, ``[num_tasks, B, H, ...]`` (for analysis and for code that wants one array).

Both draw the same episodes for the same key. The sampler does not scale rewards or
build method-specific targets; methods do.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from hissd.data.episodes import EpisodeData
from hissd.envs.maps import STOP_ACTION, MapSpec
from hissd.envs.tokens import ObservationTokens, StateTokens, TokenLayout, episode_tokens


@struct.dataclass
class Batch:
    """``B`` episodes of each of ``N`` tasks, time-major within an episode.

    Shapes use ``N`` tasks, ``B`` episodes per task, ``H`` steps, ``K`` padded agents,
    ``E`` padded enemies, ``A = 5 + E`` padded actions. Step ``t`` holds the observation
    before action ``t``; index ``H - 1`` of the longest episode holds only its final
    observation.
    """

    tokens: ObservationTokens  # [N, B, H, K, ...]
    states: StateTokens  # [N, B, H, ...]
    avail_actions: jax.Array  # [N, B, H, K, A] bool
    actions: jax.Array  # [N, B, H, K] int32 (stop where there is no real action)
    reward: jax.Array  # [N, B, H] raw SMAX team reward
    terminated: jax.Array  # [N, B, H] bool: the battle ended after this step
    filled: jax.Array  # [N, B, H] bool: a real transition (the time-step mask)
    agent_mask: jax.Array  # [N, B, H, K] bool: filled, agent exists and is alive
    task_id: jax.Array  # [N, B] int32 index into the sampler's task list

    @property
    def num_tasks(self) -> int:
        return self.filled.shape[0]


def _task_arrays(data: EpisodeData, horizon: int) -> dict[str, jax.Array]:
    """Cut (or zero-pad, for datasets with a shorter step limit) to ``horizon`` steps."""

    def fit(x: np.ndarray) -> np.ndarray:
        x = x[:, :horizon]
        pad = [(0, 0), (0, horizon - x.shape[1])] + [(0, 0)] * (x.ndim - 2)
        return np.pad(x, pad)

    return dict(
        obs=jnp.asarray(fit(data.obs), jnp.float32),
        state=jnp.asarray(fit(data.state), jnp.float32),
        actions=jnp.asarray(fit(data.actions)[..., 0], jnp.int32),
        avail_actions=jnp.asarray(fit(data.avail_actions) > 0),
        reward=jnp.asarray(fit(data.reward)[..., 0], jnp.float32),
        terminated=jnp.asarray(fit(data.terminated)[..., 0] > 0),
        filled=jnp.asarray(fit(data.filled)[..., 0] > 0),
    )


TaskBatches = tuple[Batch, ...]
"""One :class:`Batch` per source task (``N = 1`` each), at the task's own sizes."""


class MultiTaskSampler:
    """Draws equal numbers of episodes from every task and tokenises them.

    Args:
        datasets: ``(map spec, episodes)`` per source task, in task-id order.
        max_agents, max_enemies: the task set's padding for :meth:`sample` (default: the
            largest here).
        batch_per_task: ``B``, episodes drawn from each task per call.
        horizon: at most this many steps kept per episode (default: each task's longest
            episode + 1, which loses nothing). :meth:`sample` pads every task to the
            longest of them.

    ``data`` is the pytree of device arrays to pass to the jitted ``sample`` /
    ``sample_tasks``.
    """

    def __init__(
        self,
        datasets: Sequence[tuple[MapSpec, EpisodeData]],
        batch_per_task: int,
        max_agents: int | None = None,
        max_enemies: int | None = None,
        horizon: int | None = None,
    ):
        if not datasets:
            raise ValueError("the sampler needs at least one dataset")
        self.specs = tuple(spec for spec, _ in datasets)
        self.max_agents = max_agents or max(s.num_allies for s in self.specs)
        self.max_enemies = max_enemies or max(s.num_enemies for s in self.specs)
        self.horizons = tuple(
            min(int(np.max(d.episode_length)) + 1, horizon or np.inf) for _, d in datasets
        )
        self.horizon = horizon or max(self.horizons)
        self.batch_per_task = batch_per_task
        self.layouts = tuple(
            TokenLayout.for_map(s, self.max_agents, self.max_enemies) for s in self.specs
        )
        self.native_layouts = tuple(TokenLayout.for_map(s) for s in self.specs)
        self.data = tuple(
            _task_arrays(d, h) for (_, d), h in zip(datasets, self.horizons, strict=True)
        )
        self.sizes = tuple(d.num_episodes for _, d in datasets)

    @property
    def task_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.specs)

    @property
    def signature(self) -> tuple:
        """Everything the compiled sampling program depends on besides the data values."""
        return (self.task_names, self.batch_per_task, self.horizons, self.horizon,
                self.max_agents, self.max_enemies)  # fmt: skip

    def tokenise(self, task_index: int, episodes: dict[str, jax.Array], native: bool = False):
        """Tokens and fields of ``[B, H]`` raw episodes of one task, padded to the set's
        common sizes (or, with ``native``, at the task's own sizes)."""
        layout = (self.native_layouts if native else self.layouts)[task_index]
        k = layout.num_agents
        actions = episodes["actions"]
        tokens, states, avail = episode_tokens(
            layout, episodes["obs"], episodes["state"], actions, episodes["avail_actions"]
        )
        filled = episodes["filled"]
        agent_mask = filled[..., None] & tokens.agent_alive
        real = jnp.pad(actions, ((0, 0), (0, 0), (0, layout.max_agents - k)))
        return dict(
            tokens=tokens,
            states=states,
            avail_actions=avail,
            actions=jnp.where(agent_mask, real, STOP_ACTION).astype(jnp.int32),
            reward=episodes["reward"],
            terminated=episodes["terminated"],
            filled=filled,
            agent_mask=agent_mask,
        )

    def _draw(self, data: tuple[dict[str, jax.Array], ...], key: jax.Array):
        """``(task index, [B, H_i] raw episodes)`` drawn with replacement from every task."""
        for i, (task_data, key_i) in enumerate(
            zip(data, jax.random.split(key, len(data)), strict=True)
        ):
            n = task_data["obs"].shape[0]
            idx = jax.random.randint(key_i, (self.batch_per_task,), 0, n)
            yield i, jax.tree.map(lambda a, idx=idx: a[idx], task_data)

    def _batch(self, i: int, episodes: dict[str, jax.Array], native: bool) -> dict:
        part = self.tokenise(i, episodes, native)
        part["task_id"] = jnp.full((self.batch_per_task,), i, jnp.int32)
        return part

    def sample_tasks(self, data: tuple[dict[str, jax.Array], ...], key: jax.Array) -> TaskBatches:
        """``B`` episodes of every task, one :class:`Batch` (``N = 1``) per task at the task's
        own sizes. Pure and jittable."""
        return tuple(
            Batch(**jax.tree.map(lambda x: x[None], self._batch(i, episodes, native=True)))
            for i, episodes in self._draw(data, key)
        )

    def sample(self, data: tuple[dict[str, jax.Array], ...], key: jax.Array) -> Batch:
        """The episodes :meth:`sample_tasks` draws for ``key``, padded to the set's common
        sizes and stacked ``[N, B, H, ...]``. Pure and jittable."""
        parts = []
        for i, episodes in self._draw(data, key):
            steps = [(0, 0), (0, self.horizon - episodes["obs"].shape[1])]
            episodes = {
                name: jnp.pad(a, steps + [(0, 0)] * (a.ndim - 2)) for name, a in episodes.items()
            }
            parts.append(self._batch(i, episodes, native=False))
        stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *parts)
        return Batch(**stacked)

    def sampler(self) -> Callable[[tuple, jax.Array], Batch]:
        """``jax.jit``-compiled :meth:`sample`."""
        return jax.jit(self.sample)


def example_batch(
    specs: Sequence[MapSpec], batch_per_task: int = 1, horizon: int = 2
) -> TaskBatches:
    """Zero per-task batches with the shapes of ``specs`` (to build parameter templates)."""
    datasets = []
    for spec in specs:
        n, t, k = batch_per_task, horizon, spec.num_allies
        filled = np.zeros((n, t, 1), np.int64)
        filled[:, : t - 1] = 1
        datasets.append((spec, EpisodeData(
            obs=np.zeros((n, t, k, spec.obs_size), np.float32),
            state=np.zeros((n, t, spec.state_size), np.float32),
            actions=np.full((n, t, k, 1), STOP_ACTION, np.int64),
            avail_actions=np.ones((n, t, k, spec.num_actions), np.int32),
            reward=np.zeros((n, t, 1), np.float32), terminated=np.zeros((n, t, 1), np.uint8),
            filled=filled, won=np.zeros(n, bool), episode_return=np.zeros(n, np.float32),
            episode_length=np.full(n, t - 1, np.int32),
        )))  # fmt: skip
    sampler = MultiTaskSampler(datasets, batch_per_task)
    return sampler.sample_tasks(sampler.data, jax.random.PRNGKey(0))
