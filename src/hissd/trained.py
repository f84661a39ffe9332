"""Trained policies back from their run directories: the checkpoint of any method or
variant, rebuilt from the run's own ``config.json`` and checked against it, for the
evaluator, the figures and StarCraft II (beside the run records, :mod:`hissd.runs`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax

from hissd.benchmarks import benchmark_of_layout
from hissd.config import from_dict
from hissd.data.errors import LayoutMismatchError
from hissd.errors import HissdError
from hissd.layouts import MAMUJOCO_LAYOUT, SMAC_LAYOUT, SMAX_LAYOUT
from hissd.methods import METHODS, Method, make
from hissd.runs import CONFIG, jsonable_config, load_checkpoint, read_checkpoint_record, read_json
from hissd.training import config_defaults, run_layout


def load_trained_policy(
    run_dir: str | Path, layout: str = SMAX_LAYOUT
) -> tuple[Method, Any, dict]:
    """``(method, policy parameters, config record)`` of a training run directory, the
    method rebuilt from the run's own ``config.json`` (so any method or variant loads).

    Args:
        layout: the observation layout the caller will feed the policy (SMAX's,
            :data:`~hissd.layouts.SMAC_LAYOUT` for StarCraft II, or
            :data:`~hissd.mamujoco.data.MAMUJOCO_LAYOUT` for MaMuJoCo).

    Raises:
        LayoutMismatchError: the run was trained on another layout (a SMAC policy cannot
            act in SMAX, nor a SMAX policy in StarCraft II).
    """
    record = read_run_config(run_dir, layout)
    config = from_dict(METHODS[record["method"]].config, record["method_config"])
    method = make(record["method"], config)
    batch = benchmark_of_layout(layout).example_batch(record["tasks"], layout)
    return method, load_policy_params(method, run_dir, batch), record


def read_run_config(run_dir: str | Path, layout: str = SMAX_LAYOUT) -> dict:
    """A training run's ``config.json``, checked to be of a known method and trained on
    ``layout`` (cheap: reads one file, builds nothing).

    Raises:
        LayoutMismatchError: naming the file and the field ``layout``.
        HissdError: an unreadable file or an unknown method.
    """
    path = Path(run_dir) / CONFIG
    record = read_json(path, "config of a training run")
    if record.get("method") not in METHODS:
        raise HissdError(f"{path}: field 'method' is {record.get('method')!r}, "
                         f"expected one of {', '.join(METHODS)}")  # fmt: skip
    trained_on = run_layout(record)
    if trained_on != layout:
        where = {SMAX_LAYOUT: "in SMAX (`hissd evaluate --checkpoint RUN`)",
                 SMAC_LAYOUT: "on StarCraft II (`hissd evaluate --env smac --checkpoint RUN`)",
                 MAMUJOCO_LAYOUT: "on MaMuJoCo (`hissd evaluate --checkpoint RUN`)"}
        raise LayoutMismatchError(
            path, "layout", f"expected {layout!r}, got {trained_on!r}: the policy was "
            f"trained on other observations; evaluate it {where.get(trained_on, 'elsewhere')}",
        )  # fmt: skip
    return record


def load_policy_params(method: Method, run_dir: str | Path, example_batch: Any) -> Any:
    """The policy parameters of a run's checkpoint (config checked against the method)."""
    run_dir = Path(run_dir)
    template = jax.eval_shape(method.init, jax.random.PRNGKey(0), example_batch)
    meta = read_checkpoint_record(run_dir)
    expected = {"method": method.name, "method_config": jsonable_config(method.config),
                "train_config": meta.get("train_config")}  # fmt: skip
    state, _ = load_checkpoint(run_dir, template, expected, config_defaults(method))
    return method.policy_params(state)
