"""A diverging run stops at its first non-finite value, for every trainer: the offline
methods (:mod:`hissd.training`), the PPO/MAT and MAPPO behaviour learners and SAC.

The check runs where the numbers are: inside the compiled step for the offline trainer
(:func:`watch_finite`, every update), on the metrics each compiled call returns and on
the parameters (:func:`tree_is_finite`) for the behaviour learners. The first NaN or
infinity ends the run before anything else is written (a log line, a checkpoint, an
evaluation episode): :func:`stop_run` records why in the run's ``stopped.json``
(:data:`hissd.runs.STOPPED`) and raises :class:`~hissd.errors.NonFiniteError`, one line
naming the run, the update, the term and the last finite checkpoint, which is kept. No
``summary.json`` is written, a sweep records the run as failed with that line, a report
lists it under its tables, and ``--resume`` refuses it (:func:`refuse_stopped`): the same
state and batches would stop at the same update again.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, NoReturn

import jax
import jax.numpy as jnp
import numpy as np

from hissd.errors import NonFiniteError
from hissd.io import write_json
from hissd.runs import STOPPED, read_json

STATE_TERM = "the training state (parameters or optimiser)"


def first_nonfinite(state: Any, metrics: Mapping[str, jax.Array]) -> jax.Array:
    """On the device: ``-1`` where every metric and every floating value of ``state`` is
    finite; else the index of the first non-finite metric in sorted name order, or
    ``len(metrics)`` where only the state is."""
    flags = [~jnp.all(jnp.isfinite(metrics[name])) for name in sorted(metrics)]
    flags.append(~tree_all_finite(state))
    flags = jnp.stack(flags)
    return jnp.where(flags.any(), jnp.argmax(flags), -1).astype(jnp.int32)


def tree_all_finite(tree: Any) -> jax.Array:
    """Whether every floating leaf of ``tree`` is finite (traceable; integers count as
    finite)."""
    leaves = [x for x in jax.tree.leaves(tree) if jnp.issubdtype(jnp.result_type(x), jnp.inexact)]
    if not leaves:
        return jnp.ones((), bool)
    return jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]).all()


tree_is_finite = jax.jit(tree_all_finite)  # for the learners' host loops


def term_name(names: list[str], index: int) -> str:
    """What :func:`first_nonfinite`'s ``index`` names among sorted metric ``names``."""
    return names[index] if index < len(names) else STATE_TERM


def watch_finite(step: Any) -> Any:
    """``step(state, data, key, i)`` that also carries ``watch = [update, term]``:
    ``[-1, -1]`` until the first update whose metrics or state hold a NaN or an infinity,
    then that update's index and :func:`first_nonfinite`'s term, kept. Checked in every
    update inside the compiled program; the host reads it only where it would write."""

    def watched(state, data, key, i, watch):
        state, metrics = step(state, data, key, i)
        bad = first_nonfinite(state, metrics)
        seen = jnp.stack([jnp.asarray(i, jnp.int32), bad])
        return state, metrics, jnp.where((watch[0] < 0) & (bad >= 0), seen, watch)

    return watched


def first_nonfinite_row(metrics: Mapping[str, np.ndarray]) -> tuple[int, str] | None:
    """``(row, metric)`` of the first non-finite value in per-update metric arrays (the
    learners' ``[updates]`` rows, on the host), or ``None``."""
    names = sorted(metrics)
    if not names:
        return None
    rows = np.stack([~np.isfinite(np.asarray(metrics[n], np.float64)).reshape(-1)
                     for n in names], axis=1)  # fmt: skip
    bad = np.flatnonzero(rows.any(axis=1))
    if not len(bad):
        return None
    row = int(bad[0])
    return row, names[int(np.argmax(rows[row]))]


def stop_run(run_dir: str | Path, who: str, update: int, term: str,
             checkpoint: str | None) -> NoReturn:  # fmt: skip
    """Record why run ``run_dir`` stops (``stopped.json``) and raise its one line:
    ``who`` (the method or learner) stopped at ``update`` (1-based) because ``term`` is
    not finite; ``checkpoint`` says which finite one is kept (``None``: none yet)."""
    run_dir = Path(run_dir)
    kept = (f"the last finite checkpoint, {checkpoint}, is kept" if checkpoint is not None
            else "no checkpoint had been written")  # fmt: skip
    message = (f"{run_dir}: {who} stopped at update {update}: {term} is not finite (NaN or "
               f"infinite); {kept}")  # fmt: skip
    write_json(run_dir / STOPPED, {"reason": "non-finite", "method": who, "update": update,
                                   "term": term, "checkpoint": checkpoint,
                                   "message": message})  # fmt: skip
    raise NonFiniteError(message)


def refuse_stopped(run_dir: str | Path) -> None:
    """A run that stopped at a non-finite value would stop there again when resumed (the
    same state, the same batches): refused with its own line."""
    path = Path(run_dir) / STOPPED
    if path.exists():
        record = read_json(path, "record of a stopped run")
        raise NonFiniteError(f"{path}: {record.get('message', 'the run stopped')}; resuming "
                             "would stop there again: start it over (without --resume) or "
                             "change its config")  # fmt: skip
