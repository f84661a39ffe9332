"""SMAC's maps: the specs of its marine and stalker-and-zealot maps, as
``smac.env.starcraft2.maps`` registers them (:class:`SmacMapSpec`, :func:`get_smac_map`,
SMAC's own and the authors' custom ones), and the static shapes of their flat vectors and
tokens (:class:`SmacTokenLayout`, derived from a map's unit counts, races and unit-type
bits). :mod:`hissd.envs.smac_layout` describes the layout and splits SMAC's observations
and states into tokens of these shapes.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from functools import cache
from typing import ClassVar

from hissd.envs.maps import NUM_NON_ATTACK_ACTIONS, UnknownMapError
from hissd.envs.tokens import DEFAULT_ID_BITS, check_padding
from hissd.layouts import SMAC_LAYOUT

NUM_MOVE_FEATURES = 4  # SMAC's n_actions_move (no pathing grid, no terrain height)
SMAC_NUM_NON_ATTACK = 6  # no-op, stop, north, south, east, west

RACES = ("T", "P", "Z")  # Terran, Protoss, Zerg
# The map types of the task sets: SMAC's map_type strings (get_unit_type_id) and their
# unit-type bits. SMAC sets no type bits where a map has a single unit type.
MAP_TYPES = {"marines": ("T", 0), "stalkers_and_zealots": ("P", 2)}


@dataclass(frozen=True)
class SmacMapSpec:
    """A SMAC map as ``smac.env.starcraft2.maps`` registers it: what the layout needs.

    Attributes:
        name: the map name, e.g. ``"5m_vs_6m"`` (StarCraft II's ``SMAC_Maps/<name>.SC2Map``).
        num_allies, num_enemies: SMAC's ``n_agents`` and ``n_enemies``.
        ally_race, enemy_race: ``"T"``, ``"P"`` or ``"Z"`` (SMAC's ``a_race``, ``b_race``).
        unit_type_bits: SMAC's ``unit_type_bits``.
        map_type: SMAC's ``map_type`` (``"marines"``, ``"stalkers_and_zealots"``).
        episode_limit: SMAC's ``limit``.
        state_last_action: whether the state ends with every agent's last action
            (PyMARL's default, True).
    """

    name: str
    num_allies: int
    num_enemies: int
    ally_race: str
    enemy_race: str
    unit_type_bits: int
    map_type: str
    episode_limit: int
    state_last_action: bool = True

    data_layout: ClassVar[str] = SMAC_LAYOUT

    @property
    def shield_bits_ally(self) -> int:
        return int(self.ally_race == "P")

    @property
    def shield_bits_enemy(self) -> int:
        return int(self.enemy_race == "P")

    @property
    def obs_size(self) -> int:
        return SmacTokenLayout.for_map(self).obs_size

    @property
    def state_size(self) -> int:
        return SmacTokenLayout.for_map(self).state_size

    @property
    def num_actions(self) -> int:
        """SMAC's ``n_actions``: 6 non-attack actions and one attack per enemy."""
        return SMAC_NUM_NON_ATTACK + self.num_enemies

    def registry_entry(self) -> dict:
        """The map as an entry of SMAC's ``map_param_registry``."""
        return {"n_agents": self.num_allies, "n_enemies": self.num_enemies,
                "limit": self.episode_limit, "a_race": self.ally_race,
                "b_race": self.enemy_race, "unit_type_bits": self.unit_type_bits,
                "map_type": self.map_type}  # fmt: skip


# SMAC's own maps of the two map types (smac.env.starcraft2.maps.smac_maps): their limits.
_SMAC_LIMITS = {
    "3m": 60, "8m": 120, "25m": 150, "5m_vs_6m": 70, "8m_vs_9m": 120, "10m_vs_11m": 150,
    "27m_vs_30m": 180, "2s3z": 120, "3s5z": 150, "3s5z_vs_3s6z": 170,
}  # fmt: skip
# Maps of the HiSSD/ODIS task sets that SMAC does not ship come with the authors' map files
# and registry; where the installed smac lacks an entry, hissd.sc2 registers this limit.
DEFAULT_EPISODE_LIMIT = 150

_MARINES = re.compile(r"(\d+)m(?:_vs_(\d+)m)?")
_STALKER_ZEALOT = re.compile(r"(\d+)s(\d+)z(?:_vs_(\d+)s(\d+)z)?")


@cache
def get_smac_map(name: str) -> SmacMapSpec:
    """The :class:`SmacMapSpec` of a marine map (``Nm``, ``Nm_vs_Mm``) or a stalker and
    zealot map (``XsYz``, ``XsYz_vs_AsBz``), SMAC's own or the authors' custom ones.

    Raises:
        UnknownMapError: for any other name.
    """
    if m := _MARINES.fullmatch(name):
        allies, enemies, map_type = int(m[1]), int(m[2] or m[1]), "marines"
    elif m := _STALKER_ZEALOT.fullmatch(name):
        allies = int(m[1]) + int(m[2])
        enemies = int(m[3]) + int(m[4]) if m[3] else allies
        map_type = "stalkers_and_zealots"
    else:
        raise UnknownMapError(
            f"unknown SMAC map {name!r}: expected a marine map (Nm, Nm_vs_Mm) or a stalker "
            "and zealot map (XsYz, XsYz_vs_AsBz)"
        )
    if allies < 1 or enemies < 1:
        raise UnknownMapError(f"unknown SMAC map {name!r}: every team needs a unit")
    race, bits = MAP_TYPES[map_type]
    limit = _SMAC_LIMITS.get(name, DEFAULT_EPISODE_LIMIT)
    return SmacMapSpec(name, allies, enemies, race, race, bits, map_type, limit)


@dataclass(frozen=True)
class SmacTokenLayout:
    """Static shapes of one SMAC task's tokens, padded to a task set's sizes.

    The attributes that :class:`~hissd.envs.tokens.TokenLayout` shares (agent and enemy
    counts, padding, id bits, the common action count, token widths) mean the same, so the
    sampler, the policies and :func:`~hissd.envs.tokens.pad_avail_actions` take either.
    """

    num_agents: int
    num_enemies: int
    max_agents: int
    max_enemies: int
    unit_type_bits: int
    shield_bits_ally: int
    shield_bits_enemy: int
    state_last_action: bool = True
    id_bits: int = DEFAULT_ID_BITS

    move_features: ClassVar[int] = NUM_MOVE_FEATURES

    def __post_init__(self) -> None:
        check_padding(self)

    @classmethod
    def for_map(
        cls,
        spec: SmacMapSpec,
        max_agents: int | None = None,
        max_enemies: int | None = None,
        id_bits: int = DEFAULT_ID_BITS,
    ) -> SmacTokenLayout:
        """Layout of ``spec`` padded to ``max_agents`` / ``max_enemies`` (default: unpadded)."""
        return cls(
            num_agents=spec.num_allies,
            num_enemies=spec.num_enemies,
            max_agents=max_agents or spec.num_allies,
            max_enemies=max_enemies or spec.num_enemies,
            unit_type_bits=spec.unit_type_bits,
            shield_bits_ally=spec.shield_bits_ally,
            shield_bits_enemy=spec.shield_bits_enemy,
            state_last_action=spec.state_last_action,
            id_bits=id_bits,
        )

    @property
    def max_allies(self) -> int:
        """Ally tokens per agent (other agents, padded)."""
        return max(self.max_agents - 1, 1)

    # SMAC's feature counts (get_obs_size, get_state_size)
    @property
    def ally_obs_features(self) -> int:
        return 5 + self.shield_bits_ally + self.unit_type_bits

    @property
    def enemy_obs_features(self) -> int:
        return 5 + self.shield_bits_enemy + self.unit_type_bits

    @property
    def own_obs_features(self) -> int:
        return 1 + self.shield_bits_ally + self.unit_type_bits

    @property
    def ally_state_features(self) -> int:
        return 4 + self.shield_bits_ally + self.unit_type_bits

    @property
    def enemy_state_features(self) -> int:
        return 3 + self.shield_bits_enemy + self.unit_type_bits

    @property
    def smac_num_actions(self) -> int:
        return SMAC_NUM_NON_ATTACK + self.num_enemies

    @property
    def obs_size(self) -> int:
        k, m = self.num_agents, self.num_enemies
        return (self.move_features + m * self.enemy_obs_features
                + (k - 1) * self.ally_obs_features + self.own_obs_features)  # fmt: skip

    @property
    def state_size(self) -> int:
        k, m = self.num_agents, self.num_enemies
        size = k * self.ally_state_features + m * self.enemy_state_features
        return size + (k * self.smac_num_actions if self.state_last_action else 0)

    @property
    def num_actions(self) -> int:
        """Padded action count in the policies' numbering: 5 non-attack, one per enemy slot."""
        return NUM_NON_ATTACK_ACTIONS + self.max_enemies

    # token widths
    @property
    def shield_features(self) -> int:
        """Shield columns of a state token: one where either team has shields."""
        return max(self.shield_bits_ally, self.shield_bits_enemy)

    @property
    def own_features(self) -> int:
        return self.move_features + self.own_obs_features + NUM_NON_ATTACK_ACTIONS + self.id_bits

    @property
    def ally_features(self) -> int:
        return self.ally_obs_features

    @property
    def enemy_features(self) -> int:
        return self.enemy_obs_features + 1

    @property
    def state_features(self) -> int:
        return 4 + self.shield_features + self.unit_type_bits

    def describe(self) -> str:
        """The split of the flat vectors, e.g. ``obs 30 = move 4 + enemies 3 x 5 + ...``."""
        k, m = self.num_agents, self.num_enemies
        state = (f"state {self.state_size} = allies {k} x {self.ally_state_features} + "
                 f"enemies {m} x {self.enemy_state_features}")  # fmt: skip
        if self.state_last_action:
            state += f" + last actions {k} x {self.smac_num_actions}"
        return (f"obs {self.obs_size} = move {self.move_features} + enemies {m} x "
                f"{self.enemy_obs_features} + allies {k - 1} x {self.ally_obs_features} + "
                f"own {self.own_obs_features}; {state}")  # fmt: skip


def with_state_size(spec: SmacMapSpec, state_size: int) -> SmacMapSpec:
    """``spec`` without the state's last-action block where ``state_size`` says it was
    recorded without (``state_last_action=False``); else ``spec`` unchanged."""
    plain = replace(spec, state_last_action=False)
    return plain if state_size == plain.state_size != spec.state_size else spec


__all__ = [
    "SmacMapSpec",
    "SmacTokenLayout",
    "get_smac_map",
    "with_state_size",
]
