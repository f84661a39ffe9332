"""Tests of the offline dataset format: round trip, strict reading, the authors' data."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from hissd.data import (
    FIELDS,
    ChecksumMismatchError,
    CorruptFileError,
    DatasetError,
    DatasetInfo,
    EpisodeData,
    InconsistentDataError,
    LayoutMismatchError,
    MissingFieldError,
    ShapeMismatchError,
    TaskMismatchError,
    check_smax_layout,
    compute_checksum,
    read_dataset,
    read_info,
    read_pymarl_dir,
    write_dataset,
)
from hissd.data.cards import (
    CardError,
    card_level,
    card_path,
    data_levels,
    data_levels_or_none,
    dataset_card,
    write_card,
)
from hissd.data.episodes import DatasetSummary
from hissd.envs.maps import MapSpec, get_map
from hissd.layouts import PYMARL_LAYOUT, SMAX_LAYOUT

N, T = 4, 6
LENGTHS = np.array([5, 3, 5, 2])
WON = np.array([True, False, False, True])
ENDED = np.array([True, True, False, True])  # episode 2 ran into the time limit (T - 1)


def synthetic(spec: MapSpec, seed: int = 0) -> EpisodeData:
    """Four episodes of random arrays that keep the format's episode convention."""
    rng = np.random.default_rng(seed)
    k = spec.num_allies
    steps = np.arange(T)
    inside = steps[None, :] < LENGTHS[:, None]
    observed = steps[None, :] <= LENGTHS[:, None]  # obs/state/avail also at t = len
    reward = rng.random((N, T, 1)).astype(np.float32) * inside[..., None]
    terminated = np.zeros((N, T, 1), np.uint8)
    terminated[np.flatnonzero(ENDED), LENGTHS[ENDED] - 1, 0] = 1
    return EpisodeData(
        obs=rng.normal(size=(N, T, k, spec.obs_size)) * observed[..., None, None],
        state=rng.normal(size=(N, T, spec.state_size)) * observed[..., None],
        actions=rng.integers(0, spec.num_actions, (N, T, k, 1)) * inside[..., None, None],
        avail_actions=rng.integers(0, 2, (N, T, k, spec.num_actions)).astype(np.int32),
        reward=reward,
        terminated=terminated,
        filled=inside[..., None].astype(np.int64),
        won=WON,
        episode_return=reward[..., 0].sum(axis=1),
        episode_length=LENGTHS,
    )


def info_for(task: str) -> DatasetInfo:
    return DatasetInfo(
        task=task,
        quality="expert",
        behaviour_policy="test policy",
        behaviour_checkpoint="checkpoints/test/step_100",
        seed=7,
        extras={"note": {"nested": [1, 2]}},
    )


@pytest.fixture(scope="module")
def spec() -> MapSpec:
    return get_map("3m")


@pytest.fixture
def written(tmp_path: Path, spec: MapSpec) -> tuple[Path, EpisodeData, DatasetInfo]:
    path = tmp_path / "3m_expert.h5"
    data = synthetic(spec)
    info = write_dataset(path, data, info_for("3m"))
    return path, data, info


def assert_names(error: pytest.ExceptionInfo[DatasetError], path: Path, field: str) -> None:
    message = str(error.value)
    assert "\n" not in message
    assert str(path) in message
    assert field in message
    assert error.value.field == field


# --------------------------------------------------------------------------- round trip


def test_round_trip_is_identical(written, spec):
    path, data, info = written
    read, read_info = read_dataset(path, spec)
    for name in FIELDS:
        expected = getattr(data, name)
        actual = getattr(read, name)
        assert actual.dtype == FIELDS[name][0]
        assert actual.shape == expected.shape
        np.testing.assert_array_equal(actual, expected, err_msg=name)
    assert read_info == info
    assert read_info.layout == SMAX_LAYOUT
    assert read_info.checksum == compute_checksum(data)
    assert read_info.summary.num_episodes == N
    assert read_info.summary.win_rate == pytest.approx(0.5)
    assert read_info.summary.length_min == 2 and read_info.summary.length_max == 5
    assert read_info.extras == {"note": {"nested": [1, 2]}}
    # The task in the file is enough to check the shapes.
    read_dataset(path)


def test_dtypes_are_cast_and_properties(spec):
    data = synthetic(spec)
    assert data.obs.dtype == np.float32 and data.won.dtype == np.bool_
    assert data.num_episodes == N and data.max_len == T and data.num_agents == 3
    data.validate()


def test_atomic_write_leaves_no_temporary_file(written, tmp_path):
    path, data, info = written
    write_dataset(path, data, info)  # overwriting goes through a temporary file too
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]


