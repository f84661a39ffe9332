"""Shared test settings: JAX on the CPU, every program compiled in the fast mode, and one
compilation cache for the whole run.

The suite compiles SMAX for dozens of maps and runs each program only briefly, so XLA's
optimising passes cost far more time than they save (hissd.compilation: about 4x less
compile time). Numbers differ from the optimised build's in the last bits, which no
test depends on; test_training checks that the two modes agree to float precision.

Many programs are compiled more than once in a run: by both xdist workers, by the
``hissd train`` subprocesses of the sweep and demo tests (a restarted sweep run compiles
what the killed one did). JAX's persistent cache, in a directory shared by the workers
and their subprocesses of this run only, compiles each of them once.
"""

import os
import tempfile

from hissd.compilation import xla_flags

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.join(
    tempfile.gettempdir(),
    f"hissd-tests-jax-cache-{os.environ.get('PYTEST_XDIST_TESTRUNUID') or os.getpid()}",
))  # fmt: skip
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {xla_flags('fast')}".strip()


import functools
from pathlib import Path

import jax
import pytest

# JAX is already imported (above), so its config, not only the environment (which the
# subprocesses read), takes the cache settings
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs",
                  float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))


# The longest work units start first, so that the two xdist workers finish together rather
# than one idling while the other runs a long test it picked up last (measured with
# benchmarks/suite_profile.py: the tail was 45 s of a 13.8-minute run). An xdist group is
# one unit (its tests share a compilation); the files listed run many separate compiles.
# pyproject's addopts turn off xdist's own reordering (by number of tests per unit).
LONGEST_GROUPS = ("demo", "hissd-family", "hissd-updates", "skills", "ppo_learns", "sweep")
LONGEST_FILES = ("test_continuous_methods.py", "test_hissd_continuous.py", "test_sampler.py",
                 "test_training.py", "test_ppo.py", "test_collect.py")  # fmt: skip


# How many tests the whole suite holds, where this run collected it (the README's command
# names no paths; -k, -m and --deselect come later, so they do not change the count); None
# otherwise. Every xdist worker collects every test, so each sees the suite's count.
WHOLE_SUITE: dict[str, int | None] = {"tests": None}


@pytest.hookimpl(tryfirst=True)  # before the deselecting plugins' own hooks
def pytest_collection_modifyitems(config, items):
    whole = config.args_source == pytest.Config.ArgsSource.TESTPATHS
    WHOLE_SUITE["tests"] = len(items) if whole else None

    def rank(item) -> int:
        marker = item.get_closest_marker("xdist_group")
        group = marker and (marker.args[0] if marker.args else marker.kwargs.get("name"))
        if group in LONGEST_GROUPS:
            return LONGEST_GROUPS.index(group)
        if item.path.name in LONGEST_FILES:
            return len(LONGEST_GROUPS) + LONGEST_FILES.index(item.path.name)
        return len(LONGEST_GROUPS) + len(LONGEST_FILES)

    items.sort(key=rank)  # stable: the others keep their order


@functools.cache
def _random_dataset(name: str, episodes: int = 6, seed: int = 0):
    """``(spec, EpisodeData)`` of uniformly random play on ``name`` (cached per session)."""
    import jax

    from hissd.behavior.collect import episodes_to_data
    from hissd.envs import SmaxTask
    from hissd.policy import RandomPolicy
    from hissd.rollout import make_episode_rollout

    task = SmaxTask(name)
    rollout = jax.jit(make_episode_rollout(RandomPolicy(), task, episodes))
    out = jax.device_get(rollout(None, jax.random.PRNGKey(seed)))
    return task.spec, episodes_to_data(out)


@pytest.fixture(scope="session")
def random_dataset():
    return _random_dataset


def shared_data() -> Path:
    """The project's shared data (``$HISSD_SHARED_DATA``, else ``../shared/data`` beside the
    repository): the authors' ODIS sample lives there, and is not in the repository."""
    if "HISSD_SHARED_DATA" in os.environ:
        return Path(os.environ["HISSD_SHARED_DATA"])
    return Path(__file__).resolve().parents[2] / "shared" / "data"


def odis_sample(task: str = "3m", quality: str = "medium") -> Path:
    """``<shared data>/odis-sample/<task>/<quality>``, or skip the test where it is absent."""
    directory = shared_data() / "odis-sample" / task / quality
    if not (directory / "part_0.h5").is_file():
        pytest.skip(f"the ODIS sample is not at {directory}")
    return directory


# lr raised so that a handful of steps shows the loss going down; no weight decay, so that
# a parameter without gradient stays exactly as it was (the ablation tests check that)
TINY_OVERRIDES = ("lr=0.003", "weight_decay=0.0")
# methods trained in phases: the tiny training goes through all of them (ODIS: 3 updates of
# skill discovery, then skill-level conservative Q-learning)
TINY_PHASES = {"odis": ("pretrain_updates=3",)}


