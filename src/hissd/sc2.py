"""A SMAC-trained policy played on StarCraft II through the optional ``smac`` package.

``hissd evaluate --env smac --checkpoint RUN`` lands here. Each map's episodes run one
after another in one StarCraft II process (``smac.env.StarCraft2Env`` steps a real game,
so nothing is vmapped); ``workers`` processes, each with its own game, share a map's
episodes. The policy sees the same tokens as in training (:mod:`hissd.envs.smac_layout`),
acts greedily by default, and its actions are translated back to SMAC's numbering. As in
:mod:`hissd.evaluation`, an action the game marks unavailable is replaced by stop (no-op
for a dead agent) and counted.

StarCraft II cannot be installed from the package registries, so this module is not run
in CI; what it needs that is missing is said in one line (:class:`Sc2UnavailableError`).
Maps that SMAC does not ship (most unseen tasks of the task sets) need the authors' map
files in ``$SC2PATH/Maps/SMAC_Maps``; they are added to SMAC's map registry here when the
installed ``smac`` lacks them.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from hissd.errors import HissdError
from hissd.evaluation import EvalResult

INSTALL_HINT = "see docs/smac.md for installing SMAC and StarCraft II"


class Sc2UnavailableError(HissdError):
    """The ``smac`` package, StarCraft II or a map file is not installed."""


def import_starcraft2_env() -> type:
    """``smac.env.StarCraft2Env``.

    Raises:
        Sc2UnavailableError: when oxwhirl's SMAC is not importable (PyPI's ``smac`` is
            SMAC3, a hyper-parameter optimiser, which has no ``smac.env``).
    """
    try:
        from smac.env import StarCraft2Env
    except ImportError:
        raise Sc2UnavailableError(
            "StarCraft II evaluation needs the SMAC package (oxwhirl/smac, smac.env."
            "StarCraft2Env), which is not installed: pip install -e '.[smac]' (PyPI's "
            f"'smac' is SMAC3, another project); {INSTALL_HINT}"
        ) from None
    return StarCraft2Env


def sc2_path() -> Path:
    """Where StarCraft II is: ``$SC2PATH``, else pysc2's default on Linux ``~/StarCraftII``."""
    return Path(os.environ.get("SC2PATH") or Path.home() / "StarCraftII")


def check_sc2(maps: Sequence[str]) -> None:
    """Refuse, in one line, an installation without the game or without a map's file.

    Raises:
        Sc2UnavailableError: naming the folder and what is missing from it.
    """
    root = sc2_path()
    if not (root / "Versions").is_dir():
        raise Sc2UnavailableError(
            f"StarCraft II is not installed at {root} (no Versions folder): install the "
            f"game and set SC2PATH; {INSTALL_HINT}"
        )
    folder = root / "Maps" / "SMAC_Maps"
    missing = [name for name in maps if not (folder / f"{name}.SC2Map").is_file()]
    if missing:
        raise Sc2UnavailableError(
            f"{folder}: no map file for {', '.join(missing)}: copy SMAC's maps and the "
            f"HiSSD/ODIS maps of the unseen tasks there; {INSTALL_HINT}"
        )


def register_maps(names: Sequence[str]) -> None:
    """Add the maps the installed ``smac`` does not know to its registry (and pysc2's map
    list, which holds every subclass of ``SMACMap``), with the layout's parameters."""
    from smac.env.starcraft2.maps import smac_maps

    from hissd.envs.smac_maps import get_smac_map

    registry = smac_maps.get_smac_map_registry()
    for name in names:
        if name not in registry:
            registry[name] = get_smac_map(name).registry_entry()
            type(name, (smac_maps.SMACMap,), {"filename": name})


