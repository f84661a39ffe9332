"""Environments: SMAX maps and task sets, the entity-token layout, SMAX as pure functions."""

import importlib
import importlib.util
import sys
import types


def _import_smax() -> None:
    """Import ``jaxmarl.environments.smax`` without the rest of jaxmarl.

    ``import jaxmarl`` imports every environment it ships (MPE, STORM, Overcooked, Hanabi,
    MABrax, ...): 4.2 s of a process's start on this project's 2-core CPU, against 0.3 s
    for SMAX's own modules, and a cost every ``hissd`` command and every subprocess of a
    sweep pays. It also prints to the process's stdout and sets ``sys.stdout`` and
    ``sys.stderr`` back to the original streams (MABrax), which takes output away from a
    notebook or pytest. SMAX needs only ``jaxmarl.environments.{multi_agent_env, spaces,
    smax}``, so its two parent packages stand in as empty packages (their real search
    paths, their ``__init__`` not run) while SMAX is imported, and are taken out of
    ``sys.modules`` afterwards: a later ``import jaxmarl`` (a user's, or ``jaxmarl.make``)
    runs jaxmarl's own ``__init__`` then, and finds the SMAX modules already imported.
    Where jaxmarl is already imported, it is used as it is.
    """
    if "jaxmarl.environments.smax" in sys.modules:
        return
    if "jaxmarl" in sys.modules:
        importlib.import_module("jaxmarl.environments.smax")
        return
    spec = importlib.util.find_spec("jaxmarl")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("hissd needs jaxmarl (SMAX): pip install jaxmarl")
    stand_ins = {}
    for name, path in (("jaxmarl", list(spec.submodule_search_locations)),
                       ("jaxmarl.environments",
                        [p + "/environments" for p in spec.submodule_search_locations])):
        package = types.ModuleType(name)
        package.__path__ = path
        package.__package__ = name
        stand_ins[name] = sys.modules[name] = package
    try:
        importlib.import_module("jaxmarl.environments.smax")
    finally:
        for name, package in stand_ins.items():
            if sys.modules.get(name) is package:
                del sys.modules[name]


_import_smax()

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
