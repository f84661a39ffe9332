"""Offline methods, one file each, behind one interface (:mod:`hissd.methods.base`).

``build(name, preset, overrides)`` returns a method and the trainer's config. Presets
state their cost; ``key=value`` overrides go to the trainer's config when the key is one
of its fields, to the method's config otherwise.

A method trains on the task sets of one benchmark (its class's ``benchmark``, the
:attr:`hissd.envs.task_sets.TaskSet.benchmark` of the sets it takes): the SMAX methods
(entity transformers, discrete actions) on ``smax`` sets, the MaMuJoCo methods (per-agent
MLPs, continuous actions: ``bc``, ``td3-bc``, ``iql``, ``odis-mujoco``, ``hissd-mujoco``) on
``mamujoco`` sets. Each benchmark has its own presets (:data:`PRESETS`,
:data:`MUJOCO_PRESETS`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass, field

from hissd.config import ConfigError, apply_overrides
from hissd.envs.task_sets import TASK_SETS
from hissd.methods.base import Method
from hissd.methods.bc import BcConfig, BehaviourCloning
from hissd.methods.bc_mujoco import ContinuousBcConfig, ContinuousBehaviourCloning
from hissd.methods.hissd import Hissd, HissdConfig
from hissd.methods.hissd_mujoco import HissdMujoco, HissdMujocoConfig
from hissd.methods.iql import Iql, IqlConfig
from hissd.methods.odis import Odis, OdisConfig
from hissd.methods.odis_mujoco import OdisContinuous, OdisContinuousConfig
from hissd.methods.td3bc import Td3Bc, Td3BcConfig
from hissd.methods.updet_m import UpdetConfig, UpdetM
from hissd.runs import jsonable_config
from hissd.train_config import TrainConfig


@dataclass(frozen=True)
class MethodEntry:
    """A registered method or variant and the facts the trainer, sweeps and reports need."""

    method: type
    config: type
    variant: dict = field(default_factory=dict)  # the variant's config values
    # A run's wall time relative to BC-t's at the same preset; sweeps start each seed's
    # costliest runs first so that the last lane does not finish long after the others. Measured on
    # whole `small` runs on the Marine-Hard expert data (evaluations included), each
    # pinned to one core beside another run: BC-t 7.2-9.2 min, UPDeT-m 5.6-8.7, ODIS
    # 14-20, HiSSD 34-44, the ablations that keep the planner 28-40, w/o planning 19-27
    # (results/small-*-marine-hard-expert/*/summary.json, wall_s).
    relative_cost: float = 1.0
    # Reports compare every method with the present baseline of the lowest rank.
    baseline_rank: int | None = None
    # An ablation of HiSSD: its name in the paper's Table 3, and what it removes (the
    # report's ablation table)
    ablation: str | None = None
    removes: str = ""
    # the full method an ablation is compared with, run by run (the report's ablation table)
    ablation_of: str | None = None
    title: str = ""  # its name in a report's prose and headers (default: the registry name)

    @property
    def benchmark(self) -> str:
        """The benchmark whose task sets it trains on (the method class declares it)."""
        return self.method.benchmark


METHODS: dict[str, MethodEntry] = {
    "hissd": MethodEntry(Hissd, HissdConfig, relative_cost=4.8, title="HiSSD"),
    # the ablations of the paper's section 6.3 (Table 3)
    "hissd-no-planning": MethodEntry(
        Hissd, HissdConfig, {"planning": False}, 3.2, ablation="w/o planning",
        ablation_of="hissd",
        removes="the planner's objective (Eq. 6): the controller learns alone"),
    "hissd-no-prediction": MethodEntry(
        Hissd, HissdConfig, {"state_prediction": False}, 4.8, ablation="w/o prediction",
        ablation_of="hissd",
        removes="the state-prediction term of Eq. 6 (local information kept)"),
    "hissd-half-negative": MethodEntry(
        Hissd, HissdConfig, {"negative_fraction": 0.5}, 4.8, ablation="half-negative",
        ablation_of="hissd",
        removes="a random half of each other task's InfoNCE negatives (Eq. 8)"),
    "hissd-l2-loss": MethodEntry(
        Hissd, HissdConfig, {"contrastive": "l2"}, 4.8, ablation="L2-loss",
        ablation_of="hissd",
        removes="the negatives: Eq. 8 becomes BYOL's l2 loss with a predictor"),
    "hissd-no-specific": MethodEntry(
        Hissd, HissdConfig, {"task_specific": False}, 4.8, ablation="w/o specific",
        ablation_of="hissd",
        removes="the task-specific skill and its contrastive term"),
    "bc-t": MethodEntry(BehaviourCloning, BcConfig, baseline_rank=0),
    "bc-r": MethodEntry(BehaviourCloning, BcConfig, {"return_conditioned": True},
                        baseline_rank=1),
    "updet-m": MethodEntry(UpdetM, UpdetConfig, relative_cost=0.9),
    "odis": MethodEntry(Odis, OdisConfig, relative_cost=2.2),
    # the paper's MAMuJoCo baselines (continuous actions, the halfcheetah set); costs are
    # relative to this BC's, per update at the small preset (BC 7.4 ms, TD3-BC 26 ms, IQL
    # 36 ms, ODIS 20 ms in one run, benchmarks/results/mamujoco_update.md)
    "bc": MethodEntry(ContinuousBehaviourCloning, ContinuousBcConfig, baseline_rank=0),
    "td3-bc": MethodEntry(Td3Bc, Td3BcConfig, relative_cost=3.5),
    "iql": MethodEntry(Iql, IqlConfig, relative_cost=4.9),
    # ODIS on MaMuJoCo ("odis" is the SMAX one's name); its two phases cost the same
    "odis-mujoco": MethodEntry(OdisContinuous, OdisContinuousConfig, relative_cost=2.8),
    # HiSSD on MaMuJoCo (hissd.methods.hissd_mujoco; "hissd" is the SMAX method's
    # name): about 20x this BC's update time at the small preset, measured in one process
    # (benchmarks/results/hissd_mujoco_update.md)
    "hissd-mujoco": MethodEntry(HissdMujoco, HissdMujocoConfig, relative_cost=20.0),
}


def ablation_reference(methods: Iterable[str]) -> str | None:
    """The full method the ablations among ``methods`` remove parts of (HiSSD), if it is
    among them too."""
    methods = list(methods)
    full = {METHODS[m].ablation_of for m in methods if m in METHODS and METHODS[m].ablation_of}
    if len(full) > 1:
        raise ConfigError(f"ablations of {', '.join(sorted(full))} in one report group: "
                          "report them apart")  # fmt: skip
    return next((m for m in full if m in methods), None)


def report_baseline(methods: Iterable[str]) -> str | None:
    """The baseline a report compares the other methods with (BC-t, else BC-r), if any."""
    ranked = [(METHODS[m].baseline_rank, m) for m in methods
              if m in METHODS and METHODS[m].baseline_rank is not None]  # fmt: skip
    return min(ranked)[1] if ranked else None


def recorded_defaults(name: str) -> dict[str, dict]:
    """What a run record of method ``name`` means by a field it lacks (written before the
    field existed): ``{"method_config": ..., "train_config": ...}`` as JSON, the method's
    defaults with its variant's values (empty for a method not registered here)."""
    entry = METHODS.get(name)
    method = jsonable_config(entry.config(**entry.variant)) if entry is not None else {}
    return {"method_config": method, "train_config": jsonable_config(TrainConfig())}


