"""One round of expert iteration on a marine map: does imitating rollout search lift its
base policy?

    python benchmarks/expert_iteration.py                     # 9m_vs_10m, ckpt_00896
    python benchmarks/expert_iteration.py --data runs/expert_iteration/search.h5   # reuse

1. Collect ``--episodes`` episodes of :class:`~hissd.behavior.search.RolloutSearch`
   (C candidates, H-step rollouts) over the base checkpoint (skipped with ``--data``).
2. How often the base policy's greedy action is the search's (per living agent-step and
   per joint action): the room there is for imitation to change anything.
3. ``hissd behavior distill`` from the base on those episodes, at each ``--settings``
   (epochs:lr[:w], w weighting the agent-steps where the search changed the base's greedy
   action), and the distilled policy's sampled win rate on ``--eval`` episodes and its
   agreement with the search.

Writes ``benchmarks/results/expert_iteration.md`` (``--out``).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np

RUN = "behavior_runs/ppo_9m_vs_10m/ckpt_00896.msgpack"


def agreement(checkpoint: Path, steps: dict, map_name: str) -> tuple[float, float]:
    """``(agent-step, joint-action)`` agreement of the checkpoint's greedy actions with the
    recorded actions, over living agents."""
    from hissd.behavior.distill import greedy_actions
    from hissd.behavior.ppo_checkpoints import load_policy
    from hissd.envs import SmaxTask

    policy, params = load_policy(checkpoint)
    actions, alive = greedy_actions(policy, params, SmaxTask(map_name), steps)
    same = actions == steps["actions"]
    return float(same[alive].mean()), float(np.all(same | ~alive, axis=1).mean())


def sampled_win_rate(checkpoint: Path, map_name: str, episodes: int, seed: int) -> float:
    from hissd.behavior.ppo_checkpoints import load_policy
    from hissd.envs import SmaxTask
    from hissd.evaluation import make_evaluator, task_key

    policy, params = load_policy(checkpoint)
    evaluate = make_evaluator(policy, SmaxTask(map_name), episodes, greedy=False)
    return float(np.mean(jax.device_get(evaluate(params, task_key(seed, map_name)))["won"]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", default=RUN, help="the base PPO-learner checkpoint")
    parser.add_argument("--data", help="reuse a search dataset instead of collecting")
    parser.add_argument("--episodes", type=int, default=768)
    parser.add_argument("--search", default="8,24", metavar="C,H")
    parser.add_argument("--settings", default="10:3e-4,60:1e-3", help="epochs:lr[:w],...")
    parser.add_argument("--eval", type=int, default=1024, help="evaluation episodes")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--work", default="runs/expert_iteration")
    parser.add_argument("--out", default="benchmarks/results/expert_iteration.md")
    args = parser.parse_args()

    from hissd.behavior.collect import collect_episodes
    from hissd.behavior.distill import DistillConfig, distill, recorded_steps
    from hissd.behavior.ppo_checkpoints import checkpoint_config
    from hissd.data import DatasetInfo, read_dataset, write_dataset
    from hissd.envs import get_map

    base = Path(args.checkpoint)
    map_name = checkpoint_config(base)[1].map
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    candidates, horizon = (int(x) for x in args.search.split(","))
    lines = []
    if args.data:
        data_path = Path(args.data)
        data, _ = read_dataset(data_path, get_map(map_name))
        lines.append(f"Search data: `{data_path}` (reused), {len(data.won)} episodes.")
    else:
        data_path = work / f"search_{map_name}_seed{args.seed}.h5"
        started = time.perf_counter()
        data = collect_episodes(base, get_map(map_name), args.episodes, seed=args.seed, chunk=64,
                                search={"candidates": candidates, "horizon": horizon})
        write_dataset(data_path, data, DatasetInfo(
            task=map_name, quality="expert", seed=args.seed, behaviour_checkpoint=str(base),
            behaviour_policy=f"rollout search ({candidates} candidate joint actions, "
            f"{horizon}-step rollouts; centralised and privileged) over {base.name}"))
        lines.append(f"Search data: {args.episodes} episodes collected in "
                     f"{time.perf_counter() - started:.0f} s, seed {args.seed}.")
    steps = recorded_steps([data_path], map_name)
    base_win = sampled_win_rate(base, map_name, args.eval, args.seed + 100)
    agent_agree, joint_agree = agreement(base, steps, map_name)
    rows = [("base policy alone", f"{base_win:.3f}", f"{agent_agree:.3f}", f"{joint_agree:.3f}",
             "", "")]  # fmt: skip
    rows.append((f"rollout search C = {candidates}, H = {horizon} (the data)",
                 f"{np.mean(data.won):.3f}", "1", "1", "", ""))  # fmt: skip
    for setting in args.settings.split(","):
        epochs, lr, weight = [*setting.split(":"), "1"][:3]
        config = DistillConfig(epochs=int(epochs), lr=float(lr), changed_weight=float(weight),
                               eval_episodes=0)  # fmt: skip
        out = work / f"distill_e{epochs}_lr{lr}_w{weight}"
        started = time.perf_counter()
        record = distill(base, [data_path], out, config, progress=False)
        wall = time.perf_counter() - started
        curve = record["distilled"]["curve"]
        won = sampled_win_rate(out / "distilled.msgpack", map_name, args.eval, args.seed + 100)
        a, j = agreement(out / "distilled.msgpack", steps, map_name)
        weighted = f", changed decisions x{weight}" if float(weight) != 1 else ""
        rows.append((f"distilled, {epochs} epochs at lr {lr}{weighted}", f"{won:.3f}", f"{a:.3f}",
                     f"{j:.3f}", f"{curve[0]['nll']:.3f} -> {curve[-1]['nll']:.3f}",
                     f"{wall:.0f}"))  # fmt: skip
    text = "\n".join([
        "# One round of expert iteration (benchmarks/expert_iteration.py)", "",
        f"Map {map_name}, base `{base}`; machine {platform.machine()}, {os.cpu_count()} cpus, "
        f"jax {jax.__version__}. Win rates: sampled actions, {args.eval} episodes. Agreement: "
        "the policy's greedy action equals the search's on the recorded steps (per living "
        "agent-step; per joint action).", "", *lines, f"{len(steps['actions']):,} recorded steps.",
        "", "| policy | win rate | agent-step agreement | joint-action agreement | "
        "distillation nll | wall s |", "|---|---|---|---|---|---|",
        *[f"| {' | '.join(row)} |" for row in rows],
    ])  # fmt: skip
    print(text)
    Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
