"""Failures that end cleanly: a diverging run stops at its first non-finite value, every
JSON file is strict, a failed write is one line and leaves nothing half-written, a run
has one writer, and sweeps and behaviour learners killed at random end bit-identical to
uninterrupted ones (docs/robustness.md counts what these tests try)."""

import json
import os
import random
import resource
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from hissd.cli import main
from hissd.errors import NonFiniteError, WriteError
from hissd.experiments.grid import make_grid
from hissd.experiments.report import write_report
from hissd.experiments.sweep import RunsFailedError, read_manifest, run_sweep
from hissd.io import to_json, write_json
from hissd.locks import DirectoryLockedError, hold
from hissd.methods import build
from hissd.runs import CHECKPOINT, METRICS, STOPPED, SUMMARY, load_runs, stopped_runs
from hissd.training import train

pytestmark = pytest.mark.xdist_group("failures")
SOURCES = ("3m", "5m_vs_6m", "9m_vs_10m")  # marine-hard's
SMOKE = ("updates=4", "checkpoint_every=2", "log_every=1", "eval_tasks=none")
# a learning rate that overflows the first updates' parameters
DIVERGE = ("lr=1e12", "updates=12", "checkpoint_every=1", "log_every=1", "eval_tasks=none")


def strict_loads(text: str):
    """``json.loads`` that refuses NaN and infinities, as jq, browsers and most other
    languages' readers do."""

    def refuse(constant):
        raise ValueError(f"non-standard JSON constant {constant}")

    return json.loads(text, parse_constant=refuse)


def error_lines(stderr: str) -> list[str]:
    """The command's error lines (progress bars and libraries' warnings aside)."""
    return [line for line in stderr.splitlines() if line.startswith("hissd: error:")]


def assert_strict_json_files(root: Path) -> int:
    """Every JSON and JSON-lines file under ``root`` parses strictly; returns how many."""
    count = 0
    for path in sorted(root.rglob("*.json*")):
        if path.suffix == ".json":
            strict_loads(path.read_text())
        elif path.suffix == ".jsonl":
            for line in path.read_text().splitlines():
                strict_loads(line)
        else:
            continue
        count += 1
    return count


@pytest.fixture(scope="module")
def smax_data(marine_hard_files):
    return marine_hard_files


@pytest.fixture(scope="module")
def cheetah_data(tmp_path_factory):
    out = tmp_path_factory.mktemp("cheetah")
    assert main(["data", "collect", "--task-set", "halfcheetah", "--quality", "random",
                 "--episodes", "2", "--episode-limit", "20", "--out", str(out)]) == 0
    return out


# ------------------------------------------------------------------------ 1. divergence
def test_a_diverging_run_stops_at_its_first_nonfinite_value(tmp_path, random_dataset):
    method, config = build("bc-t", "tiny", DIVERGE)
    datasets = [random_dataset("3m"), random_dataset("4m")]
    run = tmp_path / "run"
    with pytest.raises(NonFiniteError) as stopped:
        train(method, config, run, datasets=datasets, progress=False)
    record = json.loads((run / STOPPED).read_text())
    assert str(stopped.value) == record["message"]
    assert f"bc-t stopped at update {record['update']}:" in record["message"]
    assert "is not finite (NaN or infinite)" in record["message"]
    assert 1 < record["update"] <= 12 and not (run / SUMMARY).exists()
    # nothing non-finite was written: every logged line and the kept checkpoint are finite
    lines = [strict_loads(line) for line in (run / METRICS).read_text().splitlines()]
    assert [m["step"] for m in lines] == list(range(1, record["update"]))
    assert all(v is not None for m in lines for v in m.values())
    kept = json.loads((run / "checkpoint.json").read_text())
    assert kept["step"] == record["update"] - 1
    assert record["checkpoint"] == f"update {kept['step']} in {run / CHECKPOINT}"
    assert record["checkpoint"] in record["message"]
    # --resume says why it stopped instead of diverging again
    with pytest.raises(NonFiniteError, match=r"stopped\.json: .*resuming would stop there again"):
        train(method, config, run, datasets=datasets, resume=True, progress=False)
    # a fresh start of the same directory forgets the record
    healthy, config = build("bc-t", "tiny", SMOKE)
    train(healthy, config, run, datasets=datasets, progress=False)
    assert (run / SUMMARY).exists() and not (run / STOPPED).exists()