# preset -> (trainer config, method config values; a method takes those it has).
# ODIS's skill discovery (pretrain_updates) is 30% of the updates, as in the authors'
# config (hissd.methods.odis); the paper preset keeps OdisConfig's 9000 of 30000.
PRESETS: dict[str, tuple[TrainConfig, dict]] = {
    # The paper's (docs/design.md section 5): 30000 steps of 32 trajectories per task, width
    # 64, lr 1e-4. HiSSD on 2
    # CPU cores at the reference shapes (Marine-Hard, T = 61/71/141): 37.8 s per update,
    # 4.7 GB peak RSS (benchmarks/results/hissd_update.md), i.e. ~13 days for 30000 updates.
    "paper": (
        TrainConfig(updates=30_000, batch_per_task=32, eval_every=5_000, checkpoint_every=500),
        {"microbatches": 16},
    ),
    # Width 32, 8 trajectories per task, 600 updates (2 % of the paper's) at lr 1e-3 (few
    # updates need a larger step). On the Marine-Hard expert data, a run pinned to one core
    # beside another run, evaluations of the 12 tasks included: HiSSD 34-44 min (0.23-0.32
    # updates/s; ~4 min of compilation at its first evaluation), ODIS 14-20 min, BC-t
    # 7-9 min; peak 6-9.5 GB for a HiSSD-family run. On Stalker-Zealot (episodes 3-4x
    # longer) HiSSD takes 6-10 s per update, 53-100 min a run.
    "small": (
        TrainConfig(updates=600, batch_per_task=8, eval_every=200, checkpoint_every=100),
        {"dim": 32, "mlp_dim": 64, "contrastive_samples": 32, "pretrain_updates": 180,
         "lr": 1e-3},
    ),
    # `hissd demo`: the small preset for 300 updates, evaluated every 100. HiSSD pinned to
    # one core beside BC-t on the other, on the independent family's expert data: 1.35 s
    # per update once compiled, its run 10.4 min with compilation and three evaluations of
    # the 12 tasks (the whole demo 11.2 min; on the shared family's longer episodes 0.25
    # updates/s and 31 min, docs/demo.md).
    "demo": (
        TrainConfig(updates=300, batch_per_task=8, eval_every=100, checkpoint_every=50),
        {"dim": 32, "mlp_dim": 64, "contrastive_samples": 32, "pretrain_updates": 90,
         "lr": 1e-3},
    ),
    # For tests and smoke runs: compile-bound, so compiled fast (hissd.compilation); about
    # 0.2 s per update at test shapes (HiSSD, 3m and 4m, 30 steps, one core; ~21 s to compile).
    "tiny": (
        TrainConfig(updates=20, batch_per_task=2, eval_every=0, checkpoint_every=10,
                    eval_episodes=8, compile="fast"),
        {"dim": 16, "mlp_dim": 32, "contrastive_samples": 8, "pretrain_updates": 100},
    ),
}

