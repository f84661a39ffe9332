"""``hissd skills`` and ``hissd replay``: figures of a trained policy."""

from __future__ import annotations

import argparse
from pathlib import Path

from hissd.cli.common import names


def cmd_skills(args: argparse.Namespace) -> None:
    from hissd.experiments.skills import skill_figures

    out = Path(args.out) if args.out else Path(args.checkpoint) / "skills"
    paths = skill_figures(args.checkpoint, names(args.maps), out, args.episodes, args.seed)
    print(f"wrote {', '.join(str(p) for p in paths.values())}")


def cmd_replay(args: argparse.Namespace) -> None:
    from hissd.experiments.battle_gif import replay_gif

    out = Path(args.out) if args.out else Path(args.checkpoint) / f"replay_{args.map}.gif"
    path, episode = replay_gif(args.checkpoint, args.map, out, args.seed, args.fps)
    outcome = "won" if episode["won"] else "lost"
    print(f"{args.map}: {outcome} in {episode['length']} steps; wrote {path}")


def add_parsers(sub) -> None:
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
