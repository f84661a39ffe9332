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