def play(
    run_dir: str | Path, map_name: str, episodes: int, seed: int = 0, greedy: bool = True
) -> EvalResult:
    """Play ``episodes`` episodes of ``map_name`` with the run's policy in one game."""
    import jax
    import jax.numpy as jnp

    from hissd.envs.maps import STOP_ACTION
    from hissd.envs.smac_layout import common_avail, smac_actions, smac_observation_tokens
    from hissd.envs.smac_maps import SmacTokenLayout, get_smac_map
    from hissd.envs.tokens import pad_avail_actions
    from hissd.layouts import SMAC_LAYOUT
    from hissd.policy import observe_reward
    from hissd.trained import load_trained_policy

    starcraft2_env = import_starcraft2_env()
    method, params, _ = load_trained_policy(run_dir, SMAC_LAYOUT)
    register_maps([map_name])
    spec = get_smac_map(map_name)
    layout = SmacTokenLayout.for_map(spec)
    policy, k = method.policy, spec.num_allies

    def step(params, carry, obs, last, avail, key):
        tokens = smac_observation_tokens(layout, obs, last)
        padded = pad_avail_actions(layout, common_avail(avail))
        actions, carry = policy.act(params, carry, tokens, padded, key, greedy)
        actions = actions[:k]
        chosen = smac_actions(actions, avail)
        valid = avail[jnp.arange(k), chosen] > 0
        fallback = smac_actions(jnp.full((k,), STOP_ACTION), avail)
        return (jnp.where(valid, actions, STOP_ACTION), jnp.where(valid, chosen, fallback),
                carry, jnp.sum(~valid))  # fmt: skip

    step = jax.jit(step)
    reward_hook = jax.jit(lambda carry, reward: observe_reward(policy, carry, reward))
    env = starcraft2_env(map_name=map_name, seed=seed)
    try:
        info = env.get_env_info()
        if (info["obs_shape"], info["state_shape"]) != (layout.obs_size, layout.state_size):
            raise HissdError(
                f"{map_name}: StarCraft2Env gives obs {info['obs_shape']} and state "
                f"{info['state_shape']}, expected {layout.obs_size} and {layout.state_size} "
                "(SMAC's default observation settings, as PyMARL and ODIS record them)"
            )
        key = jax.random.PRNGKey(seed)
        won, returns, lengths, invalid = [], [], [], 0
        for _ in range(episodes):
            env.reset()
            carry = policy.initial_carry(layout)
            last = jnp.full((k,), -1, jnp.int32)
            done, total, length, info = False, 0.0, 0, {}
            while not done:
                key, act_key = jax.random.split(key)
                obs = np.stack(env.get_obs()).astype(np.float32)
                avail = np.asarray(env.get_avail_actions(), np.int32)
                last, chosen, carry, bad = step(params, carry, obs, last, avail, act_key)
                reward, done, info = env.step(np.asarray(chosen).tolist())
                carry = reward_hook(carry, jnp.float32(reward))
                total, length, invalid = total + reward, length + 1, invalid + int(bad)
            won.append(bool(info.get("battle_won", False)))
            returns.append(total)
            lengths.append(length)
    finally:
        env.close()
    return EvalResult.from_arrays(map_name, {"won": np.asarray(won), "returns": np.asarray(
        returns, np.float32), "lengths": np.asarray(lengths), "invalid": np.asarray(invalid)})


def _join(name: str, parts: Sequence[EvalResult]) -> EvalResult:
    return EvalResult.from_arrays(name, {
        "won": np.concatenate([p.won for p in parts]),
        "returns": np.concatenate([p.returns for p in parts]),
        "lengths": np.concatenate([p.lengths for p in parts]),
        "invalid": np.asarray([p.invalid_actions for p in parts]),
    })  # fmt: skip


def evaluate_on_sc2(
    run_dir: str | Path,
    maps: Sequence[str],
    episodes: int = 32,
    seed: int = 0,
    workers: int = 1,
    greedy: bool = True,
) -> dict[str, EvalResult]:
    """Win rate, return and length of the run's policy on every map, on StarCraft II.

    With ``workers > 1``, each map's episodes are split across that many processes, each
    running its own game (StarCraft II steps one battle per process; several games need
    about 1.5 GB of memory each). Worker ``i`` uses seed ``seed + i``.

    Raises:
        Sc2UnavailableError: SMAC, the game or a map file is missing.
        LayoutMismatchError: the run was not trained on SMAC data.
    """
    import_starcraft2_env()
    check_sc2(maps)
    results = {}
    for name in maps:
        shares = [episodes // workers + (i < episodes % workers) for i in range(workers)]
        shares = [n for n in shares if n]
        if len(shares) == 1:
            results[name] = play(run_dir, name, episodes, seed, greedy)
            continue
        context = multiprocessing.get_context("spawn")  # JAX does not survive a fork
        with ProcessPoolExecutor(len(shares), mp_context=context) as pool:
            futures = [pool.submit(play, str(run_dir), name, n, seed + i, greedy)
                       for i, n in enumerate(shares)]  # fmt: skip
            results[name] = _join(name, [f.result() for f in futures])
    return results
