"""MaMuJoCo episodes in our HDF5 format: a round trip, and one-line refusals of a file
whose action dimension or task does not match."""

import dataclasses

import numpy as np
import pytest

from hissd.benchmarks import read_dataset
from hissd.data.cards import card_path
from hissd.data.errors import InconsistentDataError, ShapeMismatchError, TaskMismatchError
from hissd.mamujoco.collect import collect_mujoco_episodes, write_mujoco_dataset
from hissd.mamujoco.data import ContinuousEpisodeData, read_continuous_dataset
from hissd.mamujoco.env import get_mujoco_task
from hissd.mamujoco.policy import UniformRandomPolicy

TASK = get_mujoco_task("halfcheetah-back-shin").with_episode_limit(20)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    data = collect_mujoco_episodes(UniformRandomPolicy(), None, TASK, episodes=3, seed=0)
    path = tmp_path_factory.mktemp("data") / TASK.name / "random.h5"
    write_mujoco_dataset(path, data, TASK, "random", "uniform-random actions", seed=0)
    return data, path


def one_line_naming(error, path, field):
    text = str(error.value)
    assert "\n" not in text and str(path) in text and f"field {field!r}" in text
    return text


def test_round_trip_with_card(written):
    data, path = written
    assert data.obs.shape == (3, 21, 6, 9) and data.actions.shape == (3, 21, 6, 1)
    assert np.all(data.actions[:, :, TASK.disabled_agent] == 0)
    assert data.episode_length.tolist() == [20] * 3
    back, info = read_dataset(path)  # our one reader dispatches on the layout
    assert isinstance(back, ContinuousEpisodeData)
    for name, array in data.arrays().items():
        np.testing.assert_array_equal(getattr(back, name), array, err_msg=name)
    assert info.task == TASK.name and info.quality == "random" and not info.win_known
    assert info.summary.return_mean == pytest.approx(float(np.mean(data.episode_return)))
    again, _ = read_continuous_dataset(path, TASK)
    np.testing.assert_array_equal(again.obs, data.obs)
    card = card_path(path).read_text()
    assert TASK.name in card and "HalfCheetah-v5" in card and "bshin" in card


def test_wrong_action_dimension_is_refused(written):
    _, path = written
    two_d = dataclasses.replace(TASK, action_dims=(2,) * 6)
    with pytest.raises(ShapeMismatchError) as error:
        read_continuous_dataset(path, two_d)
    text = one_line_naming(error, path, "actions")
    assert "A = action_dim = 2" in text


def test_wrong_task_is_refused(written):
    _, path = written
    other = get_mujoco_task("halfcheetah-front-foot").with_episode_limit(20)
    with pytest.raises(TaskMismatchError) as error:
        read_dataset(path, other)
    text = one_line_naming(error, path, "attrs['task']")
    assert "expected 'halfcheetah-front-foot', got 'halfcheetah-back-shin'" in text
    # the same name with another disabled joint: the masks tell
    impostor = dataclasses.replace(TASK, disabled_agent=5)
    with pytest.raises(TaskMismatchError) as error:
        read_continuous_dataset(path, impostor)
    one_line_naming(error, path, "action_mask")


def test_a_disabled_joint_that_moved_is_not_written(written, tmp_path):
    data, _ = written
    actions = data.actions.copy()
    actions[0, 3, TASK.disabled_agent, 0] = 0.5
    bad = dataclasses.replace(data, actions=actions)
    path = tmp_path / "bad.h5"
    with pytest.raises(InconsistentDataError) as error:
        write_mujoco_dataset(path, bad, TASK, "random", "tampered")
    assert "disabled agent" in one_line_naming(error, path, "actions")
    assert not path.exists()
