"""Dataset files store each dataset cut to its longest episode + 1; padded files still read."""

from __future__ import annotations

import h5py
import numpy as np

from hissd.data import FIELDS, EpisodeData, compute_checksum, read_dataset, write_dataset
from hissd.data.episodes import field_checksums
from hissd.data.hdf5 import PADDED_STEPS_ATTR, compact
from hissd.data.info import fixed_text, info_to_attrs
from hissd.envs.maps import get_map

from .test_format import LENGTHS, info_for, synthetic

PADDED_T = 12  # an older file's step limit + 1, far beyond the longest episode (5)


def padded(data: EpisodeData, steps: int = PADDED_T) -> EpisodeData:
    """``data`` zero-padded to ``steps`` steps, as files were written before the cut."""
    return EpisodeData(**{
        name: np.pad(a, [(0, 0), (0, steps - a.shape[1])] + [(0, 0)] * (a.ndim - 2))
        if len(FIELDS[name][1]) > 1 else a
        for name, a in data.arrays().items()
    })  # fmt: skip


def test_written_file_is_cut_to_the_longest_episode_and_round_trips(tmp_path):
    data = padded(synthetic(get_map("3m")))
    path = tmp_path / "3m_expert.h5"
    info = write_dataset(path, data, info_for("3m"))
    read, read_info = read_dataset(path)
    longest = int(LENGTHS.max())
    assert read.max_len == longest + 1
    for name in FIELDS:
        expected = getattr(data, name)
        if expected.ndim > 1:
            assert not expected[:, longest + 1 :].any(), name  # only padding was cut
            expected = expected[:, : longest + 1]
        np.testing.assert_array_equal(getattr(read, name), expected, err_msg=name)
    assert read_info == info
    assert info.checksum == compute_checksum(read) == compute_checksum(compact(data))
    assert info.summary.length_max == longest
    with h5py.File(path) as handle:
        assert int(handle.attrs[PADDED_STEPS_ATTR]) == PADDED_T
        assert handle["obs"].shape[1] == longest + 1


def test_compact_never_cuts_below_the_longest_episode_and_its_final_observation():
    data = synthetic(get_map("3m"))  # T = 6 = the longest episode (5) + 1
    assert compact(data) is data
    cut = compact(padded(data))
    assert cut.max_len == 6
    cut.validate()


def test_older_padded_file_still_reads(tmp_path):
    # written the way files were before the cut: padded, gzip level 4, no padded_steps
    data = padded(synthetic(get_map("3m")))
    checksum, per_field = field_checksums(data.arrays())
    info = write_dataset(tmp_path / "new.h5", data, info_for("3m"))
    old_info = type(info)(**{**info.__dict__, "checksum": checksum, "source": ""})
    path = tmp_path / "old.h5"
    with h5py.File(path, "w-", libver=("v110", "latest")) as handle:
        for name, array in data.arrays().items():
            dataset = handle.create_dataset(name, data=array, compression="gzip",
                                            compression_opts=4, shuffle=True,
                                            fletcher32=True)  # fmt: skip
            dataset.attrs["sha256"] = fixed_text(per_field[name])
        handle.attrs.update(info_to_attrs(old_info))
    read, read_info = read_dataset(path, get_map("3m"))
    assert read.max_len == PADDED_T
    assert read_info.checksum == checksum
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(read, name), getattr(data, name), err_msg=name)