def test_the_issue_command_a_td3bc_run_at_lr_1e12_exits_non_zero(cheetah_data, tmp_path,
                                                                  capsys):  # fmt: skip
    run = tmp_path / "td3"
    code = main(["train", "--method", "td3-bc", "--task-set", "halfcheetah", "--config", "tiny",
                 "--quality", "random", "--data", str(cheetah_data), "--out", str(run),
                 "lr=1e12", "updates=50", "eval_episode_limit=5"])  # fmt: skip
    err = error_lines(capsys.readouterr().err)
    assert code == 2 and len(err) == 1 and "td3-bc stopped at update" in err[0], err
    assert not (run / SUMMARY).exists() and (run / STOPPED).exists()
    assert assert_strict_json_files(run) >= 2


def test_a_sweep_records_a_diverged_run_as_failed_and_the_report_lists_it(tmp_path, smax_data):
    results = tmp_path / "results"
    fine = make_grid(["bc-t"], ["marine-hard"], ["expert"], [0], "tiny", SMOKE)
    run_sweep(fine, results, str(smax_data), lanes=1, progress=False)
    bad = make_grid(["bc-r"], ["marine-hard"], ["expert"], [0], "tiny", DIVERGE)
    with pytest.raises(RunsFailedError, match=r"1 of 1 runs failed .* bc-r/marine-hard/"
                                              r"expert/seed0: .*is not finite"):  # fmt: skip
        run_sweep(bad, results, str(smax_data), lanes=1, progress=False)
    record = {r["name"]: r for r in read_manifest(results)["runs"]}["bc-r/marine-hard/expert/seed0"]
    assert record["status"] == "failed" and "bc-r stopped at update" in record["error"]
    # started again, the sweep does not rerun it (it would stop at the same update)
    log = results / record["log"]
    before = log.read_text()
    with pytest.raises(RunsFailedError):
        run_sweep(bad, results, str(smax_data), lanes=1, progress=False)
    assert log.read_text() == before
    # the report averages the finished run only and lists the stopped one below
    runs, stopped = load_runs(results), stopped_runs(results)
    assert [r.method for r in runs] == ["bc-t"] and [s["method"] for s in stopped] == ["bc-r"]
    paths = write_report(runs, tmp_path / "report", reps=20, stopped=stopped)
    text = paths["markdown"].read_text()
    assert "## Runs that stopped before the end (1, not in the tables)" in text
    tables = text.split("## Runs that stopped")[0]
    assert "bc-r" not in tables
    assert strict_loads(paths["json"].read_text())["stopped"][0]["method"] == "bc-r"


# ----------------------------------------------------------------------- 2. strict JSON
def test_non_finite_numbers_are_written_as_null():
    import jax.numpy as jnp
    import numpy as np

    record = {"a": float("nan"), "b": [np.float32("inf"), 1.5], "c": np.array([np.nan, 2.0]),
              "d": jnp.array(-jnp.inf), "e": (np.int64(3), True, None, "x")}  # fmt: skip
    assert strict_loads(to_json(record)) == {"a": None, "b": [None, 1.5], "c": [None, 2.0],
                                              "d": None, "e": [3, True, None, "x"]}  # fmt: skip


