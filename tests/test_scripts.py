"""The shell scripts in ``scripts/`` that run ``hissd`` share ``scripts/common.sh``: each
works from the repository root and stops with one line when ``hissd`` is not on PATH,
before it starts any background job."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest


def _runs_hissd(script: Path) -> bool:
    code = [line.split("#", 1)[0] for line in script.read_text().splitlines()]
    return any(re.search(r"(^|[\s;(])hissd\s", line) for line in code)


SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
RUNNERS = sorted(p for p in SCRIPTS.glob("*.sh")
                 if p.name != "common.sh" and _runs_hissd(p))


def test_every_script_sources_common() -> None:
    assert len(RUNNERS) >= 9, [p.name for p in RUNNERS]
    for script in RUNNERS:
        assert '. "$(dirname "$0")/common.sh"' in script.read_text(), script.name


@pytest.mark.parametrize("script", RUNNERS, ids=[p.name for p in RUNNERS])
def test_script_stops_without_hissd(script: Path, tmp_path: Path) -> None:
    bare_path = os.pathsep.join(str(Path(shutil.which(tool)).parent)
                                for tool in ("bash", "dirname"))
    if shutil.which("hissd", path=bare_path):
        pytest.skip("hissd is installed system-wide")
    result = subprocess.run(["bash", str(script), "3m", "0"], cwd=tmp_path,
                            env={"PATH": bare_path}, capture_output=True, text=True,
                            timeout=30)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"{script}: hissd is not on PATH; activate the environment it is installed in"]
    assert not list(tmp_path.iterdir())  # nothing started, nothing written


def _script_tree(tmp_path: Path, *names: str) -> dict[str, str]:
    """A repository root at ``tmp_path`` holding ``scripts/common.sh`` and ``names``, and
    the environment to run them in: a ``hissd`` on PATH that does nothing."""
    (tmp_path / "scripts").mkdir()
    for name in ("common.sh", *names):
        shutil.copy(SCRIPTS / name, tmp_path / "scripts" / name)
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "hissd").write_text("#!/bin/sh\nexit 0\n")
    (bin_dir / "hissd").chmod(0o755)
    return {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}"}


def _fake_run(run: Path, finished: bool, step: int = 0) -> None:
    run.mkdir(parents=True)
    for name in ("config.json", "metrics.jsonl", "evaluations.jsonl"):
        (run / name).write_text("{}\n")
    if finished:
        (run / "summary.json").write_text("{}\n")
    else:
        (run / "checkpoint.json").write_text(f'{{"step": {step}}}\n')
        (run / "checkpoint.msgpack").write_bytes(b"\x80")


def test_saved_ablations_keep_finished_records_and_unfinished_checkpoints(tmp_path: Path) -> None:
    env = _script_tree(tmp_path, "save_in_progress.sh")
    runs = tmp_path / "runs" / "ablations-marine-hard"
    finished = "hissd-no-planning/marine-hard/expert/seed0"
    unfinished = "hissd-l2-loss/marine-hard/expert/seed0"
    _fake_run(runs / finished, finished=True)
    _fake_run(runs / unfinished, finished=False, step=300)
    subprocess.run(["bash", "scripts/save_in_progress.sh", "--ablations", "marine-hard"],
                   cwd=tmp_path, env=env, check=True, capture_output=True, timeout=60)

    kept = tmp_path / "results" / "small-ablations-marine-hard-expert"
    saved = tmp_path / "results" / "in-progress" / "ablations-marine-hard"
    # a finished run is committed with its records (a fresh clone's sweep skips it) even
    # before the rest of its seed is done, and not kept as in progress
    assert sorted(p.name for p in (kept / finished).iterdir()) == [
        "config.json", "evaluations.jsonl", "metrics.jsonl", "summary.json"]
    assert not (saved / finished).exists()
    assert not (kept / unfinished).exists()
    assert sorted(p.name for p in (saved / unfinished).iterdir()) == [
        "checkpoint.json", "checkpoint.msgpack", "config.json", "evaluations.jsonl",
        "metrics.jsonl"]

    # a fresh clone gets the checkpoint back; a run already further on keeps its own
    restore = ["bash", "-c", '. scripts/common.sh && restore_runs "$0" "$1"',
               str(saved), str(tmp_path / "fresh")]
    subprocess.run(restore, cwd=tmp_path, env=env, check=True, capture_output=True, timeout=60)
    assert (tmp_path / "fresh" / unfinished / "checkpoint.json").read_text() == '{"step": 300}\n'
    (tmp_path / "fresh" / unfinished / "checkpoint.json").write_text('{"step": 400}\n')
    subprocess.run(restore, cwd=tmp_path, env=env, check=True, capture_output=True, timeout=60)
    assert (tmp_path / "fresh" / unfinished / "checkpoint.json").read_text() == '{"step": 400}\n'


def test_the_ablations_run_one_sweep_per_quality_and_keep_records_beside_the_grid(
    tmp_path: Path,
) -> None:
    """Each quality is its own sweep (so two lanes share them), restored from its own
    variants' records only, and its finished runs land beside the grid's HiSSD runs."""
    env = _script_tree(tmp_path, "run_smac_ablations.sh")
    calls = tmp_path / "calls.log"
    # a hissd whose sweep finishes one variant's seed 0 and checkpoints another's
    (tmp_path / "bin" / "hissd").write_text(f"""#!/usr/bin/env bash
