"""The method-agnostic trainer: an interrupted run resumes to the same parameters."""

import json

import pytest

from hissd.methods.hissd import Hissd, HissdConfig
from hissd.runs import CHECKPOINT, CheckpointMismatchError
from hissd.training import TrainConfig, train

TINY = HissdConfig(dim=16, mlp_dim=32, contrastive_samples=8)
RUN = TrainConfig(updates=4, batch_per_task=2, checkpoint_every=2, log_every=1)


class Interrupted(Exception):
    pass


def test_resume_reproduces_the_uninterrupted_run(tmp_path, random_dataset):
    datasets = [random_dataset("3m"), random_dataset("4m")]
    method = Hissd(TINY)
    train(method, RUN, tmp_path / "full", datasets, progress=False, evaluate_tasks=[])

    def kill_at_2(step):
        if step == 2:
            raise Interrupted

    with pytest.raises(Interrupted):
        train(method, RUN, tmp_path / "cut", datasets, progress=False, evaluate_tasks=[],
              on_checkpoint=kill_at_2)  # fmt: skip
    first = json.loads((tmp_path / "cut" / "checkpoint.json").read_text())
    assert first["step"] == 2
    summary = train(method, RUN, tmp_path / "cut", datasets, resume=True, progress=False,
                    evaluate_tasks=[])  # fmt: skip

    full = (tmp_path / "full" / CHECKPOINT).read_bytes()
    assert (tmp_path / "cut" / CHECKPOINT).read_bytes() == full
    metrics = lambda run: [json.loads(x) for x in (tmp_path / run / "metrics.jsonl").open()]
    timing = ("wall_s", "peak_memory_gb")  # of the processes, not of the training
    strip = lambda rows: [{k: v for k, v in r.items() if k not in timing} for r in rows]
    assert strip(metrics("cut")) == strip(metrics("full"))
    assert [m["step"] for m in metrics("cut")] == [1, 2, 3, 4]
    # the training time goes on from the first segment's: the summary and the resumed
    # segment's metric lines count both segments (wall_s of the log rises throughout)
    walls = [m["wall_s"] for m in metrics("cut")]
    assert walls == sorted(walls) and walls[2] >= first["wall_s"]
    assert summary["wall_s"] >= first["wall_s"] + (walls[3] - walls[2])
    # every run says how much memory it took (a test process holds hundreds of MB at least)
    assert 0.1 < summary["peak_memory_gb"] < 64
    assert all(0.1 < m["peak_memory_gb"] <= summary["peak_memory_gb"] for m in metrics("cut")[2:])

    # a checkpoint of another config is refused with the differing field named
    other = Hissd(HissdConfig(dim=16, mlp_dim=32, contrastive_samples=8, beta=0.5))
    with pytest.raises(CheckpointMismatchError, match="beta"):
        train(other, RUN, tmp_path / "full", datasets, resume=True, progress=False,
              evaluate_tasks=[])  # fmt: skip


def test_fast_and_optimized_compilation_agree_to_float_precision(random_dataset):
    """The ``fast`` compile mode changes how XLA builds the program, not what it computes:
    BC-t's initial parameters and first update's losses agree with the optimised build's
    to float precision (parameters after several Adam steps do not: Adam turns last-bit
    differences of near-zero gradients into steps of size lr)."""
    import jax
    import numpy as np

    from hissd.compilation import compiler_options
    from hissd.data.sampler import MultiTaskSampler
    from hissd.methods.bc import BcConfig, BehaviourCloning
    from hissd.training import sample_and_init, sample_and_update

    method = BehaviourCloning(BcConfig(dim=16, mlp_dim=32))
    # one task: the optimised build of a two-task step takes twice as long to compile, and
    # each task's slice is the same program
    sampler = MultiTaskSampler([random_dataset("3m")], 2)
    key = jax.random.PRNGKey(0)
    # explicit options: the suite's XLA_FLAGS make every default compilation fast
    optimized = {"xla_backend_optimization_level": 3, "xla_cpu_use_fusion_emitters": True}
    out = {}
    for name, options in (("fast", compiler_options("fast")), ("optimized", optimized)):
        init = jax.jit(sample_and_init(method, sampler)).lower(sampler.data, key)
        state = init.compile(options)(sampler.data, key)
        step = jax.jit(sample_and_update(method, sampler))
        _, metrics = step.lower(state, sampler.data, key, 0).compile(options)(
            state, sampler.data, key, 0
        )
        out[name] = jax.device_get((jax.tree.leaves(state), metrics))
    for fast, opt in zip(out["fast"][0], out["optimized"][0], strict=True):
        np.testing.assert_allclose(fast, opt, rtol=1e-5, atol=1e-7)
    assert out["fast"][1].keys() == out["optimized"][1].keys()
    for name, value in out["fast"][1].items():
        np.testing.assert_allclose(value, out["optimized"][1][name], rtol=1e-5, err_msg=name)


