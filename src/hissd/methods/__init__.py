"""Offline methods, one file each, behind one interface (:mod:`hissd.methods.base`).

``build(name, preset, overrides)`` returns a method and the trainer's config. Presets
state their cost; ``key=value`` overrides go to the trainer's config when the key is one
of its fields, to the method's config otherwise.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable

from hissd.config import ConfigError, apply_overrides
from hissd.methods.base import Method
from hissd.methods.hissd import Hissd, HissdConfig
from hissd.training import TrainConfig

METHODS: dict[str, tuple[type, type]] = {"hissd": (Hissd, HissdConfig)}

# preset -> (trainer config, method config overrides)
PRESETS: dict[str, tuple[TrainConfig, dict]] = {
    # SPEC section 5: 30000 steps of 32 trajectories per task, width 64. On 2 CPU cores at
    # 8 trajectories per task and horizon 61: ~47 s per update, 9 GB (benchmarks/hissd_update.py).
    "paper": (
        TrainConfig(updates=30_000, batch_per_task=32, eval_every=5_000, checkpoint_every=500),
        {},
    ),
    # Smaller widths and batches. Measured on 2 CPU cores, stalker-zealot expert data
    # (horizon 101): 12 s per update, 7 GB; far from the 15-minute target, see the README.
    "small": (
        TrainConfig(updates=2_000, batch_per_task=8, eval_every=500, checkpoint_every=250),
        {"dim": 32, "mlp_dim": 64, "contrastive_samples": 32},
    ),
    # For tests and smoke runs: about 0.2 s per update at test shapes.
    "tiny": (
        TrainConfig(updates=20, batch_per_task=2, eval_every=0, checkpoint_every=10,
                    eval_episodes=8),
        {"dim": 16, "mlp_dim": 32, "contrastive_samples": 8},
    ),
}

def build(
    name: str, preset: str = "small", overrides: Iterable[str] = (), **train_fields
) -> tuple[Method, TrainConfig]:
    """The method ``name`` and a trainer config from a preset plus overrides."""
    if name not in METHODS:
        raise ConfigError(f"unknown method {name!r}: expected one of {', '.join(METHODS)}")
    if preset not in PRESETS:
        raise ConfigError(f"unknown config {preset!r}: expected one of {', '.join(PRESETS)}")
    method_cls, config_cls = METHODS[name]
    train_config, method_values = PRESETS[preset]
    train_config = dataclasses.replace(train_config, **train_fields)
    train_names = {f.name for f in dataclasses.fields(TrainConfig)}
    train_overrides, method_overrides = [], []
    for item in overrides:
        (train_overrides if item.partition("=")[0].strip() in train_names
         else method_overrides).append(item)  # fmt: skip
    train_config = apply_overrides(train_config, train_overrides)
    method_config = dataclasses.replace(config_cls(), **method_values)
    method_config = apply_overrides(method_config, method_overrides)
    return method_cls(method_config), train_config


__all__ = ["METHODS", "PRESETS", "Method", "build"]
