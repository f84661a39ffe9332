"""The SAC behaviour learner's settings (:class:`SACConfig`, how a recorded config is read
back) and the actor kinds it offers; :mod:`hissd.mamujoco.sac` describes the learner."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from hissd.errors import HissdError
from hissd.mamujoco.env import EPISODE_LIMIT

ACTORS = ("decentralised", "centralised")
LEGACY_ACTOR = "centralised"  # what a config or checkpoint without the field was made with


@dataclass(frozen=True)
class SACConfig:
    """Learner settings. Defaults: SAC's published MuJoCo values (Haarnoja et al.'s
    appendix: 256-unit critics and actor, lr 3e-4, batch 256, gamma 0.99, tau 0.005, one
    update per environment step, 10k uniform-random steps first).

    Cost on one core of this 2-core CPU, centralised actor
    (benchmarks/results/sac_behavior.md): 7.6 ms per update (compute-bound, ~0.76 GFLOP),
    so ~130 environment steps per second at ``updates_per_step = 1``; acting alone runs
    ~5,000 steps/s. A HalfCheetah source task passed a return of 2,900 after 30-41k
    steps with it: 4-6 min. The decentralised actor applies its two 256-unit layers to
    each of the six agents: measured side by side on one loaded core, 62 ms per update
    against the centralised 40 ms, and 21 ms with ``hidden = 128`` (actor and critics),
    which the HalfCheetah recipe (``scripts/train_behavior_sac.sh``) uses.
    """

    task: str = "halfcheetah-complete"
    seed: int = 0
    num_envs: int = 4  # environments stepped side by side (all start and end together)
    total_env_steps: int = 200_000
    random_steps: int = 10_000  # uniform-random actions first; updates start after them
    # transitions kept (a ring; part of the state, so fixed for a run): 300k states are
    # 50 MB, every step of a 300k-step run
    buffer_size: int = 300_000
    batch_size: int = 256
    hidden: int = 256
    lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    updates_per_step: float = 1.0  # SAC updates per environment step
    update_every: int = 50  # environment steps (of every environment) per update call
    initial_alpha: float = 1.0
    episode_limit: int = EPISODE_LIMIT
    eval_every_steps: int = 20_000
    eval_episodes: int = 10
    init_from: str | None = None  # a checkpoint of this learner (fine-tune on another task)
    target_return: float | None = None  # stop once the sampled return reaches it
    compile: str = "optimized"
    # "decentralised": a shared per-agent MLP on each agent's own features, the kind of
    # policy the offline methods are (module docstring); "centralised": all agents' at once
    actor: str = "decentralised"

    @property
    def steps_per_round(self) -> int:
        return self.num_envs * self.episode_limit

    @property
    def rounds_per_eval(self) -> int:
        return max(1, round(self.eval_every_steps / self.steps_per_round))

    @property
    def total_rounds(self) -> int:
        return max(1, math.ceil(self.total_env_steps / self.steps_per_round))

    @property
    def updates_per_call(self) -> int:
        return max(1, round(self.update_every * self.num_envs * self.updates_per_step))

    def check(self) -> None:
        if self.episode_limit % self.update_every:
            raise HissdError(f"SAC config: field 'update_every' is {self.update_every}, "
                             f"expected a divisor of episode_limit {self.episode_limit}")
        if self.actor not in ACTORS:
            raise HissdError(f"SAC config: field 'actor' is {self.actor!r}, expected one of "
                             f"{', '.join(ACTORS)}")  # fmt: skip
        if self.random_steps > self.buffer_size:
            raise HissdError(f"SAC config: field 'random_steps' is {self.random_steps}, "
                             f"expected at most the buffer's {self.buffer_size}")  # fmt: skip


def config_from_record(record: dict) -> SACConfig:
    """The :class:`SACConfig` of a recorded ``config`` (a run's ``config.json``, a
    checkpoint's ``.json``): unknown fields dropped, and a record without ``actor``
    (written before the field existed) read as the centralised actor it was made with."""
    fields = {f.name for f in dataclasses.fields(SACConfig)}
    return SACConfig(**{"actor": LEGACY_ACTOR,
                        **{k: v for k, v in record.items() if k in fields}})  # fmt: skip
