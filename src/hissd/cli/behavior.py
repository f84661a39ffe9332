"""``hissd behavior ...``: the behaviour policies that make the datasets (train, export,
distill, summary, agreement)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hissd.cli.common import UserError, console, data_dir, family_argument, names


def cmd_behavior_train(args: argparse.Namespace) -> None:
    from hissd.benchmarks import SMAX, benchmark_of_task

    # a name no benchmark knows gets SMAX's error, which lists the map names
    benchmark = benchmark_of_task(args.map) or SMAX
    console().print(benchmark.train_behavior(
        args.map, args.out, seed=args.seed, steps=args.steps, init_from=args.init_from,
        target=args.target, overrides=args.overrides, resume=args.resume, learner=args.learner,
    ))  # fmt: skip


def cmd_behavior_distill(args: argparse.Namespace) -> None:
    from hissd.behavior.distill import DistillConfig, distill
    from hissd.config import apply_overrides

    config = apply_overrides(DistillConfig(), args.overrides)
    record = distill(args.init, args.data, args.out, config)
    curve, evaluation = record["distilled"]["curve"], record["evaluation"]
    won = f"; sampled win rate {evaluation['sampled_win_rate']:.3f}" if evaluation else ""
    console().print(
        f"distilled {record['distilled']['recorded_steps']:,} recorded steps in "
        f"{len(curve)} epochs (nll {curve[0]['nll']:.3f} -> {curve[-1]['nll']:.3f}){won}; "
        f"wrote {Path(args.out) / 'distilled.msgpack'}"
    )


def cmd_behavior_export(args: argparse.Namespace) -> None:
    from hissd.benchmarks import SMAX, benchmark_of_task
    from hissd.runs import CONFIG, read_json

    run = Path(args.run)
    config = read_json(run / CONFIG, "behaviour run config")["config"]
    # the run's task: a SMAX map ("map") or a MaMuJoCo task ("task", the SAC learner's)
    benchmark = benchmark_of_task(config.get("map") or config.get("task", "")) or SMAX
    options = {"medium_run": args.medium_run, "expert_only": args.expert_only,
               "keep_medium": args.keep_medium, "search": args.search,
               "max_return": args.max_return}  # fmt: skip
    console().print(benchmark.export_behavior(run, args.out, family=args.family,
                                              options=options))  # fmt: skip


def cmd_behavior_summary(args: argparse.Namespace) -> None:
    from hissd.behavior.policies import DEFAULT_POLICY_DIR
    from hissd.behavior.summary import summarise_policies
    from hissd.io import atomic_write_text

    policy_dir = Path(args.policies) if args.policies else DEFAULT_POLICY_DIR
    text = summarise_policies(policy_dir)
    atomic_write_text(policy_dir / "README.md", text)
    print(text, end="")


def cmd_behavior_agreement(args: argparse.Namespace) -> None:
    from rich.table import Table

    from hissd.behavior.agreement import agreement_matrix, write_agreement
    from hissd.behavior.families import family_of, require_family_policies
    from hissd.benchmarks import SMAX
    from hissd.envs import get_task_set

    if args.maps:
        maps, where = names(args.maps), ", ".join(names(args.maps))
    elif args.task_set:
        maps, where = list(get_task_set(args.task_set).source), args.task_set
    else:
        raise UserError("behavior agreement: give --task-set NAME or --maps MAP[,MAP...]")
    title = args.title or f"Greedy-action agreement of the expert behaviour policies ({where})"
    policies = args.policies or require_family_policies(args.family, maps)
    data = data_dir(args.data, args.family, [SMAX])
    result = agreement_matrix(maps, policies, data, episodes=args.episodes,
                              progress=True)  # fmt: skip
    result["family"] = args.family if not args.policies else family_of(Path(policies) / maps[0])
    paths = write_agreement(result, args.out, title)
    table = Table(title=f"{title}: rows policy A, columns data B", title_justify="left")
    table.add_column("policy A \\ data B")
    for b in maps:
        table.add_column(b, justify="right")
    for a in maps:
        table.add_row(a, *("-" if result["matrix"][a][b] is None
                           else f"{result['matrix'][a][b]:.3f}" for b in maps))  # fmt: skip
    screen = console()
    screen.print(table)
    living = ", ".join(f"{b} {result['living_agent_steps'][b]:,}" for b in maps)
    screen.print(f"living agent-steps of the data: {living}; wrote "
                  f"{', '.join(str(p) for p in paths.values())}")  # fmt: skip


def add_parsers(sub) -> None:
    behavior = sub.add_parser("behavior", help="behaviour policies (the data makers)")
    bsub = behavior.add_subparsers(dest="behavior_command", required=True, metavar="COMMAND")
    p = bsub.add_parser("train", help="train a behaviour policy on one map (PPO: MAT or "
                         "MAPPO) or MaMuJoCo task (SAC)")
    p.add_argument("--map", required=True, help="a SMAX map, or a MaMuJoCo task such as "
                   "halfcheetah-back-thigh (SAC)")  # fmt: skip
    p.add_argument("--learner", choices=("ppo", "episodes"), default="ppo",
                   help="ppo: auto-reset chunks, many updates per compiled call, agent=mat|mappo "
                   "(default); episodes: the earlier episode-batch MAPPO learner")  # fmt: skip
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=1_000_000, help="environment steps")
    p.add_argument("--init-from", help="start from this checkpoint (curriculum, any map)")
    p.add_argument("--target", type=float, help="stop once the sampled win rate (MaMuJoCo: "
                   "the sampled return) reaches it")  # fmt: skip
    p.add_argument("--out", help="run directory (default runs/behavior/MAP)")
    p.add_argument("--no-resume", dest="resume", action="store_false",
                   help="start afresh even if the run directory has a checkpoint")  # fmt: skip
    p.add_argument("overrides", nargs="*", metavar="key=value",
                   help="PPOConfig (or MappoConfig) overrides, e.g. agent=mappo hidden=128")
    p.set_defaults(func=cmd_behavior_train)
    p = bsub.add_parser("summary", help="write behavior_policies/README.md, a table of the runs")
    p.add_argument("--policies", help="behaviour policy directory (default: the ones "
                   "installed with hissd)")
    p.set_defaults(func=cmd_behavior_summary)
    p = bsub.add_parser("agreement", help="how alike the maps' experts play: the share of "
                        "map B's expert data on which map A's expert's greedy action is the "
                        "recorded one")  # fmt: skip
    p.add_argument("--task-set", help="its source maps")
    p.add_argument("--maps", help="comma-separated maps instead of a task set's sources")
    family_argument(p, "whose experts and expert data are compared")
    p.add_argument("--policies", help="behaviour policy directory holding MAP/expert.msgpack "
                   "(default: the family's)")  # fmt: skip
    p.add_argument("--data", help="dataset directory holding MAP/expert.h5 (default "
                   "data/FAMILY)")  # fmt: skip
    p.add_argument("--episodes", type=int, help="only the first N episodes of each dataset")
    p.add_argument("--out", required=True, help="directory for agreement.json, .md and .png")
    p.add_argument("--title", help="the report's title")
    p.set_defaults(func=cmd_behavior_agreement)
    p = bsub.add_parser("export", help="copy a run's expert and medium checkpoints for collection")
    p.add_argument("--run", required=True, help="training run directory")
    p.add_argument("--out", help="default src/hissd/behavior_policies/FAMILY/MAP (MaMuJoCo: "
                   "behavior_policies/TASK)")  # fmt: skip
    p.add_argument("--family", choices=("independent", "shared"), default="independent",
                   help="SMAX: the behaviour family exported into (default independent, "
                   "which takes only runs learnt on their map from random weights)")
    p.add_argument(
        "--medium-run",
        help="a from-scratch run of the same map for the medium checkpoint and replay "
        "(when RUN started from a neighbour's policy)",
    )
    p.add_argument("--expert-only", action="store_true",
                   help="export the expert alone (no medium checkpoint exists yet)")  # fmt: skip
    p.add_argument("--keep-medium", action="store_true",
                   help="replace only the expert of OUT, keeping the medium and medium-replay "
                   "exported there before (checked against the new expert's win rate)")
    p.add_argument("--search", metavar="C,H",
                   help="collect the expert data with rollout search over the expert policy: "
                   "C candidate joint actions per step, each scored by an H-step simulated "
                   "rollout (reads the environment state; the cards say so)")  # fmt: skip
    p.add_argument("--max-return", type=float, default=3050.0,
                   help="MaMuJoCo: the expert is the best re-evaluated checkpoint at or below "
                   "this return (the paper's HalfCheetah data average 2,000-3,050); -1: the "
                   "best")  # fmt: skip
    p.set_defaults(func=cmd_behavior_export)

    p = bsub.add_parser("distill", help="behaviour-clone a PPO-learner checkpoint on datasets "
                        "of its map (expert iteration: imitate the search's data)")
    p.add_argument("--init", required=True, help="a PPO-learner checkpoint (ckpt_*.msgpack)")
    p.add_argument("--data", required=True, action="append",
                   help="an HDF5 dataset of the checkpoint's map (repeatable)")
    p.add_argument("--out", required=True, help="directory for distilled.msgpack and .json")
    p.add_argument("overrides", nargs="*", metavar="key=value",
                   help="DistillConfig overrides, e.g. epochs=20 lr=1e-4")
    p.set_defaults(func=cmd_behavior_distill)