def test_every_record_the_project_writes_is_strict_json(tmp_path, smax_data):
    """A sweep with a finished and a stopped run, its manifest and report, and the
    records of the PPO and SAC behaviour learners."""
    import dataclasses

    from hissd.behavior.ppo import train as train_ppo
    from hissd.behavior.ppo_config import PPOConfig
    from hissd.mamujoco.sac import train as train_sac
    from hissd.mamujoco.sac_config import SACConfig

    results = tmp_path / "results"
    run_sweep(make_grid(["bc-t"], ["marine-hard"], ["expert"], [0], "tiny", SMOKE), results,
              str(smax_data), lanes=1, progress=False)  # fmt: skip
    with pytest.raises(RunsFailedError):
        run_sweep(make_grid(["bc-t"], ["marine-hard"], ["expert"], [1], "tiny", DIVERGE),
                  results, str(smax_data), lanes=1, progress=False)  # fmt: skip
    write_report(load_runs(results), results, reps=20, stopped=stopped_runs(results))
    ppo = PPOConfig(map="3m", agent="mappo", num_envs=4, rollout_steps=8, hidden=16,
                    entity_width=8, epochs=2, minibatches=2, eval_episodes=4,
                    replay_episodes=2, compile="fast", eval_every_steps=32,
                    total_env_steps=64)  # fmt: skip
    train_ppo(ppo, tmp_path / "ppo", progress=False)
    sac = SACConfig(task="halfcheetah-back-thigh", num_envs=2, total_env_steps=80,
                    random_steps=40, buffer_size=200, batch_size=8, hidden=16,
                    update_every=10, episode_limit=20, eval_every_steps=40, eval_episodes=2)
    train_sac(sac, tmp_path / "sac", progress=False)
    # and a behaviour learner that diverges stops the same way
    with pytest.raises(NonFiniteError, match=r"SAC stopped at update \d+: .* is not finite"):
        train_sac(dataclasses.replace(sac, lr=1e12), tmp_path / "sac-nan", progress=False)
    assert not (tmp_path / "sac-nan" / SUMMARY).exists()
    kinds = {p.name for p in tmp_path.rglob("*.json*")}
    assert {"manifest.json", "summary.json", "config.json", "metrics.jsonl", "stopped.json",
            "evaluations.jsonl", "report.json", "marl_eval.json", "checkpoint.json"} <= kinds
    assert assert_strict_json_files(tmp_path) >= 20


# ------------------------------------------------------------------------ 3. full disk
def _limited(limit_bytes: int):
    """A ``preexec_fn`` that caps the size of any file the child writes (RLIMIT_FSIZE; a
    write past it fails with EFBIG, as on a full disk)."""
    return lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))


def _hissd(args, **kwargs):
    # no compilation cache: a cache entry is a file the size limit would refuse too
    env = {**os.environ, "HISSD_COMPILATION_CACHE": "off"}
    return subprocess.run([sys.executable, "-m", "hissd", *args], capture_output=True,
                          text=True, timeout=300, env=env, **kwargs)  # fmt: skip


def _no_partial_files(directory: Path) -> list[Path]:
    return [p for p in directory.rglob("*") if p.name.endswith(".tmp")]


def test_a_file_size_limit_ends_collection_with_one_line(tmp_path):
    out = tmp_path / "data"
    done = _hissd(["data", "collect", "--task-set", "halfcheetah", "--quality", "random",
                   "--episodes", "2", "--episode-limit", "20", "--out", str(out)],
                  preexec_fn=_limited(4_000))  # fmt: skip
    err = error_lines(done.stderr)
    assert done.returncode == 2, done.stderr[-2000:]
    assert len(err) == 1 and "random.h5: cannot write it: file too large" in err[0], err
    assert "Traceback" not in done.stderr
    assert not list(out.rglob("*.h5")) and _no_partial_files(tmp_path) == []


SAVE_TWICE = textwrap.dedent("""
    import resource, sys
    import numpy as np
    from hissd.errors import HissdError
    from hissd.runs import save_checkpoint
    run, limit = sys.argv[1], int(sys.argv[2])
    save_checkpoint(run, {"w": np.zeros(10, np.float32)}, 1, {"config": "x"}, 1.0)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    try:
        save_checkpoint(run, {"w": np.zeros(100_000, np.float32)}, 2, {"config": "x"}, 2.0)
    except HissdError as e:
        print(e)
""")


