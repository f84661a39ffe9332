"""The files of the behaviour learners' checkpoints (PPO and MAT in
:mod:`hissd.behavior.ppo_checkpoints`, episode-batch MAPPO in
:mod:`hissd.behavior.mappo_checkpoints`, SAC in :mod:`hissd.mamujoco.sac_checkpoints`):
a parameter tree as msgpack (``ckpt_<n>.msgpack``, no code runs to read it) beside its
JSON record (``ckpt_<n>.json``: format, learner config, evaluation). Each learner decides
what goes in the tree and the record; writing, reading and checking them is here, once.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jax
import numpy as np
from flax import serialization

from hissd.errors import HissdError
from hissd.io import atomic_write_bytes, write_json


def write_params_checkpoint(path: Path, params: Any, record: dict) -> Path:
    """``params`` (a tree of arrays, fetched from the device) to ``path`` and ``record`` to
    the ``.json`` beside it, each written whole or not at all."""
    tree = serialization.to_state_dict(jax.device_get(params))
    atomic_write_bytes(path, serialization.msgpack_serialize(tree))
    write_json(path.with_suffix(".json"), record)
    return path


def read_checkpoint_record(path: str | Path, expected_format: str | None = None) -> dict:
    """The JSON record beside checkpoint ``path`` (the ``.msgpack`` or the ``.json``);
    with ``expected_format``, one of another learner or version is refused by name."""
    record_path = Path(path).with_suffix(".json")
    try:
        record = json.loads(record_path.read_text())
    except (OSError, ValueError) as e:
        raise HissdError(f"{record_path}: cannot read checkpoint metadata ({e})") from None
    if expected_format is not None and record.get("format") != expected_format:
        raise HissdError(f"{record_path}: field 'format' is {record.get('format')!r}, expected "
                         f"{expected_format!r}")  # fmt: skip
    return record


def read_params_tree(path: str | Path, what: str = "checkpoint") -> Any:
    """The raw tree of a checkpoint's msgpack (nested dicts of arrays), e.g. to see which
    parts it holds before choosing a template."""
    path = Path(path)
    try:
        return serialization.msgpack_restore(path.read_bytes())
    except (OSError, ValueError) as e:
        raise HissdError(f"{path}: cannot read the {what} ({e})") from None


def restore_params(path: str | Path, template: Any, what: str = "checkpoint",
                   raw: Any = None, field: str | None = None) -> Any:  # fmt: skip
    """The parameters of checkpoint ``path`` shaped as ``template`` (arrays or shape
    structs), ``raw`` being its tree where already read. A file of another network (a
    missing part, another shape) is refused with the part (``field``) and the shapes."""
    path = Path(path)
    raw = read_params_tree(path, what) if raw is None else raw
    part = f"field {field!r}" if field else "a parameter"
    try:
        restored = serialization.from_state_dict(template, raw)
    except (KeyError, ValueError, TypeError) as e:
        raise HissdError(f"{path}: {part} of the {what} does not match the network "
                         f"({e})") from None  # fmt: skip
    for got, want in zip(jax.tree.leaves(restored), jax.tree.leaves(template), strict=True):
        if np.shape(got) != np.shape(want):
            raise HissdError(f"{path}: {part} has shape {np.shape(got)}, expected "
                             f"{np.shape(want)} (checkpoint of another network size?)")  # fmt: skip
    return restored
