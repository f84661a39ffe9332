"""Dataset cards: the Markdown page that travels beside every dataset (docs/design.md
section 3).

A card states what a dataset is (task, quality, the behaviour policy, its checkpoint,
family and initialisation history), what is in it (trajectories, return, win rate and
whether the won labels agree with the recorded final states, episode lengths), how to
read it (the observation layout) and how to check it (the checksum).
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from hissd.data.episodes import DatasetSummary, EpisodeData, compute_checksum, field_checksums
from hissd.data.errors import DatasetError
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


CARD_TITLE = "# Dataset card: "


class CardError(DatasetError):
    """A card that cannot be read: no card title, no field table, or a field it lacks or
    cannot parse."""


@dataclass(frozen=True)
class DataLevel:
    """What a dataset's own episodes score, from its card: the level a policy trained on
    them is compared with ("does offline RL pass its data")."""

    task: str
    quality: str
    sha256: str
    mean_return: float
    win_rate: float | None  # None where episodes are not won (MaMuJoCo) or unknown


def read_card(path: str | os.PathLike[str]) -> dict[str, str]:
    """The ``| Field | Value |`` table of the card at ``path`` (:func:`dataset_card`),
    cells unescaped, checksum without its backticks.

    Raises:
        CardError: the file is not a dataset card.
    """
    path = Path(path)
    lines = path.read_text(encoding="utf-8").splitlines()
    if not lines or not lines[0].startswith(CARD_TITLE):
        raise CardError(path, None, f"not a dataset card (expected a first line "
                        f"'{CARD_TITLE}TASK / QUALITY')")  # fmt: skip
    fields: dict[str, str] = {}
    for line in lines[1:]:
        if line.startswith("## "):  # the notes follow the table
            break
        cells = re.split(r"(?<!\\)\|", line.strip())[1:-1]
        if len(cells) != 2 or cells[0].strip() in ("Field", "---"):
            continue
        name, value = (c.strip().replace("\\|", "|") for c in cells)
        fields[name] = value.strip("`") if name == "Checksum (sha256)" else value
    if not fields:
        raise CardError(path, None, "no '| Field | Value |' table")
    return fields


def _starts_as_card(path: Path) -> bool:
    # only the title is read: a data directory may hold other Markdown, in any encoding
    title = CARD_TITLE.encode()
    with path.open("rb") as file:
        return file.read(len(title)) == title


def card_level(path: str | os.PathLike[str]) -> DataLevel:
    """The :class:`DataLevel` of the card at ``path``.

    Raises:
        CardError: not a card, or its task, quality, checksum, average return or win
            rate is missing or not a number.
    """
    fields = read_card(path)

    def field(name: str) -> str:
        if name not in fields:
            raise CardError(path, name, "missing from the card's table")
        return fields[name]

    def number(name: str, text: str) -> float:
        try:
            return float(text)
        except ValueError:
            raise CardError(path, name, f"expected a number, got {text!r}") from None

    mean_return = number("Average return", field("Average return").split(" ± ")[0])
    win = field("Win rate")
    win_rate = None if win.startswith(("none", "unknown")) else number("Win rate", win)
    return DataLevel(field("Task"), field("Quality"), field("Checksum (sha256)"),
                     mean_return, win_rate)  # fmt: skip


def data_levels(directories: Sequence[str | os.PathLike[str]]) -> dict[str, DataLevel]:
    """``{sha256: DataLevel}`` of every dataset card (a ``.md`` file whose first line is a
    card's title) in ``directories`` and below them (a data directory keeps each card
    beside its file, ``TASK/QUALITY.md``): a run's recorded data sha256s find their levels.

    Raises:
        CardError: a directory that does not exist or holds no card, or an unreadable card.
    """
    levels: dict[str, DataLevel] = {}
    for directory in map(Path, directories):
        if not directory.is_dir():
            raise CardError(directory, None, "not a directory of dataset cards")
        cards = [p for p in sorted(directory.rglob("*.md")) if _starts_as_card(p)]
        if not cards:
            raise CardError(directory, None, f"holds no dataset card (a .md file starting "
                            f"'{CARD_TITLE}')")  # fmt: skip
        for card in cards:
            level = card_level(card)
            levels[level.sha256] = level
    return levels


def data_levels_or_none(
    directories: Sequence[str | os.PathLike[str]], say: Callable[[str], object] = print
) -> dict[str, DataLevel] | None:
    """:func:`data_levels`, or ``None`` where a directory holds no card or an unreadable
    one (``say`` is given the one-line reason): the report at the end of a sweep or the
    demo goes on without its data column rather than fail after the training."""
    try:
        return data_levels(directories)
    except CardError as why:
        say(f"report without the data's own scores: {why}")
        return None
