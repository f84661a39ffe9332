"""Dataset cards: the Markdown page that travels beside every dataset (docs/design.md
section 3).

A card states what a dataset is (task, quality, the behaviour policy, its checkpoint,
family and initialisation history), what is in it (trajectories, return, win rate and
whether the won labels agree with the recorded final states, episode lengths), how to
read it (the observation layout) and how to check it (the checksum).
"""

from __future__ import annotations

import os
from pathlib import Path

from hissd.data.episodes import DatasetSummary, EpisodeData, compute_checksum, field_checksums
from hissd.data.info import DatasetInfo
from hissd.data.outcomes import won_label_agreement
from hissd.envs.maps import UnknownMapError, get_map
from hissd.io import temporary_sibling
from hissd.layouts import MAMUJOCO_LAYOUT, SMAX_LAYOUT
from hissd.mamujoco.data import FIELDS as CONTINUOUS_FIELDS
from hissd.mamujoco.data import ContinuousEpisodeData

_LAYOUT_NOTES = {
    SMAX_LAYOUT: "SMAX unit-list observations (jaxmarl 0.2.x), tokenised by hissd.envs.tokens",
    "pymarl-smac": "SMAC (StarCraft II) observations as recorded by PyMARL/ODIS: move, enemy, "
    "ally and own features of smac's get_obs_agent, tokenised by hissd.envs.smac_layout; "
    "not a SMAX layout",
    MAMUJOCO_LAYOUT: "MaMuJoCo local observations zero-padded to the largest agent's "
    "(obs_mask marks the real features), continuous applied actions (action_mask marks the "
    "joints they reach; 0 on the disabled agent), hissd.mamujoco.env",
}


def card_path(path: str | os.PathLike[str]) -> Path:
    """Where the card of the dataset at ``path`` goes: the same name with ``.md``."""
    path = Path(path)
    return path.with_suffix(".md") if path.suffix else path.with_name(path.name + ".md")


def _cell(text: object) -> str:
    # A pipe or a newline would break the Markdown table.
    return " ".join(str(text).split()).replace("|", "\\|") or "-"


def dataset_card(
    data: EpisodeData | ContinuousEpisodeData, info: DatasetInfo, path: str | os.PathLike[str]
) -> str:
    """The Markdown card of ``data`` (stored at ``path``) described by ``info``.

    Statistics are computed from ``data`` itself, so the card cannot disagree with the
    arrays; the checksum is ``info``'s, or computed when ``info`` has none.
    """
    summary = DatasetSummary.of(data, info.win_known)
    continuous = isinstance(data, ContinuousEpisodeData)
    if info.checksum:
        checksum = info.checksum
    elif continuous:
        checksum = field_checksums(data.arrays(), CONTINUOUS_FIELDS)[0]
    else:
        checksum = compute_checksum(data)
    win_rate = "unknown" if summary.win_rate is None else f"{summary.win_rate:.3f}"
    if continuous:
        win_rate = "none (MaMuJoCo has no wins; the metric is the return)"
        actions = f"{data.action_dim} continuous per agent"
    else:
        actions = str(data.avail_actions.shape[-1])
    layout = info.layout
    if info.layout in _LAYOUT_NOTES:
        layout += f" ({_LAYOUT_NOTES[info.layout]})"
    rows = [
        ("Task", info.task),
        ("Quality", info.quality),
        ("Behaviour policy", info.behaviour_policy or "unspecified"),
        ("Behaviour checkpoint", info.behaviour_checkpoint or "unspecified"),
        *([] if continuous else [
            ("Behaviour family", info.behaviour_family or "unspecified"),
            ("Behaviour policy initialisation", info.behaviour_initialisation or "unspecified"),
        ]),
        ("Collection seed", "unknown" if info.seed < 0 else info.seed),
        ("Trajectories", summary.num_episodes),
        ("Average return", f"{summary.return_mean:.3f} ± {summary.return_std:.3f}"),
        ("Win rate", win_rate),
        *([] if continuous else [("Won labels vs final states", _won_check(data, info))]),
        (
            "Episode length",
            f"{summary.length_mean:.2f} (min {summary.length_min}, max {summary.length_max}; "
            f"padded to T = {data.max_len})",
        ),
        ("Agents", data.num_agents),
        ("Observation layout", layout),
        (
            "Observation / state / actions",
            f"{data.obs.shape[-1]} / {data.state.shape[-1]} / {actions}",
        ),
        ("Environment", info.smax_version),
        ("hissd version", info.hissd_version),
        ("File", Path(path).name),
        ("Checksum (sha256)", f"`{checksum}`"),
    ]
    lines = [
        f"# Dataset card: {info.task} / {info.quality}",
        "",
        "| Field | Value |",
        "| --- | --- |",
        *(f"| {name} | {_cell(value)} |" for name, value in rows),
    ]
    if info.extras:
        lines += ["", "## Notes", ""]
        lines += [f"- **{key}**: {_cell(value)}" for key, value in sorted(info.extras.items())]
    return "\n".join(lines) + "\n"


def _won_check(data: EpisodeData, info: DatasetInfo) -> str:
    """Whether the ``won`` labels agree with the recorded final world states (SMAX data of
    a known map; SMAC's state layout differs and its files record no final state)."""
    if info.layout != SMAX_LAYOUT or not info.win_known:
        return "not checked (not SMAX data with known outcomes)"
    try:
        spec = get_map(info.task)
    except UnknownMapError:
        return f"not checked (unknown map {info.task!r})"
    agree, total = won_label_agreement(data, spec)
    verdict = "all agree" if agree == total else f"{total - agree} DISAGREE"
    return f"{agree} of {total} ({verdict})"


def write_card(data: EpisodeData, info: DatasetInfo, path: str | os.PathLike[str]) -> Path:
    """Write the card of the dataset at ``path`` beside it (:func:`card_path`), atomically.

    Returns:
        The card's path.
    """
    target = card_path(path)
    text = dataset_card(data, info, path)
    with temporary_sibling(target) as temporary:
        temporary.write_text(text, encoding="utf-8")
    return target
