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
    assert (DEFAULT_POLICY_DIR / "shared" / "3m" / "expert.msgpack").exists()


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
    # the licence text travels with the wheel, and its metadata names it
    assert any(name.endswith(".dist-info/licenses/LICENSE") for name in shipped)
    metadata = next(n for n in shipped if n.endswith(".dist-info/METADATA"))
    assert "License-Expression: Apache-2.0" in zipfile.ZipFile(wheel).read(metadata).decode()


def test_the_code_cites_only_what_the_repository_holds():
    """References point at the paper or at docs/design.md (in the repository), never at a
    project-internal spec that users do not have; the design note's cited sections exist."""
    import re

    root = Path(__file__).resolve().parents[1]
    design = (root / "docs" / "design.md").read_text()
    sections = set(re.findall(r"^## (\d+)\.", design, flags=re.M))
    for path in sorted((root / "src" / "hissd").rglob("*.py")):
        text = path.read_text()
        assert not re.search(r"\bSPEC\b", text), f"{path}: cites SPEC"
        for number in re.findall(r"design\.md,? section (\d+)", text):
            assert number in sections, f"{path}: cites docs/design.md section {number}"
