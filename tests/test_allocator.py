"""The allocator a sweep's runs start with: what ``HISSD_ALLOCATOR`` asks for is what the
child process gets, and a bad value stops with one line."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from hissd import allocator
from hissd.allocator import KEEP_PAGES, find_jemalloc, run_environment
from hissd.errors import HissdError
from hissd.experiments.lanes import _run_command

LIBRARY = "/opt/lib/libjemalloc.so.2"  # need not exist: only the environment is built


def test_auto_preloads_jemalloc_that_keeps_its_pages():
    env = run_environment({"PATH": "/bin"}, library=LIBRARY)
    assert env == {"PATH": "/bin", "LD_PRELOAD": LIBRARY, "MALLOC_CONF": KEEP_PAGES}
    assert KEEP_PAGES == "dirty_decay_ms:-1,muzzy_decay_ms:-1"


def test_the_users_preloads_and_malloc_conf_are_kept():
    env = run_environment({"LD_PRELOAD": "/x/libfoo.so", "MALLOC_CONF": "narenas:1"},
                          library=LIBRARY)  # fmt: skip
    assert env["LD_PRELOAD"] == f"{LIBRARY} /x/libfoo.so"
    assert env["MALLOC_CONF"] == "narenas:1"
    preloaded = {"LD_PRELOAD": "/y/libjemalloc.so.2"}  # already there: not twice
    assert run_environment(preloaded, library=LIBRARY) == preloaded


def test_system_leaves_the_environment_as_it_is():
    env = {"HISSD_ALLOCATOR": "system", "PATH": "/bin"}
    assert run_environment(env, library=LIBRARY) == env


def test_an_unknown_choice_names_the_variable_and_the_choices():
    with pytest.raises(HissdError, match=r"HISSD_ALLOCATOR='tcmalloc': expected one of "
                                         r"auto, jemalloc, system"):  # fmt: skip
        run_environment({"HISSD_ALLOCATOR": "tcmalloc"}, library=LIBRARY)


def test_jemalloc_asked_for_but_missing_is_an_error_auto_is_not(monkeypatch):
    monkeypatch.setattr(allocator, "find_jemalloc", lambda: None)
    with pytest.raises(HissdError, match="HISSD_ALLOCATOR=jemalloc: no jemalloc shared library"):
        run_environment({"HISSD_ALLOCATOR": "jemalloc"})
    assert run_environment({"PATH": "/bin"}) == {"PATH": "/bin"}


needs_jemalloc = pytest.mark.skipif(find_jemalloc() is None, reason="jemalloc not installed")


@needs_jemalloc
def test_a_lanes_run_gets_jemalloc_keeping_its_pages(tmp_path: Path, monkeypatch):
    """The whole path a sweep uses: the lane's child process has jemalloc mapped, with the
    setting that keeps pages, and records it as a run's provenance does."""
    monkeypatch.delenv("LD_PRELOAD", raising=False)
    monkeypatch.delenv("MALLOC_CONF", raising=False)
    probe = "from hissd.allocator import allocator_in_use; print(allocator_in_use())"
    for choice, expected in [("auto", f"jemalloc ({KEEP_PAGES})"), ("system", "system")]:
        monkeypatch.setenv("HISSD_ALLOCATOR", choice)
        log = tmp_path / f"{choice}.log"
        code, _ = _run_command([sys.executable, "-c", probe], log, None)
        assert code == 0
        assert log.read_text().splitlines()[-1] == expected


@needs_jemalloc
def test_jemalloc_changes_no_number():
    """The same float work under both allocators gives the same bytes."""
    program = ("import jax, jax.numpy as jnp; k = jax.random.PRNGKey(0); "
               "x = jax.random.normal(k, (512, 512)); "
               "print(jnp.tanh(x @ x.T).sum(0).tobytes().hex())")  # fmt: skip

    def output(choice: str) -> str:
        env = run_environment({"HISSD_ALLOCATOR": choice, "JAX_PLATFORMS": "cpu"})
        run = subprocess.run([sys.executable, "-c", program], env=env, capture_output=True,
                             text=True, check=True)  # fmt: skip
        return run.stdout

    outputs = [output("system"), output("jemalloc")]
    assert outputs[0] == outputs[1] and len(outputs[0]) > 1000


def _command_allocator(tmp_path: Path, command: list[str], env: dict[str, str]) -> list[str]:
    """The allocator lines of ``hissd COMMAND`` run as a program (``main()`` reading
    ``sys.argv``): each process that reaches its exit prints the one it ran under."""
    program = ("import atexit, sys; from hissd.allocator import allocator_in_use; "
               "atexit.register(lambda: print('allocator:', allocator_in_use())); "
               f"sys.argv = ['hissd', *{command!r}]; "
               "from hissd.cli import main; sys.exit(main())")  # fmt: skip
    run = subprocess.run([sys.executable, "-c", program], env=env, cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert run.returncode == 0, run.stderr
    return [line for line in run.stdout.splitlines() if line.startswith("allocator:")]


@needs_jemalloc
def test_a_command_started_by_hand_restarts_once_under_jemalloc(tmp_path: Path):
    """The whole command runs in the restarted process (the first one exits through
    ``execve``, never reaching its exit), under jemalloc keeping its pages; ``system`` and
    the quick commands do not restart."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("LD_PRELOAD", "MALLOC_CONF", "HISSD_ALLOCATOR")}  # fmt: skip
    listing = ["data", "list", str(tmp_path)]
    assert _command_allocator(tmp_path, listing, env) == [f"allocator: jemalloc ({KEEP_PAGES})"]
    assert _command_allocator(tmp_path, listing, {**env, "HISSD_ALLOCATOR": "system"}) == [
        "allocator: system"]  # fmt: skip
    assert _command_allocator(tmp_path, ["tasks"], env) == ["allocator: system"]


def test_without_jemalloc_a_command_runs_as_it_is(tmp_path: Path):
    """Where no library is found (CI), nothing restarts and nothing changes."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("LD_PRELOAD", "MALLOC_CONF", "HISSD_ALLOCATOR")}  # fmt: skip
    env["HISSD_ALLOCATOR"] = "system" if find_jemalloc() else "auto"
    assert _command_allocator(tmp_path, ["data", "list", str(tmp_path)], env) == [
        "allocator: system"]  # fmt: skip
