"""SMAX maps by name: the built-in scenarios and any SMAC-style size built on demand.

A :class:`MapSpec` is the static description of one map (unit types of both teams) and
the sizes every other module derives from it: observation, state and action sizes. It
does not construct an environment; :mod:`hissd.envs.smax` does that.

Accepted names (besides SMAX's built-in maps, which keep their own definitions):

- ``Nm``            N marines against N marines            (``12m``)
- ``Nm_vs_Mm``      N marines against M marines            (``13m_vs_15m``)
- ``XsYz``          X stalkers + Y zealots, mirrored       (``2s4z``)
- ``XsYz_vs_AsBz``  X stalkers + Y zealots against A + B   (``3s5z_vs_3s6z``)
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cache
from typing import ClassVar

import numpy as np
from jaxmarl.environments.smax.smax_env import MAP_NAME_TO_SCENARIO

from hissd.errors import HissdError
from hissd.layouts import SMAX_LAYOUT

# SMAX unit type ids (jaxmarl.environments.smax.SMAX.unit_type_names).
MARINE, STALKER, ZEALOT = 0, 2, 3
UNIT_TYPE_NAMES = ("marine", "marauder", "stalker", "zealot", "zergling", "hydralisk")
NUM_UNIT_TYPES = len(UNIT_TYPE_NAMES)

# SMAX feature layout (jaxmarl 0.2.x, observation_type="unit_list").
UNIT_FEATURES = 7 + NUM_UNIT_TYPES  # health, rel x, rel y, move x, move y, target, cooldown
OWN_FEATURES = 4 + NUM_UNIT_TYPES  # health, x, y, cooldown
STATE_UNIT_FEATURES = 4 + NUM_UNIT_TYPES  # health, x, y, cooldown (+ team and type at the end)
NUM_MOVE_ACTIONS = 4
STOP_ACTION = 4
NUM_NON_ATTACK_ACTIONS = 5  # 4 moves + stop; attack enemy k is action 5 + k
DEFAULT_EPISODE_LIMIT = 100

ACCEPTED_FORMS = "Nm, Nm_vs_Mm, XsYz, XsYz_vs_AsBz (N, M, X, Y, A, B positive integers)"


class UnknownMapError(HissdError):
    """A map name that is neither a SMAX built-in nor of an accepted form."""


@dataclass(frozen=True)
class MapSpec:
    """Static description of a SMAX map: which units fight on each side.

    Attributes:
        name: the map name, e.g. ``"5m_vs_6m"``.
        ally_types: SMAX unit type id of each controlled unit, in unit order.
        enemy_types: SMAX unit type id of each enemy unit, in unit order.
        builtin: whether the scenario comes from SMAX's own map table.
    """

    name: str
    ally_types: tuple[int, ...]
    enemy_types: tuple[int, ...]
    builtin: bool = False

    data_layout: ClassVar[str] = SMAX_LAYOUT  # the observation layout of this map's data

    @property
    def num_allies(self) -> int:
        return len(self.ally_types)

    @property
    def num_enemies(self) -> int:
        return len(self.enemy_types)

    @property
    def obs_size(self) -> int:
        return UNIT_FEATURES * (self.num_allies - 1 + self.num_enemies) + OWN_FEATURES

    @property
    def state_size(self) -> int:
        return (STATE_UNIT_FEATURES + 2) * (self.num_allies + self.num_enemies)

    @property
    def num_actions(self) -> int:
        return NUM_NON_ATTACK_ACTIONS + self.num_enemies

    @property
    def unit_types(self) -> tuple[int, ...]:
        return self.ally_types + self.enemy_types


_MARINES = re.compile(r"(\d+)m")
_MARINES_VS = re.compile(r"(\d+)m_vs_(\d+)m")
_STALKER_ZEALOT = re.compile(r"(\d+)s(\d+)z")
_STALKER_ZEALOT_VS = re.compile(r"(\d+)s(\d+)z_vs_(\d+)s(\d+)z")


def _stalkers_zealots(stalkers: int, zealots: int) -> tuple[int, ...]:
    # SMAX's own 2s3z and 3s5z list stalkers first; custom maps follow that order.
    return (STALKER,) * stalkers + (ZEALOT,) * zealots


def _parse(name: str) -> tuple[tuple[int, ...], tuple[int, ...]] | None:
    if m := _MARINES.fullmatch(name):
        n = int(m[1])
        return (MARINE,) * n, (MARINE,) * n
    if m := _MARINES_VS.fullmatch(name):
        return (MARINE,) * int(m[1]), (MARINE,) * int(m[2])
    if m := _STALKER_ZEALOT.fullmatch(name):
        units = _stalkers_zealots(int(m[1]), int(m[2]))
        return units, units
    if m := _STALKER_ZEALOT_VS.fullmatch(name):
        return (
            _stalkers_zealots(int(m[1]), int(m[2])),
            _stalkers_zealots(int(m[3]), int(m[4])),
        )
    return None


def _builtin_specs() -> dict[str, MapSpec]:
    specs = {}
    for name, scenario in MAP_NAME_TO_SCENARIO.items():
        if scenario.smacv2_position_generation or scenario.smacv2_unit_type_generation:
            continue  # random unit generation: not a fixed map
        # np.asarray, not iteration: iterating a jax array compiles an unstack program per
        # distinct length (2.8 s of every process's first map look-up, 16 programs)
        types = tuple(np.asarray(scenario.unit_types).tolist())
        specs[name] = MapSpec(
            name,
            types[: scenario.num_allies],
            types[scenario.num_allies :],
            builtin=True,
        )
    return specs


@cache
def _builtins() -> dict[str, MapSpec]:
    return _builtin_specs()


@cache
def get_map(name: str) -> MapSpec:
    """Return the :class:`MapSpec` of a map name.

    Raises:
        UnknownMapError: when ``name`` is neither built into SMAX nor of an accepted form.
    """
    if name in _builtins():
        return _builtins()[name]
    parsed = _parse(name)
    if parsed is None or not parsed[0] or not parsed[1]:
        raise UnknownMapError(
            f"unknown map {name!r}: expected a SMAX built-in map or one of the forms "
            f"{ACCEPTED_FORMS}"
        )
    return MapSpec(name, parsed[0], parsed[1])

