"""What a SMAX episode's recorded final state says of its outcome.

A dataset's ``won`` labels come from the environment at the step a battle ended; the
episode's arrays also hold the world state after that step (index ``episode_length``, see
:mod:`hissd.rollout`). A battle is won when every enemy's health is zero and an ally still
lives, so the two must agree: the card of every SMAX dataset says whether they do.
"""

from __future__ import annotations

import numpy as np

from hissd.data.episodes import EpisodeData
from hissd.envs.maps import STATE_UNIT_FEATURES, MapSpec


def won_from_final_states(data: EpisodeData, spec: MapSpec) -> np.ndarray:
    """``[N]`` bool: whether each episode's recorded final world state is a win (no enemy
    with health left, some ally alive). Units lead the state vector, ``[health, x, y,
    cooldown, types]`` each, allies first (:func:`hissd.envs.tokens.state_tokens`)."""
    k, m = spec.num_allies, spec.num_enemies
    rows = np.arange(data.num_episodes)
    final = np.asarray(data.state[rows, np.minimum(data.episode_length, data.max_len - 1)])
    health = final[:, : STATE_UNIT_FEATURES * (k + m)].reshape(-1, k + m, STATE_UNIT_FEATURES)
    health = health[..., 0]
    return (health[:, k:] <= 0).all(axis=1) & (health[:, :k] > 0).any(axis=1)


def won_label_agreement(data: EpisodeData, spec: MapSpec) -> tuple[int, int]:
    """``(agreeing, episodes)``: how many ``won`` labels equal the final state's outcome."""
    agree = won_from_final_states(data, spec) == np.asarray(data.won, dtype=bool)
    return int(agree.sum()), int(data.num_episodes)