# (preset, task set) -> method config values that differ on that task set: the paper's
# appendix uses weight decay 1e-3 on stalker-zealot, 1e-4 (the default) elsewhere. At the
# small preset HiSSD's gradient is accumulated over 4 micro-batches on stalker-zealot (the
# same gradient, so the same setting in reports, hissd.runs.COMPUTE_ONLY): its horizons are
# 101 steps, and on one core beside another run an update took 4.9-5.6 s against 7.3-11.0
# s in one piece, peak RSS 10.8 GB against 12.3 (benchmarks/results/hissd_update.md)
PER_TASK_SET: dict[tuple[str, str], dict] = {
    ("paper", "stalker-zealot"): {"weight_decay": 1e-3},
    ("small", "stalker-zealot"): {"microbatches": 4},
}


# data format -> method config values that differ on it: SMAC's rewards are already on
# the scale the paper's temperatures were set for (a won episode returns 20; SMAX's ~2 are
# multiplied by 10, docs/design.md section 2)
PER_DATA_FORMAT: dict[str, dict] = {
    "pymarl": {"reward_scale": 1.0},
}


# MaMuJoCo (continuous actions) presets: (trainer config, method config values). Batches are
# transitions per task (TransitionSampler), read from the paper's "batch 128".
# The paper's MAMuJoCo values (its appendix table) and where they apply here: hidden 256,
# lr 5e-4, batch 128 and 1e6 steps to every method; gamma 0.99 to TD3-BC, IQL, ODIS and
# HiSSD, target rate 0.005 to TD3-BC, IQL and HiSSD (ODIS copies its target every 80
# updates, its authors' choice). eps 0.9, alpha 10 (the planner's temperature, Eq. 6) and
# beta 2.0 (the contrastive weight, Eq. 9) are HiSSD's alone: they are hissd-mujoco's
# config defaults, not values here, since IQL's expectile (0.7 with inverse temperature
# 3.0, its authors' locomotion setting) and TD3-BC's alpha (2.5) share the names.
# Costs per update on one core of this 2-core CPU, shared with background jobs whose load
# changes the rates by 2x (benchmarks/mamujoco_update.py; the files of its last runs,
# benchmarks/results/mamujoco_update*.md, at load average 5-6; an earlier run at load 4
# measured about half: small BC 3.2 ms, TD3-BC 11 ms, IQL 15 ms; paper 18, 89, 131 ms;
# HiSSD's beside the baselines in one process, benchmarks/results/hissd_mujoco_update.md).
MUJOCO_PRESETS: dict[str, tuple[TrainConfig, dict]] = {
    # The paper's: BC 21 ms, TD3-BC 155 ms, IQL 296 ms, ODIS 144 ms per update, i.e. 6 h,
    # 43 h, 82 h and 40 h for the 1e6 updates (5 tasks x 128 x 6 agents = 3840 rows per
    # MLP call); HiSSD 0.68 s per update (23x BC's in the same process), 8 days: a run
    # of this preset wants a GPU
    "paper": (
        TrainConfig(task_set="halfcheetah", updates=1_000_000, batch_per_task=128,
                    eval_every=100_000, checkpoint_every=10_000, log_every=1_000),
        {"hidden": (256, 256), "lr": 5e-4, "gamma": 0.99, "target_rate": 0.005,
         "pretrain_updates": 300_000},
    ),
    # The four baselines x 3 seeds in about an hour on 2 cores (one run per core): width
    # 128, 64 transitions per task, 20000 updates (ODIS: 6000 of discovery). BC 7.4 ms,
    # TD3-BC 26 ms, IQL 36 ms, ODIS 20 ms per update at load 5-6 (3.2, 11, 15 ms at load
    # 4), plus compilation and four evaluations of 7 tasks x 32 episodes x 1000 steps. A
    # whole run through `hissd sweep` on one core, expert data: BC 2.5-2.7 min, TD3-BC
    # 5.5-5.8 min, IQL 6.8-7.5 min, ODIS 9.1 min. HiSSD (the same updates, batch and
    # width) is not in that hour: 82 ms per update, 20.6x BC's in the same process at
    # load 5.4 (was 94 ms, 23.5x, before its update ran on flat rows;
    # benchmarks/results/hissd_mujoco_update.md): ~30 minutes of updates a run
    "small": (
        TrainConfig(task_set="halfcheetah", updates=20_000, batch_per_task=64,
                    eval_every=5_000, checkpoint_every=5_000, log_every=100),
        {"hidden": (128, 128), "lr": 5e-4, "pretrain_updates": 6_000},
    ),
    # The small preset's sizes for 10x its updates (200,000; still 20 % of the paper's
    # 1e6): does offline RL pass its data with a longer budget (issue 38)? Ten
    # evaluations; ODIS's discovery scaled with the budget (30 %, as its authors' config).
    # Per run on one core, from the small preset's rates: BC ~25 min, TD3-BC ~1.5 h, IQL
    # ~2 h, ODIS ~1.2 h, HiSSD 10x its small run.
    "long": (
        TrainConfig(task_set="halfcheetah", updates=200_000, batch_per_task=64,
                    eval_every=20_000, checkpoint_every=10_000, log_every=500),
        {"hidden": (128, 128), "lr": 5e-4, "pretrain_updates": 60_000},
    ),
    # tests and smoke runs: a few seconds of updates, short evaluations (ODIS: discovery
    # only, as SMAX's tiny preset)
    "tiny": (
        TrainConfig(task_set="halfcheetah", updates=20, batch_per_task=16, eval_every=0,
                    checkpoint_every=10, eval_episodes=4, compile="fast"),
        {"hidden": (32, 32), "lr": 1e-3, "pretrain_updates": 100},
    ),
}  # fmt: skip

