"""The trainer on MaMuJoCo data: `hissd train --task-set halfcheetah` writes the run files
`hissd report` reads, with returns as the metric, and `hissd evaluate --checkpoint` plays
the run again; a run resumes to the same parameters; the loader refuses files of another
task or action size in one line."""

import json

import h5py
import numpy as np
import pytest

from hissd.benchmarks import load_training_datasets
from hissd.cli import main
from hissd.data.catalog import dataset_path
from hissd.data.errors import ShapeMismatchError, TaskMismatchError
from hissd.envs import get_task_set
from hissd.methods import build
from hissd.runs import CHECKPOINT, CONFIG, EVALUATIONS, METRICS, SUMMARY
from hissd.training import train

STEPS = 20  # per episode, of the data and of the evaluations


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    """Uniform-random data of the halfcheetah set's five source tasks, 2 short episodes
    each, written by `hissd data collect`."""
    out = tmp_path_factory.mktemp("data")
    assert main(["data", "collect", "--task-set", "halfcheetah", "--quality", "random",
                 "--episodes", "2", "--episode-limit", str(STEPS), "--out", str(out)]) == 0
    return out


def test_hissd_train_on_halfcheetah_writes_a_run_the_report_reads(data_dir, tmp_path, capsys):
    run = tmp_path / "results" / "bc" / "halfcheetah" / "random" / "seed0"
    assert main(["train", "--task-set", "halfcheetah", "--method", "bc", "--quality", "random",
                 "--config", "tiny", "--data", str(data_dir), "--out", str(run),
                 f"eval_episode_limit={STEPS}"]) == 0  # fmt: skip
    for name in (CONFIG, METRICS, EVALUATIONS, CHECKPOINT, SUMMARY):
        assert (run / name).exists(), name
    summary = json.loads((run / SUMMARY).read_text())
    task_set = get_task_set("halfcheetah")
    assert summary["tasks"] == list(task_set.source)
    assert summary["layout"] == "mamujoco-padded-v1" and summary["updates"] == 20
    assert list(summary["final"]) == list(task_set.tasks)  # source and unseen
    for result in summary["final"].values():
        assert result["metric"] == "return" and result["mean_length"] == STEPS
        assert len(result["episode_return"]) == 4  # the tiny preset's episodes
    metrics = [json.loads(line) for line in (run / METRICS).open()]
    assert [m["step"] for m in metrics] == [10, 20] and "bc_loss" in metrics[0]
    capsys.readouterr()
    assert main(["report", str(tmp_path / "results"), "--reps", "20"]) == 0
    report = (tmp_path / "results" / "report.md").read_text()
    assert "halfcheetah, random" in report and "average return" in report
    # the checkpoint plays again, on MaMuJoCo
    assert main(["evaluate", "--checkpoint", str(run), "--maps", "halfcheetah-front-foot",
                 "--episodes", "2", "--episode-limit", "5", "--out", str(tmp_path / "ev")]) == 0
    record = json.loads((tmp_path / "ev" / "evaluation.json").read_text())
    assert record["tasks"]["halfcheetah-front-foot"]["metric"] == "return"
    capsys.readouterr()
    assert main(["evaluate", "--checkpoint", str(run), "--maps", "halfcheetah-front-foot",
                 "--sample"]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert err.startswith("hissd: error: evaluate --sample") and "deterministically" in err


class Interrupted(Exception):
    pass


# TD3-BC: its delayed actor update and target networks are in the state; IQL: its
# normalisation of the data, computed at init, too
@pytest.mark.parametrize("name", ["td3-bc", "iql"])
def test_an_interrupted_run_resumes_to_the_same_parameters(data_dir, tmp_path, name):
    datasets = load_training_datasets("halfcheetah", "random", data_dir)
    method, config = build(name, "tiny", ["updates=6", "checkpoint_every=3",
                                              "log_every=1", "eval_tasks=none"])  # fmt: skip
    train(method, config, tmp_path / "full", datasets, progress=False)

    def kill_at_3(step):
        if step == 3:
            raise Interrupted

    with pytest.raises(Interrupted):
        train(method, config, tmp_path / "cut", datasets, progress=False, on_checkpoint=kill_at_3)
    train(method, config, tmp_path / "cut", datasets, resume=True, progress=False)
    full = (tmp_path / "full" / CHECKPOINT).read_bytes()
    assert (tmp_path / "cut" / CHECKPOINT).read_bytes() == full
    # the record names each task's data by the checksum its file gives
    from hissd.io import cpu_model
    from hissd.mamujoco.data import read_continuous_dataset
    from hissd.mamujoco.env import get_mujoco_task

    record = json.loads((tmp_path / "cut" / "config.json").read_text())
    for task, checksum in record["datasets"].items():
        _, info = read_continuous_dataset(dataset_path(data_dir, task, "random"),
                                          get_mujoco_task(task))  # fmt: skip
        assert checksum == info.checksum
        assert info.extras["collected_on"].startswith(cpu_model())  # where it was played
    assert set(record["datasets"]) == {spec.name for spec, _ in datasets}
    # and reading the files gives the same checksums, verified, without hashing them again
    from hissd.benchmarks import load_training_datasets_and_checksums

    assert load_training_datasets_and_checksums("halfcheetah", "random", data_dir)[1] == (
        record["datasets"])


def test_the_data_normalisation_travels_with_the_checkpoint(data_dir, tmp_path):
    """IQL's normaliser (the data's statistics) is in its checkpoint: the policy loaded
    from the run acts on features normalised with exactly those numbers, the function
    the training batch went through."""
    import jax
    import jax.numpy as jnp

    from hissd.layouts import MAMUJOCO_LAYOUT
    from hissd.mamujoco.sampler import TransitionSampler
    from hissd.methods.mujoco_common import Normaliser
    from hissd.trained import load_trained_policy

    datasets = load_training_datasets("halfcheetah", "random", data_dir)
    method, config = build("iql", "tiny", ["updates=2", "eval_tasks=none"])
    train(method, config, tmp_path, datasets, progress=False)
    loaded, params, _ = load_trained_policy(tmp_path, MAMUJOCO_LAYOUT)
    sampler = TransitionSampler(datasets, 8)
    expected = Normaliser.from_statistics(sampler.statistics(sampler.data), 1000.0)
    for got, want in zip(jax.tree.leaves(params["normaliser"]), jax.tree.leaves(expected),
                         strict=True):  # fmt: skip
        np.testing.assert_allclose(got, want, rtol=1e-6)
    assert float(jnp.abs(expected.feature_mean).max()) > 0.01  # not the identity
    batch = sampler.sample_tasks(sampler.data, jax.random.PRNGKey(0))
    obs, mask = batch.obs[0], batch.feature_mask[0]
    acted = loaded.policy.act(params, obs, mask, jax.random.PRNGKey(0))
    trained_on = expected.batch(batch).obs[0] * mask  # what the losses saw
    np.testing.assert_allclose(acted, loaded.actor.apply(params["actor"], trained_on),
                               rtol=1e-5, atol=1e-6)  # fmt: skip
    raw = loaded.actor.apply(params["actor"], obs * mask)
    assert not np.allclose(acted, raw, atol=1e-3)


def one_line_naming(error, path, field):
    text = str(error.value)
    assert "\n" not in text and str(path) in text and f"field {field!r}" in text
    return text


def test_a_file_of_another_task_or_action_size_is_refused(data_dir, tmp_path):
    import shutil

    # another task's file where the complete task's should be
    wrong = tmp_path / "wrong"
    for task in get_task_set("halfcheetah").source:
        source = "halfcheetah-front-shin" if task == "halfcheetah-complete" else task
        path = dataset_path(wrong, task, "random")
        path.parent.mkdir(parents=True)
        shutil.copy(dataset_path(data_dir, source, "random"), path)
    with pytest.raises(TaskMismatchError) as error:
        load_training_datasets("halfcheetah", "random", wrong)
    path = dataset_path(wrong, "halfcheetah-complete", "random")
    text = one_line_naming(error, path, "attrs['task']")
    assert "expected 'halfcheetah-complete', got 'halfcheetah-front-shin'" in text

    # actions of two dimensions per agent in the complete task's file
    shutil.copy(dataset_path(data_dir, "halfcheetah-complete", "random"), path)
    with h5py.File(path, "r+") as handle:
        for name in ("actions", "action_mask"):
            array = handle[name][()]
            del handle[name]
            handle.create_dataset(name, data=np.concatenate([array, array], axis=-1))
    with pytest.raises(ShapeMismatchError) as error:
        load_training_datasets("halfcheetah", "random", wrong)
    text = one_line_naming(error, path, "actions")
    assert "A = action_dim = 1" in text