def test_a_run_on_files_records_the_checksums_its_read_verified(tmp_path, random_dataset,
                                                                monkeypatch):
    """A run that reads its data from files takes each task's sha256 from the read, which
    verified the decoded arrays against it: the arrays are not hashed a second time, and
    the record gives the checksum the file gives."""
    import hissd.training
    from hissd.benchmarks import load_training_datasets_and_checksums
    from hissd.data.hdf5 import read_dataset, write_dataset
    from hissd.data.info import DatasetInfo
    from hissd.methods.bc import BcConfig, BehaviourCloning
    from hissd.training import dataset_checksums

    data = tmp_path / "data"
    for task in ("3m", "5m"):
        write_dataset(data / task / "expert.h5", random_dataset(task)[1],
                      DatasetInfo(task, "expert"))  # fmt: skip
    datasets, checksums = load_training_datasets_and_checksums(
        "marine-easy", "expert", data, tasks=("3m", "5m"))
    assert checksums == dataset_checksums(datasets)
    assert checksums["5m"] == read_dataset(data / "5m" / "expert.h5")[1].checksum

    def no_second_pass(_):
        raise AssertionError("the trainer hashed data that reading the files had verified")

    monkeypatch.setattr(hissd.training, "dataset_checksums", no_second_pass)
    config = TrainConfig(task_set="marine-easy", quality="expert", data_dir=str(data),
                         source_maps=("3m", "5m"), updates=1, batch_per_task=2,
                         checkpoint_every=1, log_every=1)  # fmt: skip
    summary = train(BehaviourCloning(BcConfig(dim=16, mlp_dim=32)), config, tmp_path / "run",
                    progress=False, evaluate_tasks=[])  # fmt: skip
    assert summary["datasets"] == checksums


def test_a_run_records_its_data_and_resumes_only_on_the_same(tmp_path, random_dataset):
    """The record names the data by sha256 (the checksum the file and its card give), so a
    checkpoint refuses data that changed under the same directory; a checkpoint written
    before runs recorded their data resumes."""
    from hissd.data.hdf5 import read_dataset, write_dataset
    from hissd.data.info import DatasetInfo
    from hissd.methods.bc import BcConfig, BehaviourCloning

    spec, episodes = random_dataset("3m")
    write_dataset(tmp_path / "3m.h5", episodes, DatasetInfo("3m", "expert"))
    # the episodes as read (stored trimmed) and the checksum the file and its card give
    stored, info = read_dataset(tmp_path / "3m.h5")
    first, second = (spec, stored), random_dataset("4m")
    method = BehaviourCloning(BcConfig(dim=16, mlp_dim=32))  # the quickest to compile
    config = TrainConfig(updates=2, batch_per_task=2, checkpoint_every=1, log_every=1)
    run = tmp_path / "run"
    train(method, config, run, [first, second], progress=False, evaluate_tasks=[])
    record = json.loads((run / "config.json").read_text())
    assert record["datasets"]["3m"] == info.checksum
    assert set(record["datasets"]) == {"3m", "4m"}
    assert json.loads((run / "summary.json").read_text())["datasets"] == record["datasets"]

    # other episodes of 4m under the same name: refused, naming the task
    changed = random_dataset("4m", seed=1)
    longer = TrainConfig(updates=3, batch_per_task=2, checkpoint_every=1, log_every=1)
    with pytest.raises(CheckpointMismatchError, match=r"field 'datasets' .*sha256 of 4m"):
        train(method, longer, run, [first, changed], resume=True, progress=False,
              evaluate_tasks=[])  # fmt: skip

    # a checkpoint record without the field (written by an earlier hissd) resumes
    meta_path = (run / CHECKPOINT).with_suffix(".json")
    meta = json.loads(meta_path.read_text())
    del meta["datasets"]
    meta_path.write_text(json.dumps(meta))
    summary = train(method, longer, run, [first, changed], resume=True, progress=False,
                    evaluate_tasks=[])  # fmt: skip
    assert summary["updates"] == 3 and summary["datasets"]["4m"] != record["datasets"]["4m"]
