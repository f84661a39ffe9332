"""Sweeps: the grid is checked, a killed sweep restarted runs only what is missing, and
the same runs go to a Ray cluster."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from hissd.config import ConfigError
from hissd.data import DatasetInfo, dataset_path, read_info, write_dataset
from hissd.experiments.grid import SweepError, make_grid
from hissd.experiments.sweep import read_manifest, run_sweep
from hissd.runs import CHECKPOINT

SOURCES = ("3m", "5m_vs_6m", "9m_vs_10m")  # marine-hard's source tasks
# a smoke run: 4 updates, a checkpoint every 2, no evaluation
SMOKE = ("updates=4", "checkpoint_every=2", "log_every=1", "eval_tasks=none")
pytestmark = pytest.mark.xdist_group("sweep")


@pytest.fixture(scope="module")
def data_dir(marine_hard_files):
    return marine_hard_files


def test_grid_is_the_product_and_bad_names_fail_before_running():
    grid = make_grid(["bc-t", "hissd"], ["marine-hard"], ["expert", "medium"], [0, 1, 2], "tiny")
    assert len(grid) == 12
    # seed-major: a sweep stopped part-way has the same seeds of every method
    assert [g.name for g in grid[:4]] == [
        "bc-t/marine-hard/expert/seed0", "hissd/marine-hard/expert/seed0",
        "bc-t/marine-hard/expert/seed1", "hissd/marine-hard/expert/seed1"]
    with pytest.raises(ConfigError, match="unknown method 'bc-x'"):
        make_grid(["bc-x"], ["marine-hard"], ["expert"], [0], "tiny")
    with pytest.raises(SweepError, match="unknown quality 'good'"):
        make_grid(["bc-t"], ["marine-hard"], ["good"], [0], "tiny")
    with pytest.raises(ConfigError, match="unknown config field 'lr_x'"):
        make_grid(["bc-t"], ["marine-hard"], ["expert"], [0], "tiny", ["lr_x=1"])


def test_runs_start_seed_by_seed_the_costliest_of_a_seed_first():
    from pathlib import Path

    from hissd.experiments.lanes import start_order

    grid = make_grid(["bc-t", "hissd-no-planning", "hissd"], ["marine-hard"], ["expert"],
                     [0, 1], "tiny")  # fmt: skip
    order = start_order([(spec, [], Path(spec.name)) for spec in grid])
    assert [spec.name.replace("/marine-hard/expert", "") for spec, _, _ in order] == [
        "hissd/seed0", "hissd-no-planning/seed0", "bc-t/seed0",
        "hissd/seed1", "hissd-no-planning/seed1", "bc-t/seed1"]  # fmt: skip


def _commands(log):
    return [line for line in log.read_text().splitlines() if line.startswith("$ ")]


def test_a_killed_sweep_restarted_runs_only_what_is_missing(tmp_path, data_dir, random_dataset):
    results = tmp_path / "results"
    argv = [sys.executable, "-m", "hissd", "sweep", "--methods", "bc-t", "--seeds", "2",
            "--config", "tiny", "--results", str(results), "--data", str(data_dir),
            "--lanes", "1", "--no-collect", "--no-report", *SMOKE]  # fmt: skip
    sweep = subprocess.Popen(argv, start_new_session=True, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)  # fmt: skip
    deadline = time.time() + 400
    try:
        while time.time() < deadline:
            if (results / "manifest.json").exists():
                counts = json.loads((results / "manifest.json").read_text())["counts"]
                if counts.get("finished", 0) >= 1:
                    break
            assert sweep.poll() is None, "the sweep ended before it was killed"
            time.sleep(0.5)
        else:
            pytest.fail("no run finished in time")
    finally:
        os.killpg(sweep.pid, signal.SIGKILL)  # the sweep and the run it had started
        sweep.wait()

    first = results / "bc-t/marine-hard/expert/seed0"
    second = results / "bc-t/marine-hard/expert/seed1"
    assert (first / "summary.json").exists() and not (second / "summary.json").exists()
    finished_at = (first / "summary.json").stat().st_mtime_ns

    specs = make_grid(["bc-t"], ["marine-hard"], ["expert"], [0, 1], "tiny", SMOKE)
    manifest = run_sweep(specs, results, str(data_dir), lanes=1, progress=False)
    assert manifest["counts"] == {"finished": 2}
    # the finished run was not run again; the other one was (resumed or started)
    assert (first / "summary.json").stat().st_mtime_ns == finished_at
    assert len(_commands(first / "train.log")) == 1
    assert (second / "summary.json").exists()
    assert _commands(second / "train.log")[-1].endswith("--resume " + " ".join(
        [f"data_dir={data_dir.resolve()}", *SMOKE]))  # fmt: skip
    records = {r["name"]: r for r in read_manifest(results)["runs"]}
    assert records["bc-t/marine-hard/expert/seed1"]["returncode"] == 0

    # a finished run trained with another config is not silently reused
    longer = make_grid(["bc-t"], ["marine-hard"], ["expert"], [0], "tiny", ("updates=6",))
    with pytest.raises(SweepError, match=r"seed0/summary\.json: field 'train_config'.*updates"):
        run_sweep(longer, results, str(data_dir), lanes=1, progress=False)

    # nor one trained on other episodes than the files hold now (3m recollected)
    recollected = tmp_path / "recollected"
    shutil.copytree(data_dir, recollected)
    _, other = random_dataset("3m", seed=1)
    write_dataset(dataset_path(recollected, "3m", "expert"), other,
                  DatasetInfo(task="3m", quality="expert", seed=1))  # fmt: skip
    with pytest.raises(SweepError, match=r"seed0/summary\.json: field 'datasets' differs from "
                       r"the files in .*recollected \(the sha256 of 3m:"):  # fmt: skip
        run_sweep(specs, results, str(recollected), lanes=1, progress=False)
    # unless the sweep is told to keep them: nothing reruns, and the manifest says so
    manifest = run_sweep(specs, results, str(recollected), lanes=1, progress=False,
                         allow_other_data=True)  # fmt: skip
    assert manifest["counts"] == {"finished": 2}
    assert manifest["sweep"]["allow_other_data"] is True
    assert (first / "summary.json").stat().st_mtime_ns == finished_at
    # a checkpoint on other data cannot be finished on these files: refused before
    # anything runs, or with --allow-other-data set aside (kept) and started over
    cut = tmp_path / "cut"
    shutil.copytree(results, cut)
    partial = cut / "bc-t/marine-hard/expert/seed1"
    (partial / "summary.json").unlink()
    shutil.rmtree(cut / "bc-t/marine-hard/expert/seed0")  # its own refusal would come first
    with pytest.raises(SweepError, match=r"seed1/checkpoint\.json: field 'datasets' .*"
                       r"sha256 of 3m: its checkpoint trained on other episodes"):  # fmt: skip
        run_sweep(specs[1:], cut, str(recollected), lanes=1, progress=False)
    assert not (partial / "summary.json").exists()
    manifest = run_sweep(specs[1:], cut, str(recollected), lanes=1, progress=False,
                         allow_other_data=True)  # fmt: skip
    assert manifest["counts"] == {"finished": 1}
    assert (partial.with_name("seed1.other-data") / CHECKPOINT).exists()  # kept
    assert json.loads((partial / "summary.json").read_text())["datasets"]["3m"] == (
        read_info(dataset_path(recollected, "3m", "expert")).checksum)
    assert len(_commands(partial / "train.log")) == 1  # a new run dir: its first command


def test_runs_go_to_a_ray_cluster(tmp_path, data_dir, monkeypatch):
    ray = pytest.importorskip("ray")
    # Ray's workers default to niceness 15, which starves them beside the other tests
    monkeypatch.setenv("RAY_worker_niceness", "0")
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False,
             object_store_memory=100 * 1024**2)  # fmt: skip
    try:
        address = ray.get_runtime_context().gcs_address
        results = tmp_path / "results"
        argv = [sys.executable, "-m", "hissd", "sweep", "--methods", "bc-t", "--seeds", "1",
                "--config", "tiny", "--results", str(results), "--data", str(data_dir),
                "--ray", address, "--no-collect", "--no-report", *SMOKE]  # fmt: skip
        done = subprocess.run(argv, capture_output=True, text=True, timeout=900)
        assert done.returncode == 0, done.stderr[-2000:]
    finally:
        ray.shutdown()
    manifest = read_manifest(results)
    assert manifest["counts"] == {"finished": 1}
    assert manifest["sweep"]["executor"] == f"ray {address}"
    assert manifest["runs"][0]["worker"].startswith("ray node ")
    assert (results / "bc-t/marine-hard/expert/seed0/summary.json").exists()


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two cores")
def test_a_lane_out_of_work_lends_its_core_to_every_thread_of_a_running_run():
    from hissd.experiments.lanes import _CoreLending

    cores = sorted(os.sched_getaffinity(0))[:2]
    # a run with a second thread, started before the lending (as XLA's threads are)
    code = "import threading, time; threading.Thread(target=time.sleep, args=(30,)).start(); " \
           "print('ready', flush=True); time.sleep(30)"  # fmt: skip
    process = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        os.sched_setaffinity(process.pid, {cores[0]})
        assert process.stdout.readline().strip() == "ready"
        threads = os.listdir(f"/proc/{process.pid}/task")
        assert len(threads) >= 2
        assert all(os.sched_getaffinity(int(t)) == {cores[0]} for t in threads)
        lending = _CoreLending()
        lending.started(process.pid, {cores[0]})
        lending.lend({cores[1]})
        assert all(os.sched_getaffinity(int(t)) == set(cores) for t in threads)
        lending.finished(process.pid)
    finally:
        process.kill()
        process.wait()
