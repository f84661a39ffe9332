"""The ``hissd`` command line: one subcommand per step of the workflow.

Heavy imports (JAX, jaxmarl) happen inside the subcommands, so ``hissd --help`` is quick.
Errors a user can fix (an unknown map, a bad file) end the program with one line on
stderr and exit status 2, not a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from hissd.errors import HissdError


class UserError(HissdError):
    """A command-line usage error, reported as one line."""


def _console():
    from rich.console import Console

    return Console()


# ---------------------------------------------------------------------------------- tasks
def cmd_tasks(args: argparse.Namespace) -> None:
    from rich.table import Table

    from hissd.envs import TASK_SETS, get_task_set

    names = [args.task_set] if args.task_set else list(TASK_SETS)
    console = _console()
    for name in names:
        task_set = get_task_set(name)
        if task_set.kind == "mamujoco":
            console.print(_mujoco_tasks_table(task_set))
            continue
        table = Table(title=f"task set {name}", title_justify="left")
        for column in ("map", "split", "allies", "enemies", "obs size", "state size", "actions"):
            table.add_column(column, justify="left" if column in ("map", "split") else "right")
        for spec in task_set.maps():
            table.add_row(
                spec.name,
                "source" if task_set.is_source(spec.name) else "unseen",
                str(spec.num_allies),
                str(spec.num_enemies),
                str(spec.obs_size),
                str(spec.state_size),
                str(spec.num_actions),
            )
        console.print(table)


def _mujoco_tasks_table(task_set):
    from rich.table import Table

    table = Table(title=f"task set {task_set.name} (MaMuJoCo, continuous actions)",
                  title_justify="left")  # fmt: skip
    for column in ("task", "split", "agents", "disabled", "obs sizes", "state size",
                   "action dims", "episode limit"):  # fmt: skip
        table.add_column(column, justify="left" if column in ("task", "split", "disabled")
                         else "right")  # fmt: skip
    for spec in task_set.mujoco_tasks():
        table.add_row(
            spec.name, "source" if task_set.is_source(spec.name) else "unseen",
            str(spec.num_agents), spec.disabled_name or "none",
            "/".join(map(str, spec.obs_sizes)), str(spec.state_size),
            "/".join(map(str, spec.action_dims)), str(spec.episode_limit),
        )  # fmt: skip
    return table


# ------------------------------------------------------------------------------- evaluate
def _results_table(title: str, results, task_set=None):
    from rich.table import Table

    table = Table(title=title, title_justify="left")
    for column in ("map", "split", "win rate", "return", "length", "episodes"):
        table.add_column(column, justify="left" if column in ("map", "split") else "right")
    for name, r in results.items():
        split = "" if task_set is None else ("source" if task_set.is_source(name) else "unseen")
        table.add_row(
            name, split, f"{r.win_rate:.3f}", f"{r.mean_return:.3f}",
            f"{r.mean_length:.1f}", str(r.episodes),
        )  # fmt: skip
    return table


def _results_markdown(title: str, summary: dict) -> str:
    lines = [f"# {title}", "", "| map | win rate | return | length | episodes |"]
    lines.append("|---|---|---|---|---|")
    for name, r in summary["tasks"].items():
        lines.append(
            f"| {name} | {r['win_rate']:.3f} | {r['mean_return']:.3f} | "
            f"{r['mean_length']:.1f} | {r['episodes']} |"
        )
    for split in ("source", "unseen"):
        if f"{split}_win_rate" in summary:
            lines.append(f"\n{split} average win rate: {summary[f'{split}_win_rate']:.3f}")
    return "\n".join(lines) + "\n"


def cmd_evaluate(args: argparse.Namespace) -> None:
    if args.env == "smac":
        return _evaluate_sc2(args)
    if args.checkpoint:
        return _evaluate_checkpoint(args)
    from hissd.envs import get_map, get_task_set
    from hissd.evaluation import evaluate_tasks, summarise
    from hissd.io import atomic_write_text, provenance, write_json
    from hissd.policy import scripted_policy

    task_set = get_task_set(args.task_set) if args.task_set else None
    if task_set is not None and task_set.kind == "mamujoco":
        return _evaluate_mamujoco(args, task_set)
    if args.policy == "zero":
        raise UserError("evaluate --policy zero: a continuous policy, for MaMuJoCo task sets "
                        "(--task-set halfcheetah)")  # fmt: skip
    if args.maps:
        tasks = [m.strip() for m in args.maps.split(",") if m.strip()]
    elif task_set is not None:
        tasks = list(task_set.tasks)
    else:
        raise UserError("evaluate: give --task-set NAME or --maps MAP[,MAP...]")
    for name in tasks:
        get_map(name)  # fail on an unknown name before compiling anything

    def policy_for(spec):
        return scripted_policy(args.policy, spec)

    results = evaluate_tasks(policy_for, None, tasks, args.episodes, args.seed, greedy=True)
    title = f"{args.policy} policy, {args.episodes} episodes per task, seed {args.seed}"
    console = _console()
    console.print(_results_table(title, results, task_set))
    summary = summarise(task_set, results)
    for split in ("source", "unseen"):
        if f"{split}_win_rate" in summary:
            console.print(f"{split} average win rate: {summary[f'{split}_win_rate']:.3f}")
    if args.out:
        out = Path(args.out)
        record = {
            "policy": args.policy,
            "task_set": args.task_set,
            "episodes": args.episodes,
            "seed": args.seed,
            **summary,
            "provenance": provenance(),
        }
        write_json(out / "evaluation.json", record)
        atomic_write_text(out / "evaluation.md", _results_markdown(title, summary))
        console.print(f"wrote {out / 'evaluation.json'} and {out / 'evaluation.md'}")


def _evaluate_mamujoco(args: argparse.Namespace, task_set) -> None:
    """``hissd evaluate --task-set halfcheetah --policy random|zero``: the reference
    policies on every task (learned continuous policies come with phase 2 of issue 15)."""
    from hissd.continuous_policy import reference_policy
    from hissd.evaluation import summarise
    from hissd.evaluation_mamujoco import evaluate_mujoco_tasks
    from hissd.io import atomic_write_text, provenance, write_json

    if args.checkpoint or args.maps:
        raise UserError(f"evaluate --task-set {task_set.name}: only --policy random|zero "
                        "(no trained continuous methods yet; --maps names SMAX maps)")
    name = args.policy
    if name == "heuristic":
        raise UserError(f"evaluate --task-set {task_set.name}: --policy random or zero (the "
                        "SMAX heuristic has no MaMuJoCo counterpart)")  # fmt: skip
    specs = task_set.mujoco_tasks()
    policy = reference_policy(name, specs[0])
    results = evaluate_mujoco_tasks(policy, None, task_set.tasks, args.episodes, args.seed,
                                    episode_limit=args.episode_limit)  # fmt: skip
    title = f"{name} policy, {args.episodes} episodes per task, seed {args.seed}"
    console = _console()
    console.print(_results_table(title, results, task_set))
    summary = summarise(task_set, results)
    for split in ("source", "unseen"):
        if f"{split}_return" in summary:
            console.print(f"{split} average return: {summary[f'{split}_return']:.1f}")
    if args.out:
        out = Path(args.out)
        record = {"policy": name, "task_set": task_set.name, "episodes": args.episodes,
                  "seed": args.seed, **summary, "provenance": provenance()}  # fmt: skip
        write_json(out / "evaluation.json", record)
        atomic_write_text(out / "evaluation.md", _results_markdown(title, summary))
        console.print(f"wrote {out / 'evaluation.json'} and {out / 'evaluation.md'}")


# ------------------------------------------------------------------------------- behavior
def cmd_behavior_train(args: argparse.Namespace) -> None:
    from hissd.config import apply_overrides
    from hissd.envs import get_map
    from hissd.envs.mamujoco import is_mujoco_task

    if is_mujoco_task(args.map):
        return _behavior_train_sac(args)
    get_map(args.map)
    if args.learner == "ppo":
        from hissd.behavior.ppo import PPOConfig as Config
        from hissd.behavior.ppo import train
    else:
        from hissd.behavior.mappo import MappoConfig as Config
        from hissd.behavior.mappo import train
    config = Config(
        map=args.map, seed=args.seed, total_env_steps=args.steps, init_from=args.init_from,
        target_win_rate=args.target,
    )  # fmt: skip
    config = apply_overrides(config, args.overrides)
    out = Path(args.out or f"runs/behavior/{args.map}")
    summary = train(config, out, resume=args.resume)
    best = summary["best"]
    _console().print(
        f"{args.map}: {summary['updates']} updates, {summary['env_steps']:,} env steps, "
        f"{summary['wall_s'] / 60:.1f} min; best sampled win rate {best['sampled_win_rate']:.3f} "
        f"(greedy {best['greedy_win_rate']:.3f}) at update {best['update']}; wrote {out}"
    )


def _behavior_train_sac(args: argparse.Namespace) -> None:
    """``hissd behavior train --map halfcheetah-...``: the SAC learner (hissd.behavior.sac);
    ``--target`` is a return there."""
    from hissd.behavior.sac import SACConfig, train
    from hissd.config import apply_overrides

    config = SACConfig(task=args.map, seed=args.seed, total_env_steps=args.steps,
                       init_from=args.init_from, target_return=args.target)  # fmt: skip
    config = apply_overrides(config, args.overrides)
    out = Path(args.out or f"runs/behavior/sac_{args.map}")
    summary = train(config, out, resume=args.resume)
    best = summary["best"]
    _console().print(
        f"{args.map}: {summary['updates']:,} updates, {summary['env_steps']:,} env steps, "
        f"{summary['wall_s'] / 60:.1f} min; best sampled return {best['sampled_return']:,.0f} "
        f"(greedy {best['greedy_return']:,.0f}) at {best['env_steps']:,} steps; wrote {out}"
    )


def cmd_behavior_distill(args: argparse.Namespace) -> None:
    from hissd.behavior.distill import DistillConfig, distill
    from hissd.config import apply_overrides

    config = apply_overrides(DistillConfig(), args.overrides)
    record = distill(args.init, args.data, args.out, config)
    curve, evaluation = record["distilled"]["curve"], record["evaluation"]
    won = f"; sampled win rate {evaluation['sampled_win_rate']:.3f}" if evaluation else ""
    _console().print(
        f"distilled {record['distilled']['recorded_steps']:,} recorded steps in "
        f"{len(curve)} epochs (nll {curve[0]['nll']:.3f} -> {curve[-1]['nll']:.3f}){won}; "
        f"wrote {Path(args.out) / 'distilled.msgpack'}"
    )


def cmd_behavior_export(args: argparse.Namespace) -> None:
    from hissd.behavior.export import export_behavior
    from hissd.behavior.families import family_policy_dir
    from hissd.behavior.policies import select_checkpoints
    from hissd.runs import read_json

    run = Path(args.run)
    config = read_json(run / "config.json", "behaviour run config")["config"] if (
        run / "config.json").exists() else {}
    if "task" in config:  # a SAC run of a MaMuJoCo task
        return _behavior_export_sac(args)
    out_dir = (Path(args.out) if args.out
               else family_policy_dir(args.family) / config.get("map", run.name))  # fmt: skip
    search = None
    if args.search:
        try:
            candidates, horizon = (int(x) for x in args.search.split(","))
        except ValueError:
            raise HissdError(f"--search {args.search!r}: expected CANDIDATES,HORIZON, "
                             "e.g. 8,24") from None  # fmt: skip
        search = {"candidates": candidates, "horizon": horizon}
    out = export_behavior(run, out_dir, medium_run=args.medium_run, expert_only=args.expert_only,
                          search=search, keep_medium=args.keep_medium)  # fmt: skip
    chosen = select_checkpoints(out)  # what was exported
    medium = ("no medium" if chosen.medium is None
              else f"medium {chosen.medium.name} (win {chosen.medium_win_rate:.3f})")  # fmt: skip
    searched = json.loads((out / "behavior.json").read_text()).get("search")
    data = (f", its data with search {searched['candidates']},{searched['horizon']} win "
            f"{searched['win_rate']:.3f}" if searched else "")  # fmt: skip
    _console().print(
        f"{chosen.map}: expert {chosen.expert.name} (win {chosen.expert_win_rate:.3f}{data}), "
        f"{medium} -> {out}"
    )


def _behavior_export_sac(args: argparse.Namespace) -> None:
    from hissd.behavior.export_sac import export_sac_run

    out = export_sac_run(args.run, args.out, medium_run=args.medium_run,
                         max_return=None if args.max_return < 0 else args.max_return)
    meta = json.loads((out / "behavior.json").read_text())
    expert, medium = meta["expert"], meta["medium"]
    _console().print(
        f"{meta['map']}: expert {expert['reevaluated_return']:,.0f} at {expert['env_steps']:,} "
        f"steps, medium {medium['reevaluated_return']:,.0f} at {medium['env_steps']:,} steps "
        f"(32 re-evaluated episodes each) -> {out}"
    )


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
    from hissd.envs import get_task_set

    if args.maps:
        maps, where = _names(args.maps), ", ".join(_names(args.maps))
    elif args.task_set:
        maps, where = list(get_task_set(args.task_set).source), args.task_set
    else:
        raise UserError("behavior agreement: give --task-set NAME or --maps MAP[,MAP...]")
    title = args.title or f"Greedy-action agreement of the expert behaviour policies ({where})"
    policies = args.policies or require_family_policies(args.family, maps)
    data = _data_dir(args.data, args.family, ["smax"])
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
    console = _console()
    console.print(table)
    living = ", ".join(f"{b} {result['living_agent_steps'][b]:,}" for b in maps)
    console.print(f"living agent-steps of the data: {living}; wrote "
                  f"{', '.join(str(p) for p in paths.values())}")  # fmt: skip


# --------------------------------------------------------------------------------- report
def cmd_report(args: argparse.Namespace) -> None:
    from hissd.experiments import load_runs, write_report

    runs = load_runs(args.results)
    if not runs:
        raise UserError(f"{args.results}: no finished runs (no summary.json) under it")
    paths = write_report(runs, args.out or args.results, reps=args.reps)
    print(paths["markdown"].read_text())
    print(f"wrote {', '.join(str(p) for p in paths.values())} ({len(runs)} runs)")


# ---------------------------------------------------------------------------------- sweep
def _names(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def _seeds(text: str) -> list[int]:
    """``5`` means seeds 0-4; ``0,3,7`` those seeds."""
    try:
        seeds = [int(x) for x in _names(text)] if "," in text else list(range(int(text)))
    except ValueError:
        seeds = []
    if not seeds or min(seeds) < 0:  # "--seeds 0" would otherwise run nothing, silently
        raise UserError(f"--seeds {text!r}: expected a count of at least 1 (5: seeds 0-4) or "
                        "a list of seeds (0,3,7; one seed: 3,)")  # fmt: skip
    return seeds


def cmd_sweep(args: argparse.Namespace) -> None:
    from hissd.data import QUALITIES
    from hissd.envs import get_task_set
    from hissd.experiments import load_runs, write_report
    from hissd.experiments.sweep import ensure_datasets, make_grid, run_sweep

    qualities = list(QUALITIES) if args.qualities == "all" else _names(args.qualities)
    seeds = _seeds(args.seeds)
    specs = make_grid(_names(args.methods), _names(args.task_sets), qualities, seeds,
                      args.config, args.overrides)  # fmt: skip
    console = _console()
    kinds = [get_task_set(name).kind for name in _names(args.task_sets)]
    data_dir = _data_dir(args.data, args.family, kinds)
    ensure_datasets(specs, data_dir, episodes=args.episodes, collect=not args.no_collect,
                    console=console, family=args.family)  # fmt: skip
    results = Path(args.results)
    console.print(f"sweep: {len(specs)} runs into {results}")
    sweep_info = {"methods": _names(args.methods), "task_sets": _names(args.task_sets),
                  "qualities": qualities, "seeds": seeds, "config": args.config,
                  "overrides": list(args.overrides), "family": args.family,
                  "data": data_dir}  # fmt: skip
    run_sweep(specs, results, data_dir, lanes=args.lanes, ray_address=args.ray,
              sweep_info=sweep_info, allow_other_data=args.allow_other_data)  # fmt: skip
    if not args.no_report:
        paths = write_report(load_runs(results), results)
        console.print(f"report: {paths['markdown']}")


# ----------------------------------------------------------------------------------- demo
def cmd_demo(args: argparse.Namespace) -> None:
    from hissd.experiments.demo import run_demo

    run_demo(args.out or ("runs/demo-tiny" if args.tiny else "runs/demo"), tiny=args.tiny,
             family=args.family)


# ----------------------------------------------------------------------------------- data
def _data_dir(given: str | None, family: str, kinds: Sequence[str]) -> str:
    """``--data``/``--out`` if given, else ``data/<family>`` for SMAX task sets (the two
    behaviour families' files of a map must not overwrite each other) and ``data`` for
    MaMuJoCo ones (their behaviour policies are in no family)."""
    from hissd.behavior.families import family_data_dir

    if given:
        return given
    if set(kinds) == {"mamujoco"}:
        return "data"
    if "mamujoco" in kinds:
        raise UserError("SMAX and MaMuJoCo task sets in one call need --data DIR: their "
                        "default directories differ (data/FAMILY and data)")  # fmt: skip
    return str(family_data_dir(family))


# "random": uniform-random data, MaMuJoCo task sets only (D4RL's quality of that name)
QUALITY_CHOICES = ("expert", "medium", "medium-expert", "medium-replay", "all", "random")


def cmd_data_collect(args: argparse.Namespace) -> None:
    from hissd.behavior.collect import collect_quality
    from hissd.behavior.families import require_family_policies
    from hissd.data import QUALITIES
    from hissd.envs import get_map, get_task_set

    if not args.task_set and args.maps:
        args.task_set = _mujoco_task_set_of(_names(args.maps))
    if args.task_set and get_task_set(args.task_set).kind == "mamujoco":
        args.out = _data_dir(args.out, args.family, ["mamujoco"])
        return _collect_mamujoco(args)
    if args.quality == "random":
        raise UserError("data collect --quality random: MaMuJoCo task sets only "
                        "(--task-set halfcheetah)")  # fmt: skip
    if args.maps:
        tasks = [m.strip() for m in args.maps.split(",") if m.strip()]
    elif args.task_set:
        tasks = list(get_task_set(args.task_set).source)
    else:
        raise UserError("data collect: give --task-set NAME or --maps MAP[,MAP...]")
    for name in tasks:
        get_map(name)
    qualities = QUALITIES if args.quality == "all" else (args.quality,)
    policies = (Path(args.policies) if args.policies
                else require_family_policies(args.family, tasks))  # fmt: skip
    out = _data_dir(args.out, args.family, ["smax"])
    console = _console()
    for task in tasks:
        for quality in qualities:
            path = collect_quality(task, quality, out, policies, args.episodes or 2000,
                                   args.seed)  # fmt: skip
            console.print(f"wrote {path}")


def _mujoco_task_set_of(tasks: Sequence[str]) -> str | None:
    """The MaMuJoCo task set holding every one of ``tasks`` (``--maps`` without
    ``--task-set``), or None when they are SMAX maps; a mix is refused."""
    from hissd.envs import TASK_SETS
    from hissd.envs.mamujoco import is_mujoco_task

    mujoco = [t for t in tasks if is_mujoco_task(t)]
    if not mujoco:
        return None
    if len(mujoco) != len(tasks):
        smax = ", ".join(t for t in tasks if t not in mujoco)
        raise UserError(f"data collect --maps: {smax} and {', '.join(mujoco)} are SMAX maps "
                        "and MaMuJoCo tasks; collect them in separate calls")  # fmt: skip
    for task_set in TASK_SETS.values():
        if task_set.kind == "mamujoco" and set(tasks) <= set(task_set.tasks):
            return task_set.name
    raise UserError(f"data collect --maps: no MaMuJoCo task set holds all of {', '.join(tasks)}")


def _collect_mamujoco(args: argparse.Namespace) -> None:
    """``hissd data collect --task-set halfcheetah --quality Q``: the committed SAC
    behaviour policies' data (expert, medium, medium-expert, all of them) or uniform-random
    data of every source task."""
    from hissd.behavior.collect_mamujoco import (
        BEHAVIOUR_QUALITIES,
        DEFAULT_EPISODES,
        collect_behaviour_dataset,
        collect_reference_dataset,
    )
    from hissd.behavior.policies import DEFAULT_POLICY_DIR
    from hissd.envs import get_task_set

    qualities = BEHAVIOUR_QUALITIES if args.quality == "all" else (args.quality,)
    if args.quality == "medium-replay":
        raise UserError(f"data collect --task-set {args.task_set}: no medium-replay for "
                        "MaMuJoCo (expert, medium, medium-expert, random)")  # fmt: skip
    task_set = get_task_set(args.task_set)
    episodes = args.episodes or DEFAULT_EPISODES
    tasks = _names(args.maps) if args.maps else list(task_set.source)
    specs = {spec.name: spec for spec in task_set.mujoco_tasks()}
    console = _console()
    for task in tasks:
        if task not in specs:
            raise UserError(f"data collect: {task!r} is not a task of {task_set.name}")
        spec = specs[task]
        if args.episode_limit:
            spec = spec.with_episode_limit(args.episode_limit)
        for quality in qualities:
            if quality == "random":
                path = collect_reference_dataset(spec, args.out, "random", episodes,
                                                 args.seed)  # fmt: skip
            else:
                path = collect_behaviour_dataset(spec, quality, args.out,
                                                 args.policies or DEFAULT_POLICY_DIR,
                                                 episodes, args.seed)  # fmt: skip
            console.print(f"wrote {path}")


def cmd_data_card(args: argparse.Namespace) -> None:
    from hissd.data import read_dataset
    from hissd.data.cards import dataset_card, write_card

    data, info = read_dataset(args.path)
    print(dataset_card(data, info, args.path))
    if not args.no_write:
        write_card(data, info, args.path)


def cmd_data_list(args: argparse.Namespace) -> None:
    import json

    import h5py
    from rich.table import Table

    def number(value, spec):
        return "n/a" if value is None else format(value, spec)

    root = Path(args.dir)
    table = Table(title=f"datasets under {root}", title_justify="left")
    for column in ("file", "task", "quality", "episodes", "return", "win rate", "length"):
        left = column in ("file", "task", "quality")
        table.add_column(column, justify="left" if left else "right")
    for path in sorted(root.rglob("*.h5")):
        if "replay" in path.parts:
            continue
        name = str(path.relative_to(root))
        try:
            with h5py.File(path, "r") as f:
                attrs = {k: v.decode() if isinstance(v, bytes) else v for k, v in f.attrs.items()}
            summary = json.loads(attrs.get("summary", "null")) or {}
        except (OSError, ValueError):
            table.add_row(name, "unreadable", "", "", "", "", "")
            continue
        table.add_row(
            name, str(attrs.get("task", "?")), str(attrs.get("quality", "?")),
            number(summary.get("num_episodes"), "d"), number(summary.get("return_mean"), ".3f"),
            number(summary.get("win_rate"), ".3f"), number(summary.get("length_mean"), ".1f"),
        )  # fmt: skip
    _console().print(table)


# ---------------------------------------------------------------------------------- train
def cmd_train(args: argparse.Namespace) -> None:
    from hissd.data.catalog import parse_data_option
    from hissd.envs import get_task_set
    from hissd.methods import build
    from hissd.training import train

    task_set = get_task_set(args.task_set)
    data_format, data_dir = parse_data_option(_data_dir(args.data, args.family,
                                                        [task_set.kind]))  # fmt: skip
    method, config = build(
        args.method, args.config, args.overrides,
        task_set=args.task_set, quality=args.quality, seed=args.seed, data_dir=data_dir,
        data_format=data_format, source_maps=tuple(_names(args.maps or "")),
    )  # fmt: skip
    where = args.task_set + ("-smac" if data_format == "pymarl" else "")
    out = Path(args.out or f"runs/{args.method}/{where}/{args.quality}/seed{args.seed}")
    summary = train(method, config, out, resume=args.resume)
    _results_from_summary(summary, task_set)
    if "evaluation" in summary:
        _console().print(f"evaluation {summary['evaluation']}")
    _console().print(f"wrote {out}")


def _results_from_summary(summary: dict, task_set) -> None:
    from rich.table import Table

    if not summary["final"]:
        return
    table = Table(title=f"{summary['method']} on {task_set.name}, final policy",
                  title_justify="left")  # fmt: skip
    for column in ("map", "split", "win rate", "return", "length"):
        table.add_column(column, justify="left" if column in ("map", "split") else "right")
    for name, r in summary["final"].items():
        split = "source" if task_set.is_source(name) else "unseen"
        table.add_row(name, split, f"{r['win_rate']:.3f}", f"{r['mean_return']:.3f}",
                      f"{r['mean_length']:.1f}")  # fmt: skip
    _console().print(table)


def _evaluate_checkpoint(args: argparse.Namespace) -> None:
    from hissd.data.continuous import MAMUJOCO_LAYOUT
    from hissd.data.episodes import SMAX_LAYOUT
    from hissd.envs import get_map, get_task_set
    from hissd.evaluation import evaluate_tasks, summarise
    from hissd.methods import load_trained_policy
    from hissd.runs import CONFIG, read_json
    from hissd.training import run_layout

    run = Path(args.checkpoint)
    mujoco = run_layout(read_json(run / CONFIG, "config of a training run")) == MAMUJOCO_LAYOUT
    method, params, record = load_trained_policy(run, MAMUJOCO_LAYOUT if mujoco else SMAX_LAYOUT)
    task_set = get_task_set(record["train_config"]["task_set"])
    tasks = _names(args.maps) if args.maps else list(task_set.tasks)
    if mujoco:
        from hissd.evaluation_mamujoco import evaluate_mujoco_tasks

        results = evaluate_mujoco_tasks(method.policy, params, tasks, args.episodes, args.seed,
                                        episode_limit=args.episode_limit)  # fmt: skip
    else:
        for name in tasks:
            get_map(name)
        results = evaluate_tasks(method.policy, params, tasks, args.episodes, args.seed)
    title = f"{record['method']} checkpoint {run}, {args.episodes} episodes per task"
    _console().print(_results_table(title, results, task_set))
    summary = summarise(task_set, results)
    if args.out:
        from hissd.io import provenance, write_json

        write_json(Path(args.out) / "evaluation.json",
                   {"checkpoint": str(run), **summary, "provenance": provenance()})  # fmt: skip


def _evaluate_sc2(args: argparse.Namespace) -> None:
    from hissd.envs import get_task_set
    from hissd.envs.smac_layout import SMAC_LAYOUT, get_smac_map
    from hissd.methods import read_run_config
    from hissd.sc2 import evaluate_on_sc2
    from hissd.training import TrainConfig

    if not args.checkpoint:
        raise UserError("evaluate --env smac: give --checkpoint RUN, a run trained on SMAC "
                        "data (`hissd train --data pymarl:DIR`)")  # fmt: skip
    run = Path(args.checkpoint)
    record = read_run_config(run, SMAC_LAYOUT)  # a SMAX policy cannot act in StarCraft II
    # a field a record lacks has its default (hissd.runs.config_differences)
    task_set = get_task_set(record["train_config"].get("task_set", TrainConfig.task_set))
    tasks = _names(args.maps) if args.maps else list(task_set.tasks)
    for name in tasks:
        get_smac_map(name)
    results = evaluate_on_sc2(run, tasks, args.episodes, args.seed, args.workers)
    title = f"{record['method']} checkpoint {run} on StarCraft II, {args.episodes} episodes"
    _console().print(_results_table(title, results, task_set))
    if args.out:
        from hissd.evaluation import summarise
        from hissd.io import provenance, write_json

        write_json(Path(args.out) / "evaluation.json",
                   {"checkpoint": str(run), "env": "smac", **summarise(task_set, results),
                    "provenance": provenance()})  # fmt: skip


# --------------------------------------------------------------------------- skills, replay
def cmd_skills(args: argparse.Namespace) -> None:
    from hissd.experiments.skills import skill_figures

    out = Path(args.out) if args.out else Path(args.checkpoint) / "skills"
    paths = skill_figures(args.checkpoint, _names(args.maps), out, args.episodes, args.seed)
    print(f"wrote {', '.join(str(p) for p in paths.values())}")


def cmd_replay(args: argparse.Namespace) -> None:
    from hissd.experiments.battle_gif import replay_gif

    out = Path(args.out) if args.out else Path(args.checkpoint) / f"replay_{args.map}.gif"
    path, episode = replay_gif(args.checkpoint, args.map, out, args.seed, args.fps)
    outcome = "won" if episode["won"] else "lost"
    print(f"{args.map}: {outcome} in {episode['length']} steps; wrote {path}")


# ----------------------------------------------------------------------------------- main
def _family_argument(p: argparse.ArgumentParser, what: str = "whose policies collect") -> None:
    from hissd.behavior.families import DEFAULT_FAMILY, FAMILIES

    p.add_argument("--family", choices=tuple(FAMILIES), default=DEFAULT_FAMILY,
                   help=f"behaviour-policy family {what} (default {DEFAULT_FAMILY}): "
                   + "; ".join(f"{name}: {text}" for name, text in FAMILIES.items()))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hissd",
        description="Offline multi-task MARL with hierarchical skills (HiSSD) on SMAX.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("tasks", help="list the task sets: maps, sizes, source/unseen")
    p.add_argument("--task-set", help="show only this task set")
    p.set_defaults(func=cmd_tasks)

    p = sub.add_parser("evaluate", help="evaluate a policy on a task set or on maps by name")
    p.add_argument("--policy", choices=("heuristic", "random", "zero"), default="heuristic",
                   help="heuristic (SMAX) or random; MaMuJoCo sets: random or zero")  # fmt: skip
    p.add_argument("--checkpoint", help="a training run directory: evaluate its policy instead")
    p.add_argument("--task-set", help="evaluate every source and unseen task of this set")
    p.add_argument("--maps", help="comma-separated map names (any size, e.g. 20m_vs_22m)")
    p.add_argument("--episodes", type=int, default=32, help="parallel episodes per task")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="directory for evaluation.json and evaluation.md")
    p.add_argument("--env", choices=("smax", "smac"), default="smax",
                   help="smax (default); smac: a SMAC-trained --checkpoint on StarCraft II "
                   "(needs the [smac] extra and the game; untested in CI)")  # fmt: skip
    p.add_argument("--workers", type=int, default=1,
                   help="--env smac: StarCraft II processes sharing each map's episodes")
    p.add_argument("--episode-limit", type=int,
                   help="MaMuJoCo sets: steps per episode (default the task's, 1000)")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("train", help="train an offline method on a task set's source data")
    p.add_argument("--method", default="hissd")
    p.add_argument("--task-set", default="marine-hard")
    p.add_argument("--quality", default="expert",
                   choices=("expert", "medium", "medium-expert", "medium-replay", "random"),
                   help="random: MaMuJoCo sets only")  # fmt: skip
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--config", default="small", help="preset: paper, small or tiny")
    _family_argument(p, "whose data (default directory data/FAMILY)")
    p.add_argument("--data", metavar="[pymarl:]DIR",
                   help="DIR/MAP/QUALITY.h5, our files (default data/FAMILY for SMAX task "
                   "sets, data for MaMuJoCo); pymarl:DIR, the "
                   "authors' ODIS tree DIR/MAP/QUALITY/part_*.h5 of SMAC observations (the "
                   "run then skips SMAX evaluation: `hissd evaluate --env smac`)")  # fmt: skip
    p.add_argument("--maps", help="comma-separated maps to train on instead of the task "
                   "set's source tasks")  # fmt: skip
    p.add_argument("--out", help="run directory (default runs/METHOD/SET/QUALITY/seedN)")
    p.add_argument("--resume", action="store_true", help="continue from the run's checkpoint")
    p.add_argument("overrides", nargs="*", metavar="key=value",
                   help="trainer or method config overrides, e.g. updates=500 dim=32")  # fmt: skip
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("report", help="paper-style tables (mean ± std over seeds) of finished runs")
    p.add_argument("results", help="directory holding run directories (with summary.json)")
    p.add_argument("--out", help="where the report files go (default: RESULTS)")
    p.add_argument("--reps", type=int, default=2_000,
                   help="bootstrap replications of the confidence intervals")  # fmt: skip
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("skills", help="t-SNE of a HiSSD run's common and task-specific skills")
    p.add_argument("--checkpoint", required=True, help="a HiSSD training run directory")
    p.add_argument("--maps", default="3m,4m,5m,10m,12m", help="comma-separated maps")
    p.add_argument("--episodes", type=int, default=8, help="greedy episodes per map")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="directory for the PNGs and skills.json (default RUN/skills)")
    p.set_defaults(func=cmd_skills)

    p = sub.add_parser("replay", help="an animated GIF of one greedy episode of a trained policy")
    p.add_argument("--checkpoint", required=True, help="a training run directory")
    p.add_argument("--map", required=True, help="any map, e.g. 10m_vs_11m")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--fps", type=int, default=8)
    p.add_argument("--out", help="GIF path (default RUN/replay_MAP.gif)")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("demo", help="the main job on the built-in default: data, HiSSD vs "
                       "BC-t on Marine-Hard, report (about half an hour on 2 cores)")  # fmt: skip
    p.add_argument("--tiny", action="store_true", help="tiny data and updates (about 2 minutes)")
    _family_argument(p, "whose policies make the demo's data")
    p.add_argument("--out", help="output directory (default runs/demo or runs/demo-tiny)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("sweep", help="train a grid of methods x task sets x qualities x seeds")
    p.add_argument("--methods", default="hissd,bc-t,odis", help="comma-separated method names")
    p.add_argument("--task-sets", default="marine-hard", help="comma-separated task sets")
    p.add_argument("--qualities", default="expert", help="comma-separated, or all")
    p.add_argument("--seeds", default="3", help="a count (5: seeds 0-4) or a list (0,3,7)")
    p.add_argument("--config", default="small", help="preset: paper, small, tiny or demo")
    p.add_argument("--results", default="runs/sweep", help="results directory (one per sweep)")
    _family_argument(p, "whose data the runs train on; missing data is collected from its "
                     "policies")
    p.add_argument("--data", help="dataset directory (default data/FAMILY for SMAX task sets, "
                   "data for MaMuJoCo); missing data is collected")  # fmt: skip
    p.add_argument("--episodes", type=int, default=2000, help="episodes per collected dataset")
    p.add_argument("--no-collect", action="store_true", help="fail instead of collecting data")
    p.add_argument("--lanes", type=int, help="parallel local runs (default: one per CPU core)")
    p.add_argument("--ray", metavar="ADDRESS", help="submit the runs to this Ray cluster")
    p.add_argument("--no-report", action="store_true", help="do not write the report at the end")
    p.add_argument("--allow-other-data", action="store_true",
                   help="keep finished runs trained on another version of a dataset (the "
                   "same task's episodes collected elsewhere); the report says which run "
                   "trained on which")  # fmt: skip
    p.add_argument("overrides", nargs="*", metavar="key=value", help="overrides for every run")
    p.set_defaults(func=cmd_sweep)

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
    _family_argument(p, "whose experts and expert data are compared")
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

    data = sub.add_parser("data", help="offline datasets: collect, card, list")
    dsub = data.add_subparsers(dest="data_command", required=True, metavar="COMMAND")
    p = dsub.add_parser("collect", help="collect datasets of the source tasks of a task set")
    p.add_argument("--task-set")
    p.add_argument("--maps", help="comma-separated maps (or MaMuJoCo tasks, whose task set is "
                   "then found) instead of a task set's sources")  # fmt: skip
    p.add_argument("--quality", choices=QUALITY_CHOICES, default="expert")
    p.add_argument("--episodes", type=int, help="episodes per dataset (default: 2000 on "
                   "SMAX, 100 of 1000 steps on MaMuJoCo, as in the paper)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0)
    _family_argument(p)
    p.add_argument("--out", help="dataset directory (default data/FAMILY for SMAX, data for "
                   "MaMuJoCo)")  # fmt: skip
    p.add_argument("--policies", help="behaviour policy directory holding MAP/expert.msgpack "
                   "(default: the family's, installed with hissd)")  # fmt: skip
    p.add_argument("--episode-limit", type=int,
                   help="MaMuJoCo sets: steps per episode (default the task's, 1000)")
    p.set_defaults(func=cmd_data_collect)
    p = dsub.add_parser("card", help="print and write the Markdown card of a dataset")
    p.add_argument("path")
    p.add_argument("--no-write", action="store_true", help="print only")
    p.set_defaults(func=cmd_data_card)
    p = dsub.add_parser("list", help="list the datasets on disk")
    p.add_argument("dir", nargs="?", default="data")
    p.set_defaults(func=cmd_data_list)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from hissd.compilation import use_persistent_cache

    args = build_parser().parse_args(argv)
    use_persistent_cache()  # a command after the first at the same shapes compiles less
    try:
        args.func(args)
    except HissdError as e:
        print(f"hissd: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
