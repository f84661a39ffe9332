"""The skill figures and the replay GIF of a (tiny) trained HiSSD run."""

import json

import pytest

from hissd.errors import HissdError
from hissd.methods import build
from hissd.training import train

pytestmark = pytest.mark.xdist_group("skills")


@pytest.fixture(scope="module")
def hissd_run(tmp_path_factory, random_dataset):
    # the untrained policy: the figures and the GIF need a run, not a good one
    method, config = build("hissd", "tiny", ["updates=0"])
    run = tmp_path_factory.mktemp("hissd_run")
    train(method, config, run, [random_dataset("3m"), random_dataset("4m")], progress=False,
          evaluate_tasks=[])  # fmt: skip
    return run


def test_skill_figures_cover_every_map_and_quarter(hissd_run, tmp_path):
    from hissd.experiments.skills import WINDOWS, record_skills, skill_figures
    from hissd.trained import load_trained_policy

    method, params, _ = load_trained_policy(hissd_run)
    skills = record_skills(method.policy, params, "5m", episodes=2, seed=0)
    n = len(skills["window"])
    assert n > 0 and skills["common_skill"].shape == (n, method.config.dim)
    assert skills["task_skill"].shape == (n, method.config.dim)
    assert set(skills["window"].tolist()) == set(range(WINDOWS))

    paths = skill_figures(hissd_run, ["3m", "5m"], tmp_path, episodes=2, points_per_map=60)
    for kind in ("common", "task"):
        assert paths[kind].read_bytes()[:4] == b"\x89PNG"
    record = json.loads(paths["json"].read_text())
    assert record["maps"] == ["3m", "5m"] and record["points"]["5m"] == 60
    score = record["silhouette_by_task_cosine"]["common_skill"]
    assert -1.0 <= score <= 1.0


def test_skills_need_a_hissd_run(tmp_path, random_dataset):
    from hissd.experiments.skills import skill_figures

    method, config = build("bc-t", "tiny", ["updates=0"])
    train(method, config, tmp_path / "bc", [random_dataset("3m")], progress=False,
          evaluate_tasks=[])  # fmt: skip
    with pytest.raises(HissdError, match="'bc-t' has no common and task-specific skills"):
        skill_figures(tmp_path / "bc", ["3m"], tmp_path / "out", episodes=1)


def test_replay_gif_has_one_frame_per_step(hissd_run, tmp_path):
    from PIL import Image

    from hissd.experiments.battle_gif import replay_gif

    path, episode = replay_gif(hissd_run, "10m_vs_11m", tmp_path / "replay.gif", fps=4)
    assert episode["positions"].shape == (episode["length"] + 1, 21, 2)
    assert episode["alive"][0].all()  # every unit starts alive
    with Image.open(path) as gif:
        assert gif.format == "GIF" and gif.n_frames >= 2