PRESETS_BY_BENCHMARK: dict[str, dict[str, tuple[TrainConfig, dict]]] = {
    "smax": PRESETS, "mamujoco": MUJOCO_PRESETS,
}


def build(
    name: str, preset: str = "small", overrides: Iterable[str] = (), **train_fields
) -> tuple[Method, TrainConfig]:
    """The method ``name`` and a trainer config from a preset of the method's benchmark
    (:data:`PRESETS_BY_BENCHMARK`, with its values for the task set and the data format of the
    trainer's config, :data:`PER_TASK_SET` and :data:`PER_DATA_FORMAT`) plus overrides,
    which win. A method and a task set of different benchmarks are refused."""
    if name not in METHODS:
        raise ConfigError(f"unknown method {name!r}: expected one of {', '.join(METHODS)}")
    entry = METHODS[name]
    presets = PRESETS_BY_BENCHMARK[entry.benchmark]
    if preset not in presets:
        raise ConfigError(f"unknown config {preset!r} for the {entry.benchmark} method "
                          f"{name!r}: expected one of {', '.join(presets)}")  # fmt: skip
    config_cls, variant = entry.config, entry.variant
    train_config, preset_values = presets[preset]
    fields = {f.name for f in dataclasses.fields(config_cls)}
    train_config = dataclasses.replace(train_config, **train_fields)
    train_names = {f.name for f in dataclasses.fields(TrainConfig)}
    train_overrides, method_overrides = [], []
    for item in overrides:
        (train_overrides if item.partition("=")[0].strip() in train_names
         else method_overrides).append(item)  # fmt: skip
    train_config = apply_overrides(train_config, train_overrides)
    check_benchmark(name, train_config.task_set)
    # presets size every method alike; a method takes the sizes it has
    preset_values = (preset_values | PER_TASK_SET.get((preset, train_config.task_set), {})
                     | PER_DATA_FORMAT.get(train_config.data_format, {}))  # fmt: skip
    method_values = {k: v for k, v in preset_values.items() if k in fields} | variant
    method_config = dataclasses.replace(config_cls(), **method_values)
    method_config = apply_overrides(method_config, method_overrides)
    return make(name, method_config), train_config