def test_failed_write_leaves_nothing(tmp_path, spec):
    data = synthetic(spec)
    filled = data.filled.copy()
    filled[1, LENGTHS[1]] = 1  # PyMARL's extra final step: not this format's convention
    bad = EpisodeData(**{**data.arrays(), "filled": filled})
    with pytest.raises(InconsistentDataError, match="filled"):
        write_dataset(tmp_path / "x.h5", bad, info_for("3m"))
    assert list(tmp_path.iterdir()) == []


def test_concatenate_and_select(spec):
    a, b = synthetic(spec, 0), synthetic(spec, 1)
    both = EpisodeData.concatenate([a, b])
    assert both.num_episodes == 2 * N
    np.testing.assert_array_equal(both.select(np.arange(N, 2 * N)).obs, b.obs)
    np.testing.assert_array_equal(both.select(both.won).episode_length, [5, 2, 5, 2])
    # A shorter padded length is zero-padded, which keeps the convention.
    short = a.select(LENGTHS < 4)
    short = EpisodeData(**{k: v[:, :4] if v.ndim > 1 else v for k, v in short.arrays().items()})
    joined = EpisodeData.concatenate([short, b])
    assert joined.max_len == T
    joined.validate()
    with pytest.raises(ShapeMismatchError):
        EpisodeData.concatenate([a, synthetic(get_map("5m_vs_6m"))])


def test_card(written, tmp_path):
    path, data, info = written
    text = dataset_card(data, info, path)
    for expected in ("3m", "expert", "checkpoints/test/step_100", "| Trajectories | 4 |",
                     "0.500", SMAX_LAYOUT, info.checksum, "min 2, max 5"):  # fmt: skip
        assert expected in text
    card = write_card(data, info, path)
    assert card == card_path(path) == tmp_path / "3m_expert.md"
    assert card.read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["3m_expert.h5", "3m_expert.md"]


def test_a_card_reads_back_as_the_level_of_its_data(written, tmp_path):
    """The report sets a policy beside its data's own score: read from the card, it is
    the arrays' statistics under the checksum the runs record."""
    path, data, info = written
    level = card_level(write_card(data, info, path))
    summary = DatasetSummary.of(data, info.win_known)
    assert (level.task, level.quality, level.sha256) == ("3m", "expert", info.checksum)
    assert level.mean_return == pytest.approx(summary.return_mean, abs=5e-4)
    assert level.win_rate == pytest.approx(summary.win_rate, abs=5e-4) == 0.5
    (tmp_path / "notes.md").write_text("# Notes\n\nnot a card\n")  # skipped, not refused
    (tmp_path / "latin-1.md").write_bytes("# Caf\xe9\n".encode("latin-1"))  # not UTF-8
    assert data_levels([tmp_path]) == {info.checksum: level}


def test_a_damaged_card_is_refused_by_file_and_field(written, tmp_path):
    path, data, info = written
    card = write_card(data, info, path)
    text = card.read_text()
    card.write_text(text.replace("| Average return | ", "| Average return | about "))
    with pytest.raises(CardError, match=r"3m_expert\.md: field 'Average return': expected a "
                       r"number, got 'about"):  # fmt: skip
        card_level(card)
    card.write_text("\n".join(line for line in text.splitlines() if "Checksum" not in line))
    with pytest.raises(CardError, match=r"3m_expert\.md: field 'Checksum \(sha256\)': missing"):
        card_level(card)
    with pytest.raises(CardError, match=r"nowhere: not a directory of dataset cards"):
        data_levels([tmp_path / "nowhere"])
    card.unlink()
    with pytest.raises(CardError, match="holds no dataset card"):
        data_levels([tmp_path])
    # at the end of a sweep or the demo the report goes on without them, and says why
    said = []
    assert data_levels_or_none([tmp_path], said.append) is None
    assert said == [f"report without the data's own scores: {tmp_path}: holds no dataset "
                    "card (a .md file starting '# Dataset card: ')"]  # fmt: skip


# --------------------------------------------------------------------------- damaged files


def flip_byte(path: Path, position: int) -> None:
    raw = bytearray(path.read_bytes())
    raw[position] ^= 0xFF
    path.write_bytes(bytes(raw))


