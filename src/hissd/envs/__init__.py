"""Environments: SMAX maps and task sets, the entity-token layout, SMAX as pure functions."""

import contextlib
import os
import sys


@contextlib.contextmanager
def _silenced_stdout():
    # jaxmarl prints two lines about optional submodules when imported, below Python's
    # sys.stdout, so only a file-descriptor redirect keeps the CLI's output (and JSON) clean.
    # Its MABrax module also sets sys.stdout and sys.stderr back to the process's original
    # streams, which would take every later print away from whoever had replaced them (a
    # notebook, pytest's capture): the Python-level streams are restored as they were.
    streams = sys.stdout, sys.stderr
    sys.stdout.flush()
    saved, devnull = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)
        sys.stdout, sys.stderr = streams


with _silenced_stdout():
    import jaxmarl.environments  # noqa: F401

from hissd.envs.maps import MapSpec, UnknownMapError, get_map
from hissd.envs.smax import SmaxTask, Transition, make_task
from hissd.envs.task_sets import TASK_SETS, TaskSet, UnknownTaskSetError, get_task_set
from hissd.envs.tokens import (
    ObservationTokens,
    StateTokens,
    TokenLayout,
    observation_tokens,
    pad_avail_actions,
    state_tokens,
    tokens_to_observation,
    tokens_to_state,
)

__all__ = [
    "TASK_SETS",
    "MapSpec",
    "ObservationTokens",
    "SmaxTask",
    "StateTokens",
    "TaskSet",
    "TokenLayout",
    "Transition",
    "UnknownMapError",
    "UnknownTaskSetError",
    "get_map",
    "get_task_set",
    "make_task",
    "observation_tokens",
    "pad_avail_actions",
    "state_tokens",
    "tokens_to_observation",
    "tokens_to_state",
]
