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

:meth:`MultiTaskSampler.apply` (what the trainer's step uses) draws those same episodes
and runs an update on them cut to the smallest of a few fixed horizons (*buckets*) that
holds every drawn episode. A dataset's longest episode sets the full horizon, but most
batches are much shorter: one time-limit episode in a medium-replay set would otherwise
make every update pay for 101 steps. Padded steps are masked, so the cut changes no loss
for a method whose update treats steps causally and draws nothing per padded step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TypeVar

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from hissd.data.episodes import EpisodeData
from hissd.data.errors import LayoutMismatchError
from hissd.envs.maps import STOP_ACTION, MapSpec
from hissd.envs.smac_layout import (
    common_actions,
    common_avail,
    smac_episode_tokens,
    token_layout,
    token_widths,
)
from hissd.envs.smac_maps import SmacMapSpec, SmacTokenLayout
from hissd.envs.tokens import ObservationTokens, StateTokens, episode_tokens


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


def _task_arrays(data: EpisodeData, horizon: int, smac: bool = False) -> dict[str, jax.Array]:
    """Cut (or zero-pad, for datasets with a shorter step limit) to ``horizon`` steps; SMAC
    actions and availability in the policies' numbering (:mod:`hissd.envs.smac_layout`)."""

    def fit(x: np.ndarray) -> np.ndarray:
        # the array itself where it already has the horizon (the usual case: the sampler's
        # horizon is the longest episode + 1): np.pad would copy it, and JAX on the CPU
        # can use a contiguous NumPy buffer without copying it again
        if x.shape[1] == horizon:
            return x
        x = x[:, :horizon]
        pad = [(0, 0), (0, horizon - x.shape[1])] + [(0, 0)] * (x.ndim - 2)
        return np.pad(x, pad)

    actions, avail = fit(data.actions)[..., 0], fit(data.avail_actions) > 0
    if smac:
        actions, avail = common_actions(actions), common_avail(avail)
    return dict(
        obs=jnp.asarray(fit(data.obs), jnp.float32),
        state=jnp.asarray(fit(data.state), jnp.float32),
        actions=jnp.asarray(actions, jnp.int32),
        avail_actions=jnp.asarray(avail),
        reward=jnp.asarray(fit(data.reward)[..., 0], jnp.float32),
        terminated=jnp.asarray(fit(data.terminated)[..., 0] > 0),
        filled=jnp.asarray(fit(data.filled)[..., 0] > 0),
    )


def check_one_layout(specs: Sequence[MapSpec | SmacMapSpec]) -> None:
    """Refuse tasks whose data are in different observation layouts (SMAX and SMAC), or
    whose tokens differ in width (a marine map beside a stalker and zealot map of SMAC).

    Raises:
        LayoutMismatchError: naming the first task that differs from the first task.
    """
    first = specs[0]
    for spec in specs[1:]:
        if spec.data_layout != first.data_layout:
            raise LayoutMismatchError(
                f"<dataset of {spec.name}>", "layout",
                f"expected {first.data_layout!r} like the dataset of {first.name} (one "
                f"training run takes one observation layout), got {spec.data_layout!r}",
            )  # fmt: skip
        widths, want = token_widths(token_layout(spec)), token_widths(token_layout(first))
        if widths != want:
            raise LayoutMismatchError(
                f"<dataset of {spec.name}>", "layout",
                f"expected tokens (own, ally, enemy, state) of widths {want} like the "
                f"dataset of {first.name} (one network takes one set of widths), got {widths}",
            )  # fmt: skip


S = TypeVar("S")
R = TypeVar("R")

TaskBatches = tuple[Batch, ...]
"""One :class:`Batch` per source task (``N = 1`` each), at the task's own sizes."""

# A bucket is kept only if it saves at least this fraction of the expected per-update
# cost of running every batch at the full horizons: each bucket is one more branch of
# the compiled update (compile time and memory grow with the number of buckets).
MIN_BUCKET_GAIN = 0.05


def bucket_horizons(
    lengths: Sequence[np.ndarray],
    full: Sequence[int],
    batch_per_task: int,
    max_buckets: int,
    step_costs: Sequence[float] | None = None,
) -> tuple[tuple[int, ...], ...]:
    """Per-bucket, per-task horizons ``[bucket][task]``, ascending, the last ``full``.

    A batch runs at the smallest bucket whose horizon holds every drawn episode of every
    task. Episodes are drawn uniformly with replacement, so the chance that task ``i``'s
    ``B`` draws all fit ``h`` steps is ``F_i(h) ** B``, with ``F_i`` the fraction of its
    episodes with ``length + 1 <= h``. Candidate buckets put each task's horizon at the
    same quantile of its batch maximum; buckets are added greedily, each the candidate
    that lowers the expected cost (``sum_i step_costs[i] * h_i`` over the bucket drawn)
    most, while that saves at least :data:`MIN_BUCKET_GAIN` of the full-horizon cost.

    Args:
        lengths: each task's episode lengths.
        full: each task's full horizon (its longest episode + 1, or a shorter cap).
        step_costs: relative cost of one step of each task (default: all equal).
    """
    full_h = np.asarray(full, np.int64)
    costs = np.ones(len(full_h)) if step_costs is None else np.asarray(step_costs, float)
    steps = [np.minimum(np.asarray(n, np.int64) + 1, h)
             for n, h in zip(lengths, full_h, strict=True)]  # fmt: skip

    def fit(horizon: np.ndarray) -> float:
        # P(every draw of every task fits): the tasks are drawn independently
        return float(np.prod([np.mean(s <= h) ** batch_per_task
                              for s, h in zip(steps, horizon, strict=True)]))  # fmt: skip

    def expected_cost(buckets: list[np.ndarray]) -> float:
        chance = np.diff([0.0, *[fit(h) for h in buckets[:-1]], 1.0])
        return float(sum(p * (costs @ h) for p, h in zip(chance, buckets, strict=True)))

    # every task's horizon at the same quantile of its batch maximum, so candidates are
    # ordered task by task and any set of them is a valid ascending list of buckets
    levels = np.linspace(0.02, 0.98, 49) ** (1.0 / (len(steps) * batch_per_task))
    candidates = {
        tuple(min(int(np.quantile(s, q, method="inverted_cdf")), int(h))
              for s, h in zip(steps, full_h, strict=True))
        for q in levels
    }  # fmt: skip
    buckets = [full_h]
    full_cost = expected_cost(buckets)
    while len(buckets) < max_buckets:
        chosen = {tuple(b) for b in buckets}
        trials = [sorted([*buckets, np.asarray(c)], key=tuple) for c in candidates - chosen]
        if not trials:
            break
        best = min(trials, key=expected_cost)
        if expected_cost(buckets) - expected_cost(best) < MIN_BUCKET_GAIN * full_cost:
            break
        buckets = best
    return tuple(tuple(int(x) for x in b) for b in buckets)


class MultiTaskSampler:
    """Draws equal numbers of episodes from every task and tokenises them.

    Args:
        datasets: ``(map spec, episodes)`` per source task, in task-id order: SMAX maps
            (:class:`~hissd.envs.maps.MapSpec`) or SMAC maps
            (:class:`~hissd.envs.smac_maps.SmacMapSpec`), not both, whose tokens have
            the same widths (one network takes them all).
        max_agents, max_enemies: the task set's padding for :meth:`sample` (default: the
            largest here).
        batch_per_task: ``B``, episodes drawn from each task per call.
        horizon: at most this many steps kept per episode (default: each task's longest
            episode + 1, which loses nothing). :meth:`sample` pads every task to the
            longest of them.
        buckets: at most this many horizons per task for :meth:`apply`
            (:func:`bucket_horizons`); 1 runs every update at the full horizons.

    ``data`` is the pytree of device arrays to pass to the jitted ``sample`` /
    ``sample_tasks`` / ``apply``. ``bucket_sizes[j][i]`` is task ``i``'s horizon in
    bucket ``j``; the last bucket is ``horizons``.
    """

    def __init__(
        self,
        datasets: Sequence[tuple[MapSpec | SmacMapSpec, EpisodeData]],
        batch_per_task: int,
        max_agents: int | None = None,
        max_enemies: int | None = None,
        horizon: int | None = None,
        buckets: int = 4,
    ):
        if not datasets:
            raise ValueError("the sampler needs at least one dataset")
        self.specs = tuple(spec for spec, _ in datasets)
        check_one_layout(self.specs)
        self.max_agents = max_agents or max(s.num_allies for s in self.specs)
        self.max_enemies = max_enemies or max(s.num_enemies for s in self.specs)
        self.horizons = tuple(
            min(int(np.max(d.episode_length)) + 1, horizon or np.inf) for _, d in datasets
        )
        self.horizon = horizon or max(self.horizons)
        self.batch_per_task = batch_per_task
        self.layouts = tuple(
            token_layout(s, self.max_agents, self.max_enemies) for s in self.specs
        )
        self.native_layouts = tuple(token_layout(s) for s in self.specs)
        self.data = tuple(
            _task_arrays(d, h, isinstance(s, SmacMapSpec))
            for (s, d), h in zip(datasets, self.horizons, strict=True)
        )
        self.sizes = tuple(d.num_episodes for _, d in datasets)
        # rough per-step cost: every agent attends over every unit
        step_costs = [s.num_allies * (s.num_allies + s.num_enemies) for s in self.specs]
        self.bucket_sizes = bucket_horizons(
            [d.episode_length for _, d in datasets], self.horizons, batch_per_task,
            max(buckets, 1), step_costs,
        )  # fmt: skip

    @property
    def task_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.specs)

    @property
    def signature(self) -> tuple:
        """Everything the compiled sampling program depends on besides the data values."""
        return (self.task_names, self.batch_per_task, self.horizons, self.horizon,
                self.max_agents, self.max_enemies, self.bucket_sizes)  # fmt: skip

    def tokenise(self, task_index: int, episodes: dict[str, jax.Array], native: bool = False):
        """Tokens and fields of ``[B, H]`` raw episodes of one task, padded to the set's
        common sizes (or, with ``native``, at the task's own sizes)."""
        layout = (self.native_layouts if native else self.layouts)[task_index]
        k = layout.num_agents
        actions = episodes["actions"]
        split = smac_episode_tokens if isinstance(layout, SmacTokenLayout) else episode_tokens
        tokens, states, avail = split(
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

    def _bucket_of(self, drawn: Sequence[tuple[int, dict[str, jax.Array]]]) -> jax.Array:
        # each task's smallest bucket holding its longest drawn episode and final step;
        # the batch runs at the largest of those
        indices = []
        for i, episodes in drawn:
            steps = episodes["filled"].sum(-1).max() + 1
            horizons = jnp.asarray([b[i] for b in self.bucket_sizes])
            indices.append(jnp.sum(horizons < steps))
        return jnp.minimum(jnp.max(jnp.stack(indices)), len(self.bucket_sizes) - 1)

    def bucket(self, data: tuple[dict[str, jax.Array], ...], key: jax.Array) -> jax.Array:
        """The index into :attr:`bucket_sizes` that :meth:`apply` runs ``key``'s batch at."""
        return self._bucket_of(list(self._draw(data, key)))

    def apply(
        self,
        update: Callable[[S, TaskBatches, jax.Array], R],
        state: S,
        data: tuple[dict[str, jax.Array], ...],
        key: jax.Array,
        update_key: jax.Array,
    ) -> R:
        """``update(state, batches, update_key)`` on the episodes :meth:`sample_tasks` draws
        for ``key``, each task cut to the smallest bucket that holds the whole batch.

        One ``lax.switch`` over the buckets, one branch per bucket at its static shapes, so
        the compiled program holds as many updates as there are buckets. Only padding is
        cut: the batches are :meth:`sample_tasks`'s without their trailing all-padding
        steps. ``update``'s outputs must not depend on the horizon in shape. Pure and
        jittable; under ``vmap`` (a batched key) ``lax.switch`` runs every branch.
        """
        if len(self.bucket_sizes) == 1:
            return update(state, self.sample_tasks(data, key), update_key)
        drawn = list(self._draw(data, key))
        index = self._bucket_of(drawn)

        def branch(horizons: tuple[int, ...]):
            def run(state, episodes, update_key):
                batches = tuple(
                    Batch(**jax.tree.map(lambda x: x[None], self._batch(
                        i, {k: a[:, :h] for k, a in task.items()}, native=True)))
                    for i, (task, h) in enumerate(zip(episodes, horizons, strict=True))
                )  # fmt: skip
                return update(state, batches, update_key)

            return run

        episodes = tuple(task for _, task in drawn)
        return jax.lax.switch(
            index, [branch(h) for h in self.bucket_sizes], state, episodes, update_key
        )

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