@functools.cache
def _tiny_training(name: str, updates: int = 12, overrides: tuple[str, ...] = ()):
    """``updates`` compiled training steps of method ``name`` at the ``tiny`` preset
    (:data:`TINY_OVERRIDES`, :data:`TINY_PHASES`, then ``overrides``) on random 3m and 4m
    play, each step with the same key.

    Returns ``(method, sampler, states, metrics)``: ``states`` holds the initial state and
    the state after each update (``updates + 1``); ``metrics`` one dict per update. Cached
    so that the tests of a method (its learning, its phases, its acting, its ablation
    terms) share one compilation: put them in one xdist group.
    """
    import jax

    from hissd.data.sampler import MultiTaskSampler
    from hissd.methods import build
    from hissd.training import compiled_programs

    sampler = MultiTaskSampler([_random_dataset("3m"), _random_dataset("4m")], 3)
    method, _ = build(name, "tiny", [*TINY_OVERRIDES, *TINY_PHASES.get(name, ()), *overrides])
    key = jax.random.PRNGKey(0)
    init, step = compiled_programs(method, sampler)
    states, metrics = [init(sampler.data, key)], []
    for i in range(updates):
        state, m = step(states[-1], sampler.data, key, i)
        states.append(state)
        metrics.append(jax.device_get(m))
    return method, sampler, tuple(states), metrics


@functools.cache
def _asymmetric_batches(batch_per_task: int = 4, seed: int = 0):
    """``(sampler, batches)``: one native-size batch (a tuple, one per task) of random 3m
    and 5m_vs_6m play, two tasks with different numbers of agents, enemies and steps."""
    import jax

    from hissd.data.sampler import MultiTaskSampler

    sampler = MultiTaskSampler([_random_dataset("3m"), _random_dataset("5m_vs_6m")],
                               batch_per_task)  # fmt: skip
    return sampler, sampler.sample_tasks(sampler.data, jax.random.PRNGKey(seed))


@functools.cache
def _tiny_hissd(**fields):
    """``(method, jitted update)`` of HiSSD at test sizes (the tiny preset's) with ``fields``
    changed; cached, so that tests of one xdist group compile each update once."""
    import jax

    from hissd.methods.hissd import Hissd, HissdConfig

    method = Hissd(HissdConfig(dim=16, mlp_dim=32, contrastive_samples=8, **fields))
    return method, jax.jit(method.update)


@functools.cache
def _tiny_hissd_first_update():
    """``(state, batches, new state, metrics)``: :func:`_tiny_hissd`'s first update on
    :func:`_asymmetric_batches`, with the key ``PRNGKey(0)`` for init and update."""
    import jax

    _, batches = _asymmetric_batches()
    method, update = _tiny_hissd()
    key = jax.random.PRNGKey(0)
    state = jax.jit(method.init)(key, batches)
    new_state, metrics = update(state, batches, key)
    return state, batches, new_state, jax.device_get(metrics)


@functools.cache
def _random_mujoco_dataset(name: str, episodes: int = 3, steps: int = 20, seed: int = 0):
    """``(spec, ContinuousEpisodeData)`` of uniformly random play on the MaMuJoCo task
    ``name`` in ``steps``-step episodes (cached per session)."""
    from hissd.mamujoco.collect import collect_mujoco_episodes
    from hissd.mamujoco.env import get_mujoco_task
    from hissd.mamujoco.policy import UniformRandomPolicy

    spec = get_mujoco_task(name)
    data = collect_mujoco_episodes(UniformRandomPolicy(), None, spec.with_episode_limit(steps),
                                   episodes=episodes, seed=seed)  # fmt: skip
    return spec, data


# --------------------------------------------------------------------- where the time goes
# HISSD_TEST_PROFILE=DIR: each worker writes DIR/<worker>.jsonl, one line per test with its
# wall seconds and the seconds JAX spent tracing, lowering and compiling in this process
# (nested traces counted once; subprocesses not seen). benchmarks/suite_profile.py runs
# the suite so and sums it up.
if os.environ.get("HISSD_TEST_PROFILE"):
    import json
    import time

    from jax._src import dispatch, monitoring

    _PHASES = {dispatch.JAXPR_TRACE_EVENT: "trace",
               dispatch.JAXPR_TO_MLIR_MODULE_EVENT: "lower",
               dispatch.BACKEND_COMPILE_EVENT: "compile"}  # fmt: skip
    _spans: dict[str, list[tuple[float, float]]] = {name: [] for name in _PHASES.values()}

    def _record(event: str, duration: float, **_: object) -> None:
        if event in _PHASES:
            end = time.perf_counter()
            _spans[_PHASES[event]].append((end - duration, end))

    monitoring.register_event_duration_secs_listener(_record)

    def _union(spans: list[tuple[float, float]]) -> float:
        total, reach = 0.0, float("-inf")
        for start, end in sorted(spans):
            if end > reach:
                total += end - max(start, reach)
                reach = end
        return total

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        for spans in _spans.values():
            spans.clear()
        started = time.perf_counter()
        yield
        record = {"test": item.nodeid, "wall": time.perf_counter() - started, "end": time.time(),
                  **{name: _union(spans) for name, spans in _spans.items()}}  # fmt: skip
        worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
        path = Path(os.environ["HISSD_TEST_PROFILE"]) / f"{worker}.jsonl"
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("a") as log:
            log.write(json.dumps(record) + "\n")


@pytest.fixture(scope="module")
def marine_hard_files(tmp_path_factory, random_dataset):
    """A data directory of random-play "expert" files of Marine-Hard's source tasks (3m,
    5m_vs_6m, 9m_vs_10m), as `hissd data collect` lays them out: for sweeps and CLI
    runs that read files."""
    from hissd.data import DatasetInfo, dataset_path, write_dataset

    root = tmp_path_factory.mktemp("data")
    for name in ("3m", "5m_vs_6m", "9m_vs_10m"):
        _, data = random_dataset(name)
        write_dataset(dataset_path(root, name, "expert"), data,
                      DatasetInfo(task=name, quality="expert", seed=0))  # fmt: skip
    return root
