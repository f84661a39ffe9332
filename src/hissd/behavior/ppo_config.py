"""The PPO behaviour learner's settings (:class:`PPOConfig`) and the actor-critic they
choose (:func:`agent_for`); :mod:`hissd.behavior.ppo` describes the learner."""

from __future__ import annotations

import math
from dataclasses import dataclass

from hissd.behavior.agents import ActorCritic, make_agent
from hissd.envs.maps import DEFAULT_EPISODE_LIMIT


@dataclass(frozen=True)
class PPOConfig:
    """Learner settings. Defaults: MAT as in Wen et al. / Mava's SMAX runs (lr 5e-4, 128
    steps per chunk, 5 epochs, clip 0.2), sized for a CPU core."""

    map: str = "3m"
    agent: str = "mat"  # mat | mappo
    seed: int = 0
    num_envs: int = 128  # N environments stepped side by side
    rollout_steps: int = 128  # T steps per environment and update
    total_env_steps: int = 20_000_000
    hidden: int = 64
    entity_width: int = 32  # per-entity embedding width (see DeepSetEncoder)
    heads: int = 1
    blocks: int = 1
    lr: float = 5e-4
    anneal_lr: bool = False  # linear to 0 over total_env_steps; off so a run can be extended
    epochs: int = 5
    minibatches: int = 2
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    entropy_coef: float = 0.01
    value_coef: float = 0.5
    max_grad_norm: float = 0.5
    episode_limit: int = DEFAULT_EPISODE_LIMIT
    eval_every_steps: int = 500_000
    eval_episodes: int = 256
    replay_episodes: int = 128  # sampled-policy episodes kept at each evaluation
    init_from: str | None = None  # a checkpoint of this learner or of the MAPPO one
    target_win_rate: float | None = None  # stop once the sampled win rate reaches it
    compile: str = "optimized"

    @property
    def steps_per_update(self) -> int:
        return self.num_envs * self.rollout_steps

    @property
    def updates_per_call(self) -> int:
        return max(1, round(self.eval_every_steps / self.steps_per_update))

    @property
    def total_updates(self) -> int:
        return max(1, math.ceil(self.total_env_steps / self.steps_per_update))


def agent_for(config: PPOConfig) -> ActorCritic:
    return make_agent(config.agent, config.hidden, config.entity_width, config.heads,
                      config.blocks)