def test_a_checkpoint_that_does_not_fit_keeps_the_previous_one(tmp_path):
    from pathlib import Path as P

    run = tmp_path / "run"
    done = subprocess.run([sys.executable, "-c", SAVE_TWICE, str(run), "100000"],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"{P(run) / CHECKPOINT}: cannot write it: file too large" in done.stdout
    assert json.loads((run / "checkpoint.json").read_text())["step"] == 1
    assert (run / CHECKPOINT).stat().st_size < 1000 and _no_partial_files(tmp_path) == []


READ_ONLY_WRITE = textwrap.dedent("""
    import sys
    from hissd.errors import HissdError
    from hissd.io import write_json
    try:
        write_json(sys.argv[1], {"after": True})
    except HissdError as e:
        print(e)
""")


def _read_only_argv(directory: Path, argv: list[str]) -> tuple[list[str], str]:
    """``argv`` run where ``directory`` is read-only, and the cause it will meet: for a
    user, the directory's mode (``permission denied``); for root, whom no mode stops, a
    read-only bind mount of it in a mount namespace of the child's own (``read-only file
    system``), where ``unshare`` may make one."""
    if os.geteuid() != 0:
        directory.chmod(0o555)
        return argv, "permission denied"
    probe = subprocess.run(["unshare", "-m", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip("running as root without unshare -m: no directory is read-only to root")
    d = str(directory)
    script = (f"mount --bind {d} {d} && mount -o remount,bind,ro {d} {d} && exec "
              + " ".join(f"'{a}'" for a in argv))  # fmt: skip
    return ["unshare", "-m", "sh", "-c", script], "read-only file system"


def test_a_read_only_directory_is_one_line(tmp_path):
    results = tmp_path / "results"
    results.mkdir()
    write_json(results / "manifest.json", {"before": True})
    argv, cause = _read_only_argv(results, [sys.executable, "-c", READ_ONLY_WRITE,
                                            str(results / "manifest.json")])  # fmt: skip
    try:
        done = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    finally:
        results.chmod(0o755)
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"manifest.json: cannot write it: {cause}" in done.stdout, done.stdout
    assert json.loads((results / "manifest.json").read_text()) == {"before": True}
    assert _no_partial_files(tmp_path) == []


def test_a_write_error_names_the_cause_by_errno(tmp_path):
    import errno

    from hissd.errors import write_failure

    for code, words in ((errno.ENOSPC, "no space left on the device"),
                        (errno.EFBIG, "file too large"), (errno.EROFS, "read-only file system")):
        error = write_failure(tmp_path / "x.h5", OSError(code, os.strerror(code)))
        assert (isinstance(error, WriteError) and str(error).endswith(words)) or words in str(error)


# --------------------------------------------------------------------- 4. one writer
def test_a_held_directory_is_refused_and_a_killed_holder_leaves_no_stale_lock(tmp_path):
    refused = rf"{tmp_path}: this run is being written by pid {os.getpid()} on "
    with hold(tmp_path, "run"), pytest.raises(DirectoryLockedError, match=refused),  \
            hold(tmp_path, "run"):
        pass
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import time
        from hissd.locks import hold
        with hold({str(tmp_path)!r}, "sweep"):
            print("held", flush=True)
            time.sleep(60)
    """)], stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(DirectoryLockedError, match=rf"by pid {holder.pid} "), \
                hold(tmp_path, "sweep"):
            pass
    finally:
        holder.kill()
        holder.wait()
    with hold(tmp_path, "sweep"):  # the kernel released it with the process
        pass


def test_two_sweeps_on_one_results_directory_do_not_train_one_run_twice(tmp_path, smax_data):
    results = tmp_path / "results"
    specs = make_grid(["bc-t"], ["marine-hard"], ["expert"], [0], "tiny", SMOKE)
    errors = []

    def second():
        try:
            run_sweep(specs, results, str(smax_data), lanes=1, progress=False)
        except DirectoryLockedError as e:
            errors.append(str(e))

    with hold(results, "sweep"):  # as a first sweep does while it runs
        thread = threading.Thread(target=second)
        thread.start()
        thread.join()
    assert len(errors) == 1 and "this sweep is being written by pid" in errors[0]
    # and a trainer on a run directory a live process writes is refused in one line
    run = results / "bc-t/marine-hard/expert/seed0"
    with hold(run, "run"):
        done = _hissd(["train", "--method", "bc-t", "--config", "tiny", "--data", str(smax_data),
                       "--out", str(run), *SMOKE])  # fmt: skip
    err = error_lines(done.stderr)
    assert done.returncode == 2 and len(err) == 1, done.stderr[-2000:]
    assert "this run is being written by pid" in err[0] and "Traceback" not in done.stderr
    assert not (run / METRICS).exists()


# ---------------------------------------------------------------- 5. kill storms
def _written(root: Path, pattern: str) -> set[tuple[str, int]]:
    return {(str(p), p.stat().st_mtime_ns) for p in root.glob(pattern) if p.exists()}


def _kill_storm(argv: list[str], root: Path, pattern: str, kills: int, env: dict, seed: int,
                group: bool = True, finish: bool = True) -> int:  # fmt: skip
    """Start ``argv``, SIGKILL it once a file matching ``pattern`` under ``root`` is
    (re)written and a random moment later, ``kills`` times, then (``finish``) let it
    finish; returns the kills made. ``group``: kill its whole process group (a sweep and
    its runs); else the process alone (its runs must then die with it)."""
    rng = random.Random(seed)
    made = 0
    while made < kills:
        before = _written(root, pattern)
        child = subprocess.Popen(argv, env=env, start_new_session=True,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        started = time.time()
        # one kill in four during the start (imports, compilation, reading the checkpoint),
        # the others a moment after a checkpoint: in an update, an evaluation or a write
        early = rng.uniform(0.3, 3.0) if rng.random() < 0.25 else None
        while child.poll() is None and time.time() < started + 240:
            if early is not None and time.time() > started + early:
                break
            if _written(root, pattern) - before:
                time.sleep(rng.uniform(0.0, 0.08))
                break
            time.sleep(0.01)
        if child.poll() is not None:  # finished before it could be killed
            break
        if group:
            os.killpg(child.pid, signal.SIGKILL)
        else:
            child.kill()
        child.wait()
        made += 1
    if finish:
        child = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=600)
        assert child.returncode == 0, child.stderr[-3000:]
    return made


storm = pytest.mark.xdist_group("kill-storms")  # apart from the rest: a minute or two


@pytest.fixture(scope="module")
def child_env(tmp_path_factory):
    """The children's environment: one compilation cache, so restarts load their programs."""
    cache = tmp_path_factory.mktemp("jax-cache")
    return {**os.environ, "HISSD_COMPILATION_CACHE": str(cache)}


@storm
def test_a_sweep_killed_again_and_again_ends_bit_identical(tmp_path, smax_data, child_env):
    smoke = ("updates=6", "checkpoint_every=1", "log_every=1", "eval_tasks=none")
    def argv(results):
        return [sys.executable, "-m", "hissd", "sweep", "--methods", "bc-t", "--seeds", "2",
                "--config", "tiny", "--results", str(results), "--data", str(smax_data),
                "--lanes", "1", "--no-collect", "--no-report", *smoke]  # fmt: skip

    whole = tmp_path / "whole"
    assert subprocess.run(argv(whole), env=child_env, capture_output=True).returncode == 0
    killed = tmp_path / "killed"
    runs = killed / "bc-t/marine-hard/expert"
    made = _kill_storm(argv(killed), runs, "seed0/checkpoint.json", 2, child_env, seed=0,
                       finish=False)  # fmt: skip
    # then the sweep alone (not its group): its run dies with it, so the restart finds the
    # run directory free
    made += _kill_storm(argv(killed), runs, "seed*/checkpoint.json", 1, child_env, seed=1,
                        group=False)  # fmt: skip
    assert made == 3
    for seed in (0, 1):
        a, b = whole / f"bc-t/marine-hard/expert/seed{seed}", runs / f"seed{seed}"
        assert (a / CHECKPOINT).read_bytes() == (b / CHECKPOINT).read_bytes(), seed
        steps = [strict_loads(line)["step"] for line in (b / METRICS).read_text().splitlines()]
        assert steps == [1, 2, 3, 4, 5, 6]


@storm
@pytest.mark.parametrize("learner", ["ppo", "sac"])
def test_a_behaviour_learner_killed_five_times_ends_bit_identical(tmp_path, child_env,
                                                                  learner):  # fmt: skip
    if learner == "ppo":
        args = ["--map", "3m", "--steps", "640", "num_envs=4", "rollout_steps=8", "hidden=16",
                "entity_width=8", "epochs=2", "minibatches=2", "eval_episodes=4",
                "replay_episodes=2", "compile=fast", "eval_every_steps=32", "agent=mappo"]
    else:
        args = ["--map", "halfcheetah-back-thigh", "--steps", "600", "num_envs=2",
                "random_steps=40", "buffer_size=200", "batch_size=8", "hidden=16",
                "update_every=10", "episode_limit=20", "eval_every_steps=40", "eval_episodes=2"]

    def argv(out):
        return [sys.executable, "-m", "hissd", "behavior", "train", "--out", str(out), *args]

    whole, killed = tmp_path / "whole", tmp_path / "killed"
    done = subprocess.run(argv(whole), env=child_env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-3000:]
    made = _kill_storm(argv(killed), killed, "ckpt_*.json", 5, child_env, seed=2)
    assert made == 5
    final = "resume.msgpack"  # the whole learner state: parameters, optimiser, key, buffer
    assert (whole / final).read_bytes() == (killed / final).read_bytes()
    ckpts = sorted(p.name for p in whole.glob("ckpt_*.msgpack"))
    assert ckpts == sorted(p.name for p in killed.glob("ckpt_*.msgpack"))
    for name in ckpts:
        assert (whole / name).read_bytes() == (killed / name).read_bytes(), name


def test_the_robustness_page_names_these_tests_and_counts_its_rows():
    """docs/robustness.md stays true: every test it names is here, its table has as many
    rows as its count says, and the kills it counts are the ones these tests make."""
    import re

    page = (Path(__file__).resolve().parents[1] / "docs" / "robustness.md").read_text()
    named = set(re.findall(r"`(test_[a-z0-9_]+)`", page))
    here = {name for name in globals() if name.startswith("test_")}
    assert named and named <= here, named - here
    table = page.split("## What we tried and what happened")[1].split("\n\n")[1]
    rows = [line for line in table.splitlines() if line.startswith("| ")][1:]  # the header
    flat = " ".join(page.split())
    assert f"**Counts**: {len(rows)} failure cases tried here" in flat
    assert "13 SIGKILLs survived per suite run (3 of a sweep, 5 of PPO, 5 of SAC)" in flat


def test_a_sweep_that_cannot_write_its_manifest_stops_with_the_one_line(tmp_path, smax_data,
                                                                         monkeypatch):  # fmt: skip
    """A write that fails in a lane (the manifest, as a run finishes on a full disk) ends
    the sweep with that WriteError in the caller, not a thread's traceback."""
    import hissd.experiments.sweep as sweep_module

    calls = []
    real = sweep_module.write_json

    def failing(path, obj):
        calls.append(path)
        if len(calls) >= 3:  # after the first records: the lane's "finished"
            raise WriteError(f"{path}: cannot write it: no space left on the device")
        return real(path, obj)

    monkeypatch.setattr(sweep_module, "write_json", failing)
    specs = make_grid(["bc-t"], ["marine-hard"], ["expert"], [0], "tiny", SMOKE)
    with pytest.raises(WriteError, match=r"manifest\.json: cannot write it: no space left"):
        run_sweep(specs, tmp_path / "results", str(smax_data), lanes=1, progress=False)