def check_benchmark(name: str, task_set: str) -> None:
    """Refuse a method on a task set of another benchmark (a SMAX method on
    ``halfcheetah``, a MaMuJoCo method on a SMAX set); unknown task-set names are left to
    the loaders.

    Raises:
        ConfigError: naming the methods of the task set's benchmark.
    """
    entry, spec = METHODS[name], TASK_SETS.get(task_set)
    if spec is not None and spec.benchmark != entry.benchmark:
        fitting = methods_of(spec.benchmark)
        raise ConfigError(f"method {name!r} trains on {entry.benchmark} task sets, but "
                          f"{task_set!r} holds {spec.benchmark} tasks: expected one of "
                          f"{', '.join(fitting)}")  # fmt: skip


def methods_of(benchmark: str) -> list[str]:
    """The registered methods that train on ``benchmark``'s task sets, in registry order."""
    return [m for m, e in METHODS.items() if e.benchmark == benchmark]


def make(name: str, config) -> Method:
    """The method registered as ``name`` with a full config (e.g. read from a run)."""
    if name not in METHODS:
        raise ConfigError(f"unknown method {name!r}: expected one of {', '.join(METHODS)}")
    method = METHODS[name].method(config)
    method.name = name  # variants share a class; runs and reports use the registry name
    return method


__all__ = [
    "METHODS",
    "MUJOCO_PRESETS",
    "PRESETS",
    "PRESETS_BY_BENCHMARK",
    "Method",
    "MethodEntry",
    "ablation_reference",
    "build",
    "check_benchmark",
    "make",
    "methods_of",
    "recorded_defaults",
    "report_baseline",
]