echo "$*" >> {calls}
[[ $1 == sweep ]] || exit 0
while [[ $# -gt 0 ]]; do
  case $1 in --results) results=$2 ;; --qualities) quality=$2 ;; esac; shift
done
d=$results/hissd-no-planning/marine-hard/$quality/seed0; mkdir -p $d
for f in config.json metrics.jsonl evaluations.jsonl summary.json; do echo '{{}}' > $d/$f; done
d=$results/hissd-l2-loss/marine-hard/$quality/seed0; mkdir -p $d
for f in config.json metrics.jsonl evaluations.jsonl; do echo '{{}}' > $d/$f; done
echo '{{"step": 200}}' > $d/checkpoint.json; printf x > $d/checkpoint.msgpack
""")
    kept = tmp_path / "results" / "smac-grid" / "marine-hard"
    _fake_run(kept / "hissd/marine-hard/medium/seed0", finished=True)  # the grid's own
    _fake_run(kept / "hissd-no-prediction/marine-hard/medium/seed1", finished=True)
    _fake_run(kept / "hissd-no-prediction/marine-hard/expert/seed1", finished=True)
    subprocess.run(["bash", "scripts/run_smac_ablations.sh", "0"], cwd=tmp_path,
                   env={**env, "QUALITIES": "medium medium-replay"}, check=True,
                   capture_output=True, timeout=60)  # fmt: skip

    sweeps = [line.split() for line in calls.read_text().splitlines() if line.startswith("sweep")]
    assert [(c[c.index("--qualities") + 1], c[c.index("--results") + 1]) for c in sweeps] == [
        ("medium", "runs/smac-ablations/marine-hard-medium"),
        ("medium-replay", "runs/smac-ablations/marine-hard-medium-replay")]
    assert all(c[c.index("--methods") + 1] == "hissd-no-planning,hissd-no-prediction,"
               "hissd-half-negative,hissd-l2-loss,hissd-no-specific" for c in sweeps)
    medium = tmp_path / "runs" / "smac-ablations" / "marine-hard-medium"
    assert (medium / "hissd-no-prediction/marine-hard/medium/seed1/summary.json").exists()
    assert not (medium / "hissd").exists()  # the grid's runs are not the sweep's
    assert not (medium / "hissd-no-prediction/marine-hard/expert").exists()
    for quality in ("medium", "medium-replay"):
        assert (kept / f"hissd-no-planning/marine-hard/{quality}/seed0/summary.json").exists()
        saved = (tmp_path / "results/in-progress/smac-ablations" / f"marine-hard-{quality}"
                 / f"hissd-l2-loss/marine-hard/{quality}/seed0")  # fmt: skip
        assert (saved / "checkpoint.msgpack").read_bytes() == b"x"
        assert not (kept / f"hissd-l2-loss/marine-hard/{quality}").exists()
    assert calls.read_text().splitlines()[-1].startswith("report results/smac-grid/marine-hard")


def test_the_plan_runs_its_steps_in_order_on_its_core(tmp_path: Path) -> None:
    env = _script_tree(tmp_path, "run_plan.sh")
    log = tmp_path / "steps.log"
    for name in ("run_smac_grid.sh", "run_smac_sensitivity.sh", "run_halfcheetah_long.sh",
                 "run_smac_ablations.sh"):
        stub = tmp_path / "scripts" / name
        stub.write_text(f'#!/usr/bin/env bash\necho "{name} $* ${{QUALITIES:-}}" >> {log}\n')
        stub.chmod(0o755)

    def plan(*args: str) -> list[str]:
        log.write_text("")
        subprocess.run(["bash", "scripts/run_plan.sh", *args], cwd=tmp_path, env=env,
                       check=True, capture_output=True, timeout=60)
        return [line.rstrip() for line in log.read_text().splitlines()]

    assert plan("smac", "0") == [
        "run_smac_grid.sh marine-easy 3 0", "run_smac_grid.sh stalker-zealot 3 0",
        "run_smac_ablations.sh 0", "run_smac_sensitivity.sh 0"]
    # the second lane takes the ablations from the other end
    assert plan("halfcheetah", "1", "--save") == [
        "run_halfcheetah_long.sh narrow 1 --save", "run_halfcheetah_long.sh wide 1 --save",
        "run_smac_sensitivity.sh 1 --save",
        "run_smac_ablations.sh 1 --save medium-replay medium-expert medium expert"]
    for bad in (("mujoco", "1"), ("smac", "0", "--sav")):
        result = subprocess.run(["bash", "scripts/run_plan.sh", *bad], cwd=tmp_path, env=env,
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