def test_flipped_byte_in_the_middle_is_detected(written):
    path, _, _ = written
    flip_byte(path, path.stat().st_size // 2)
    with pytest.raises((CorruptFileError, ChecksumMismatchError)) as error:
        read_dataset(path)
    assert str(path) in str(error.value) and "\n" not in str(error.value)


def test_flipped_bytes_in_chunks_and_headers_are_detected(written, tmp_path):
    # Not only the middle: flips spread over every dataset's compressed chunks (fletcher32)
    # and inside the attributes (fixed-length, so in the checksummed object header) must
    # fail, never read silently. Only never-read zero padding between objects may be hit
    # harmlessly, so positions are taken from the chunks the file reports.
    path, _, _ = written
    original = path.read_bytes()
    positions = []
    with h5py.File(path, "r") as handle:
        for name in FIELDS:
            dataset = handle[name]
            for index in range(dataset.id.get_num_chunks()):
                chunk = dataset.id.get_chunk_info(index)
                positions += [chunk.byte_offset, chunk.byte_offset + chunk.size // 2]
    positions.append(original.index(b'"return_mean": ') + len(b'"return_mean": '))
    positions.append(original.index(b"smax-unit-list-v1"))
    copy = tmp_path / "flipped.h5"
    for position in positions:
        copy.write_bytes(original)
        flip_byte(copy, position)
        with pytest.raises((CorruptFileError, ChecksumMismatchError)):
            read_dataset(copy)


def test_changed_values_fail_the_checksum(written):
    # Rewriting a value through h5py recomputes fletcher32: only the checksum sees it.
    path, _, _ = written
    with h5py.File(path, "r+") as handle:
        handle["reward"][0, 0, 0] += 1.0
    with pytest.raises(ChecksumMismatchError) as error:
        read_dataset(path)
    assert_names(error, path, "reward")
    read_dataset(path, verify=False)  # verify=False skips only the checksum


def test_truncated_file(written):
    path, _, _ = written
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(CorruptFileError) as error:
        read_dataset(path)
    assert str(path) in str(error.value) and "\n" not in str(error.value)


def test_not_hdf5(tmp_path):
    path = tmp_path / "notes.h5"
    path.write_text("not a dataset\n")
    with pytest.raises(CorruptFileError, match=r"notes\.h5"):
        read_dataset(path)
    with pytest.raises(CorruptFileError, match=r"notes\.h5"):
        read_info(path)


def test_the_attributes_alone_give_what_a_file_holds(written, tmp_path):
    path, _, info = written
    assert read_info(path) == info  # checksum and summary included, nothing decoded
    with h5py.File(tmp_path / "bare.h5", "w") as handle:
        handle.attrs["format"] = "something else"
    with pytest.raises(MissingFieldError, match=r"bare\.h5.*attrs\['format_version'\]"):
        read_info(tmp_path / "bare.h5")


@pytest.mark.parametrize("name", ["obs", "won", "filled"])
def test_missing_key(written, name):
    path, _, _ = written
    with h5py.File(path, "r+") as handle:
        del handle[name]
    with pytest.raises(MissingFieldError) as error:
        read_dataset(path)
    assert_names(error, path, name)


def test_missing_attribute(written):
    path, _, _ = written
    with h5py.File(path, "r+") as handle:
        del handle.attrs["checksum"]
    with pytest.raises(MissingFieldError) as error:
        read_dataset(path)
    assert_names(error, path, "attrs['checksum']")


def test_shape_against_another_task(written):
    path, _, _ = written
    with pytest.raises(ShapeMismatchError) as error:
        read_dataset(path, get_map("5m_vs_6m"))
    assert_names(error, path, "obs")
    assert "5m_vs_6m" in str(error.value)


def test_same_shapes_other_task(tmp_path):
    # 5m and 2s3z have the same sizes: the task attribute still tells them apart.
    path = tmp_path / "5m.h5"
    write_dataset(path, synthetic(get_map("5m")), info_for("5m"))
    with pytest.raises(TaskMismatchError) as error:
        read_dataset(path, get_map("2s3z"))
    assert_names(error, path, "attrs['task']")


def test_obs_rewritten_with_wrong_size(written, spec):
    path, data, _ = written
    with h5py.File(path, "r+") as handle:
        del handle["obs"]
        handle.create_dataset("obs", data=data.obs[..., :-1])
    with pytest.raises(ShapeMismatchError) as error:
        read_dataset(path, spec)
    assert_names(error, path, "obs")
    assert str(spec.obs_size) in str(error.value)


def test_inconsistent_episode_count(written):
    path, data, _ = written
    with h5py.File(path, "r+") as handle:
        del handle["reward"]
        handle.create_dataset("reward", data=data.reward[:-1])
    with pytest.raises(ShapeMismatchError) as error:
        read_dataset(path)
    assert_names(error, path, "reward")


def test_layout_check(written, spec):
    path, _, info = written
    check_smax_layout(info, spec)
    other = DatasetInfo("3m", "medium", layout=PYMARL_LAYOUT, source=str(path))
    with pytest.raises(LayoutMismatchError) as error:
        check_smax_layout(other, spec)
    assert_names(error, path, "layout")
    assert f"expected '{SMAX_LAYOUT}', got '{PYMARL_LAYOUT}'" in str(error.value)


# --------------------------------------------------------------------------- authors' data


@pytest.fixture(scope="module")
def odis_medium() -> Path:
    from conftest import odis_sample

    return odis_sample("3m", "medium")


def test_odis_sample(odis_medium, spec):
    data, info = read_pymarl_dir(odis_medium)
    assert data.num_episodes == 2000
    assert data.obs.shape == (2000, 61, 3, 30)
    assert data.state.shape == (2000, 61, 48)
    assert data.avail_actions.shape == (2000, 61, 3, 9)
    assert info.layout == PYMARL_LAYOUT
    assert (info.task, info.quality) == ("3m", "medium")
    assert abs(float(data.episode_return.mean()) - 14.0) < 0.1
    assert abs(info.summary.return_mean - 14.0) < 0.1
    # PyMARL marks the final observation step filled; the format's filled does not.
    assert int(data.filled.sum()) == int(data.episode_length.sum())
    data.validate()
    # The win rule reproduces the paper's medium win rate (0.540).
    assert info.win_known
    assert info.summary.win_rate == pytest.approx(0.54, abs=0.01)
    with pytest.raises(LayoutMismatchError) as error:
        check_smax_layout(info, spec)
    assert_names(error, odis_medium, "layout")


def test_odis_part_file_through_read_dataset(odis_medium, spec):
    part = odis_medium / "part_0.h5"
    with pytest.raises(LayoutMismatchError) as error:
        read_dataset(part, spec)
    assert_names(error, part, "layout")
    data, info = read_dataset(part)
    assert info.layout == PYMARL_LAYOUT and data.num_episodes == 2000


def write_pymarl_part(path: Path, lengths: list[int], returns: list[float], steps: int = 8) -> None:
    """A PyMARL episode batch: filled also marks the final observation step (t = len)."""
    n, agents, obs_size, actions = len(lengths), 3, 30, 9
    filled = np.zeros((n, steps, 1), np.int64)
    reward = np.zeros((n, steps, 1), np.float32)
    terminated = np.zeros((n, steps, 1), np.uint8)
    for i, (length, total) in enumerate(zip(lengths, returns, strict=True)):
        filled[i, : length + 1] = 1
        reward[i, :length, 0] = total / length
        terminated[i, length - 1] = 1
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as handle:
        handle["obs"] = np.ones((n, steps, agents, obs_size), np.float32)
        handle["state"] = np.ones((n, steps, 48), np.float32)
        handle["actions"] = np.zeros((n, steps, agents, 1), np.int64)
        handle["actions_onehot"] = np.zeros((n, steps, agents, actions), np.float32)
        handle["avail_actions"] = np.ones((n, steps, agents, actions), np.int32)
        handle["reward"] = reward
        handle["terminated"] = terminated
        handle["filled"] = filled


def test_pymarl_run_directories(tmp_path, spec):
    quality = tmp_path / "3m" / "medium_replay"
    write_pymarl_part(quality / "run_a" / "part_0.h5", [3, 7], [20.0, 5.0])
    write_pymarl_part(quality / "run_b" / "part_0.h5", [2], [20.0], steps=6)
    data, info = read_pymarl_dir(quality)
    assert (info.task, info.quality, info.layout) == ("3m", "medium-replay", PYMARL_LAYOUT)
    assert data.num_episodes == 3 and data.max_len == 8
    np.testing.assert_array_equal(data.episode_length, [3, 7, 2])
    np.testing.assert_allclose(data.episode_return, [20.0, 5.0, 20.0], rtol=1e-6)
    np.testing.assert_array_equal(data.won, [True, False, True])
    assert int(data.filled.sum()) == 12  # PyMARL's extra final steps are not transitions
    data.validate()
    assert info.extras["parts"] == ["run_a/part_0.h5", "run_b/part_0.h5"]

    unknown_data, unknown = read_pymarl_dir(quality, derive_won=False)
    assert not unknown.win_known and not unknown_data.won.any()
    assert unknown.summary.win_rate is None
    assert "| Win rate | unknown |" in dataset_card(unknown_data, unknown, quality)
    # Converted data can be stored in our format, and is still refused for a SMAX task.
    path = tmp_path / "converted.h5"
    write_dataset(path, data, info)
    assert read_dataset(path)[1] == info
    with pytest.raises(LayoutMismatchError) as error:
        read_dataset(path, spec)
    assert_names(error, path, "layout")


def test_missing_paths(tmp_path):
    with pytest.raises(DatasetError, match="found nothing"):
        read_dataset(tmp_path / "absent.h5")
    with pytest.raises(DatasetError, match="part_"):
        read_pymarl_dir(tmp_path)
