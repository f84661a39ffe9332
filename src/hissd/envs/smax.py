"""SMAX tasks as pure array functions (gymnax style) for the evaluator and collectors.

``jaxmarl``'s SMAX speaks dictionaries keyed by agent name and resets itself inside
``step``; the evaluator and the data collector want stacked arrays and an episode that
stays finished. :class:`SmaxTask` wraps ``HeuristicEnemySMAX`` (allies controlled by
the policy, enemies by SMAX's built-in heuristic) and exposes exactly that. It holds no
mutable state: ``reset`` and ``step`` are pure and can be vmapped and jit-compiled.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct
from jaxmarl.environments.smax import HeuristicEnemySMAX
from jaxmarl.environments.smax.smax_env import Scenario

from hissd.envs.maps import DEFAULT_EPISODE_LIMIT, MapSpec, get_map
from hissd.envs.tokens import TokenLayout


@struct.dataclass
class Transition:
    """What one environment step returns, as arrays (no agent-name dictionaries)."""

    obs: jax.Array  # [K, obs_size]
    world_state: jax.Array  # [state_size]
    avail_actions: jax.Array  # [K, 5 + M] bool
    reward: jax.Array  # [] team reward
    done: jax.Array  # [] episode over (win, loss or time limit)
    won: jax.Array  # [] all enemies dead and an ally alive
    battle_over: jax.Array  # [] one side is wiped out (a true terminal, not the time limit)


class SmaxTask:
    """One SMAX map with heuristic enemies, as pure ``reset`` / ``step`` functions.

    Args:
        spec: the map, or its name (any form :func:`hissd.envs.maps.get_map` accepts).
        episode_limit: steps before an episode is cut off (SMAX default 100).
    """

    def __init__(self, spec: MapSpec | str, episode_limit: int = DEFAULT_EPISODE_LIMIT):
        self.spec = get_map(spec) if isinstance(spec, str) else spec
        self.episode_limit = episode_limit
        scenario = Scenario(
            unit_types=jnp.asarray(self.spec.unit_types, dtype=jnp.uint8),
            num_allies=self.spec.num_allies,
            num_enemies=self.spec.num_enemies,
            smacv2_position_generation=False,
            smacv2_unit_type_generation=False,
        )
        self.env = HeuristicEnemySMAX(
            scenario=scenario,
            max_steps=episode_limit,
            see_enemy_actions=True,
            walls_cause_death=True,
            attack_mode="closest",
        )
        self.agents = self.env.agents

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def num_agents(self) -> int:
        return self.spec.num_allies

    def layout(self, max_agents: int | None = None, max_enemies: int | None = None) -> TokenLayout:
        return TokenLayout.for_map(self.spec, max_agents, max_enemies)

    def _stack(self, per_agent: dict[str, jax.Array]) -> jax.Array:
        return jnp.stack([per_agent[a] for a in self.agents])

    def _outcome(self, env_state: Any) -> tuple[jax.Array, jax.Array]:
        alive = env_state.state.unit_alive
        k = self.spec.num_allies
        allies_alive, enemies_alive = alive[:k].any(), alive[k:].any()
        return ~enemies_alive & allies_alive, ~enemies_alive | ~allies_alive

    def reset(self, key: jax.Array) -> tuple[Any, Transition]:
        """Start an episode: ``(env_state, first transition)`` with zero reward."""
        obs, env_state = self.env.reset(key)
        avail = self.env.get_avail_actions(env_state)
        return env_state, Transition(
            obs=self._stack(obs),
            world_state=obs["world_state"],
            avail_actions=self._stack(avail).astype(jnp.bool_),
            reward=jnp.zeros((), jnp.float32),
            done=jnp.zeros((), jnp.bool_),
            won=jnp.zeros((), jnp.bool_),
            battle_over=jnp.zeros((), jnp.bool_),
        )

    def step(self, key: jax.Array, env_state: Any, actions: jax.Array) -> tuple[Any, Transition]:
        """Apply ``[K]`` integer actions; unlike ``jaxmarl``'s ``step`` it never resets."""
        action_dict = {a: actions[i] for i, a in enumerate(self.agents)}
        obs, env_state, rewards, dones, _ = self.env.step_env(key, env_state, action_dict)
        avail = self.env.get_avail_actions(env_state)
        won, battle_over = self._outcome(env_state)
        return env_state, Transition(
            obs=self._stack(obs),
            world_state=obs["world_state"],
            avail_actions=self._stack(avail).astype(jnp.bool_),
            reward=rewards[self.agents[0]].astype(jnp.float32),
            done=dones["__all__"],
            won=won,
            battle_over=battle_over,
        )


def make_task(name: str, episode_limit: int = DEFAULT_EPISODE_LIMIT) -> SmaxTask:
    """Build a :class:`SmaxTask` by map name (raises ``UnknownMapError``)."""
    return SmaxTask(get_map(name), episode_limit)
