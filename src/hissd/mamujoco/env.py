"""MaMuJoCo HalfCheetah multi-task (the paper's second benchmark, its appendix on MAMuJoCo;
docs/design.md section 2): task specs, the padded observation layout and the environment
wrapper.

HalfCheetah is split into six agents, one joint each (``mamujoco_v1.parallel_env(
"HalfCheetah", "6x1", agent_obsk=1)``, Gymnasium's HalfCheetah-v5 underneath; the paper
used v2). A task *disables* one agent: whatever the policy outputs for it, the action
applied to its joint is 0. Every task keeps all six agents, so one shared policy acts for
all of them and the data of every task has the same shape.

Per-agent observations differ in size (9/9/8/9/9/8: a joint sees its own position and
velocity, its neighbours' positions and the torso's globals). They are zero-padded to the
largest with a feature mask; the policy's features append a one-hot agent id
(:func:`policy_features`). The disabled agent still observes, and its joint still appears
in its neighbours' observations: only its action is cut.

This module must not import JAX-side training code: evaluation worker processes import it.
The SMAX task sets (:mod:`hissd.envs.smax`, :mod:`hissd.envs.maps`) do not depend on it.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import metadata
from typing import Any, ClassVar

import gymnasium
import jax.numpy as jnp
import numpy as np

from hissd.errors import HissdError

# The observation layout of MaMuJoCo datasets: per-agent local observations zero-padded to
# the largest, in MaMuJoCo's agent order (defined with the format, as SMAX_LAYOUT is).
from hissd.layouts import MAMUJOCO_LAYOUT

# HalfCheetah "6x1": gymnasium-robotics' agent order (agent_0 ... agent_5) and the local
# observation sizes with agent_obsk=1 (checked against the installed package when an
# environment is built, and by tests/envs/test_mamujoco.py).
HALFCHEETAH_JOINTS = ("bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot")
HALFCHEETAH_OBS_SIZES = (9, 9, 8, 9, 9, 8)
HALFCHEETAH_STATE_SIZE = 17  # HalfCheetah-v5's own observation (root x excluded)
EPISODE_LIMIT = 1000


class UnknownMujocoTaskError(HissdError):
    """A MaMuJoCo task name that is not in :data:`MUJOCO_TASKS`."""


class MujocoVersionError(HissdError):
    """The installed gymnasium-robotics factorises HalfCheetah differently from the spec."""


@dataclass(frozen=True)
class MujocoTaskSpec:
    """Static description of one continuous-action MaMuJoCo task.

    Attributes:
        name: the task name, e.g. ``"halfcheetah-back-shin"``.
        scenario, agent_conf, agent_obsk: ``mamujoco_v1.parallel_env``'s arguments.
        agent_names: the joint (or joints) each agent drives, in agent order.
        obs_sizes: each agent's local observation size.
        action_dims: each agent's action size (actions lie in [-1, 1]).
        state_size: the global state (the single-agent environment's observation).
        disabled_agent: the agent whose applied action is forced to 0, or ``None``.
        episode_limit: environment steps per episode (HalfCheetah never terminates).
    """

    name: str
    disabled_agent: int | None = None
    scenario: str = "HalfCheetah"
    agent_conf: str = "6x1"
    agent_obsk: int = 1
    agent_names: tuple[str, ...] = HALFCHEETAH_JOINTS
    obs_sizes: tuple[int, ...] = HALFCHEETAH_OBS_SIZES
    action_dims: tuple[int, ...] = (1,) * len(HALFCHEETAH_JOINTS)
    state_size: int = HALFCHEETAH_STATE_SIZE
    episode_limit: int = EPISODE_LIMIT

    data_layout: ClassVar[str] = MAMUJOCO_LAYOUT

    def __post_init__(self) -> None:
        k = len(self.agent_names)
        if len(self.obs_sizes) != k or len(self.action_dims) != k:
            raise HissdError(f"task {self.name!r}: expected {k} observation and action sizes")
        if self.disabled_agent is not None and not 0 <= self.disabled_agent < k:
            raise HissdError(f"task {self.name!r}: disabled_agent {self.disabled_agent} "
                             f"is not an agent index in [0, {k})")  # fmt: skip

    @property
    def num_agents(self) -> int:
        """K, the number of agents (the disabled one included)."""
        return len(self.agent_names)

    @property
    def obs_size(self) -> int:
        """O, the padded observation size (the largest agent's)."""
        return max(self.obs_sizes)

    @property
    def action_dim(self) -> int:
        """A, the padded action size (the largest agent's)."""
        return max(self.action_dims)

    @property
    def feature_size(self) -> int:
        """F, the policy's per-agent input: the padded observation and a one-hot agent id."""
        return self.obs_size + self.num_agents

    @property
    def disabled_name(self) -> str | None:
        """The disabled agent's joint, or ``None`` on the complete task."""
        return None if self.disabled_agent is None else self.agent_names[self.disabled_agent]

    def obs_mask(self) -> np.ndarray:
        """``[K, O]`` float32: 1 on each agent's real observation features, 0 on padding."""
        return (np.arange(self.obs_size)[None, :] < np.array(self.obs_sizes)[:, None]).astype(
            np.float32
        )

    def feature_mask(self) -> np.ndarray:
        """``[K, F]`` float32: :meth:`obs_mask` followed by ones for the agent id."""
        return np.concatenate([self.obs_mask(), np.ones((self.num_agents,) * 2, np.float32)], 1)

    def action_mask(self) -> np.ndarray:
        """``[K, A]`` float32: 1 on the action dimensions that reach a joint. The disabled
        agent's row and action padding are 0: their applied action is always 0."""
        mask = np.arange(self.action_dim)[None, :] < np.array(self.action_dims)[:, None]
        if self.disabled_agent is not None:
            mask[self.disabled_agent] = False
        return mask.astype(np.float32)

    def with_episode_limit(self, episode_limit: int) -> MujocoTaskSpec:
        """The same task with shorter (or longer) episodes (tests, smoke runs)."""
        return dataclasses.replace(self, episode_limit=int(episode_limit))


def _halfcheetah_tasks() -> dict[str, MujocoTaskSpec]:
    labels = {"bthigh": "back-thigh", "bshin": "back-shin", "bfoot": "back-foot",
              "fthigh": "front-thigh", "fshin": "front-shin", "ffoot": "front-foot"}  # fmt: skip
    tasks = {"halfcheetah-complete": MujocoTaskSpec("halfcheetah-complete")}
    for agent, joint in enumerate(HALFCHEETAH_JOINTS):
        name = f"halfcheetah-{labels[joint]}"
        tasks[name] = MujocoTaskSpec(name, disabled_agent=agent)
    return tasks


MUJOCO_TASKS: dict[str, MujocoTaskSpec] = _halfcheetah_tasks()


def get_mujoco_task(name: str | MujocoTaskSpec) -> MujocoTaskSpec:
    """The spec of a MaMuJoCo task by name (a spec is returned as it is).

    Raises:
        UnknownMujocoTaskError: naming the known tasks.
    """
    if isinstance(name, MujocoTaskSpec):
        return name
    try:
        return MUJOCO_TASKS[name]
    except KeyError:
        raise UnknownMujocoTaskError(
            f"unknown MaMuJoCo task {name!r}: expected one of {', '.join(MUJOCO_TASKS)}"
        ) from None


def is_mujoco_task(name: str) -> bool:
    return name in MUJOCO_TASKS


# ------------------------------------------------------------------- observation layout
def pad_observations(spec: MujocoTaskSpec, local: Sequence[np.ndarray]) -> np.ndarray:
    """Per-agent observations of their own sizes -> ``[K, O]`` float32, zero-padded."""
    out = np.zeros((spec.num_agents, spec.obs_size), np.float32)
    for k, (obs, size) in enumerate(zip(local, spec.obs_sizes, strict=True)):
        obs = np.asarray(obs).reshape(-1)
        if obs.shape[0] != size:
            raise HissdError(f"task {spec.name!r}: agent {k} observation has {obs.shape[0]} "
                             f"features, expected {size}")  # fmt: skip
        out[k, :size] = obs
    return out


def unpad_observations(spec: MujocoTaskSpec, padded: np.ndarray) -> list[np.ndarray]:
    """Inverse of :func:`pad_observations`: ``[..., K, O]`` -> K arrays ``[..., O_k]``."""
    padded = np.asarray(padded)
    return [padded[..., k, :size] for k, size in enumerate(spec.obs_sizes)]


def policy_features(spec: MujocoTaskSpec, padded: Any) -> Any:
    """``[..., K, O]`` padded observations -> ``[..., K, F]`` policy inputs: the padding
    zeroed (whatever it held) and a one-hot agent id appended. Works on NumPy and JAX
    arrays alike (``padded``'s own array module)."""
    xp = _array_module(padded)
    mask = xp.asarray(spec.obs_mask())
    ids = xp.broadcast_to(xp.eye(spec.num_agents, dtype=padded.dtype),
                          (*padded.shape[:-1], spec.num_agents))  # fmt: skip
    return xp.concatenate([padded * mask, ids], axis=-1)


def features_to_observations(spec: MujocoTaskSpec, features: Any) -> Any:
    """Inverse of :func:`policy_features`: the padded observations ``[..., K, O]``."""
    return features[..., : spec.obs_size]


def _array_module(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return np
    return jnp


# -------------------------------------------------------------------------- environment
def environment_version() -> str:
    """The installed environment's versions, for dataset cards and result records."""
    versions = []
    for name in ("gymnasium-robotics", "gymnasium", "mujoco"):
        try:
            versions.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            versions.append(f"{name} missing")
    return ", ".join(versions)


def _route_mujoco_warnings() -> None:
    # MuJoCo's C warnings (gymnasium's HalfCheetah XML uses a compiler attribute MuJoCo 4
    # deprecates) otherwise go to stderr and to MUJOCO_LOG.TXT in the working directory,
    # once per environment built. Python's warnings show each message once; a handler
    # someone else installed is kept. (MuJoCo and gymnasium-robotics load only with the
    # first environment: gymnasium-robotics prints a notice when imported, and neither is
    # needed to name or size a task.)
    import mujoco

    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(
            lambda message: warnings.warn(f"MuJoCo: {message}", RuntimeWarning, stacklevel=2)
        )


class MaMuJoCoEnv(gymnasium.Env):
    """One MaMuJoCo task as a Gymnasium environment over padded arrays.

    Observation: ``[K, O]`` float32, the agents' local observations zero-padded
    (:func:`pad_observations`). Action: ``[K, A]`` in [-1, 1]; values outside are clipped,
    padding dimensions are ignored and the disabled agent's row is replaced by 0 before
    it reaches MuJoCo. The reward is HalfCheetah-v5's (forward velocity minus control
    cost of the applied action). ``info`` holds ``state`` (``[S]``, the global state) and
    ``applied_action`` (``[K, A]``, what the joints received).

    The MaMuJoCo parallel environment defines the factorisation; stepping goes straight
    to its single-agent HalfCheetah with precomputed index maps (``observation_index``,
    ``action_index``), which is what ``map_local_actions_to_global_action`` and
    ``_get_obs`` compute agent by agent in Python (tested equal), at a fifth of the cost.
    Episodes end by truncation after ``spec.episode_limit`` steps.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, spec: MujocoTaskSpec | str):
        from gymnasium_robotics import mamujoco_v1

        _route_mujoco_warnings()
        self.task = get_mujoco_task(spec)
        self.parallel_env = mamujoco_v1.parallel_env(
            self.task.scenario, self.task.agent_conf, agent_obsk=self.task.agent_obsk
        )
        multi = self.parallel_env.unwrapped
        self._check_factorisation(multi)
        # the raw MujocoEnv: the TimeLimit, order and passive-checker wrappers around it
        # only add cost here (the step limit is ours, episode_limit)
        self.mujoco_env = multi.single_agent_env.unwrapped
        k, o, a = self.task.num_agents, self.task.obs_size, self.task.action_dim
        state_size = self.task.state_size
        # padding gathers a zero appended after the state
        self.observation_index = np.full((k, o), state_size, np.int64)
        for agent, name in enumerate(multi.possible_agents):
            index = multi.observation_factorization[name]
            self.observation_index[agent, : len(index)] = index
        self.action_index = np.zeros((k, a), np.int64)
        for agent, partition in enumerate(multi.agent_action_partitions):
            for j, node in enumerate(partition):
                self.action_index[agent, j] = node.act_ids
        self._action_mask = self.task.action_mask()
        self._global_dim = int(multi.single_agent_env.action_space.shape[0])
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (k, o), np.float32)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (k, a), np.float32)
        self._steps = 0
        self._state = np.zeros(state_size + 1)

    def _check_factorisation(self, multi: Any) -> None:
        sizes = tuple(int(multi.observation_space(a).shape[0]) for a in multi.possible_agents)
        dims = tuple(int(multi.action_space(a).shape[0]) for a in multi.possible_agents)
        names = tuple("+".join(n.label for n in p) for p in multi.agent_action_partitions)
        state = int(multi.single_agent_env.observation_space.shape[0])
        got = (names, sizes, dims, state)
        expected = (self.task.agent_names, self.task.obs_sizes, self.task.action_dims,
                    self.task.state_size)  # fmt: skip
        if got != expected:
            raise MujocoVersionError(
                f"{environment_version()}: {self.task.scenario} {self.task.agent_conf} "
                f"(agents, observation sizes, action sizes, state size) = {got}, expected "
                f"{expected} for task {self.task.name!r}"
            )

    @property
    def data(self) -> Any:
        """The underlying ``mujoco.MjData`` (``data.ctrl`` holds the applied action)."""
        return self.mujoco_env.data

    def _observe(self, state: np.ndarray) -> np.ndarray:
        self._state[:-1] = state
        return self._state[self.observation_index].astype(np.float32)

    def applied_action(self, actions: np.ndarray) -> np.ndarray:
        """What the joints receive for the policy's ``[K, A]`` actions: clipped to [-1, 1],
        zero on the disabled agent and on action padding."""
        actions = np.asarray(actions, np.float64).reshape(self._action_mask.shape)
        return np.clip(actions, -1.0, 1.0) * self._action_mask

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        state, _ = self.mujoco_env.reset(seed=seed, options=options)
        self._steps = 0
        return self._observe(state), {"state": state.astype(np.float32)}

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        applied = self.applied_action(actions)
        joint_action = np.zeros(self._global_dim)
        mask = self._action_mask > 0
        joint_action[self.action_index[mask]] = applied[mask]
        state, reward, terminated, _, _ = self.mujoco_env.step(joint_action)
        self._steps += 1
        truncated = self._steps >= self.task.episode_limit
        info = {"state": state.astype(np.float32), "applied_action": applied.astype(np.float32)}
        return self._observe(state), float(reward), bool(terminated), truncated, info

    def close(self) -> None:
        self.parallel_env.close()


def make_env(spec: MujocoTaskSpec | str) -> MaMuJoCoEnv:
    """A :class:`MaMuJoCoEnv` of ``spec`` (a module-level function: worker processes and
    ``gymnasium.vector`` take it as the environment factory)."""
    return MaMuJoCoEnv(spec)
