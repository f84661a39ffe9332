"""An installed hissd, not only a clone, carries the committed behaviour policies."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from hissd.behavior.policies import DEFAULT_POLICY_DIR

ROOT = Path(__file__).resolve().parents[1]


def test_the_policy_directory_is_inside_the_package():
    import hissd

    assert DEFAULT_POLICY_DIR.parent == Path(hissd.__file__).resolve().parent
    assert (DEFAULT_POLICY_DIR / "3m" / "expert.msgpack").exists()


@pytest.mark.skipif(not (ROOT / "pyproject.toml").exists(), reason="needs the source tree")
def test_the_wheel_ships_every_committed_policy_file(tmp_path):
    pytest.importorskip("setuptools")
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation",
         "--quiet", "--wheel-dir", str(tmp_path)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert build.returncode == 0, build.stderr[-2000:]
    (wheel,) = tmp_path.glob("hissd-*.whl")
    shipped = set(zipfile.ZipFile(wheel).namelist())
    committed = {
        "hissd/" + str(path.relative_to(DEFAULT_POLICY_DIR.parent))
        for path in DEFAULT_POLICY_DIR.rglob("*") if path.is_file()
    }  # fmt: skip
    assert committed and committed <= shipped, sorted(committed - shipped)[:5]
