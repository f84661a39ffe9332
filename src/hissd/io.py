"""Small file helpers shared by every writer: atomic writes and run provenance.

Every file the project writes whole (datasets, cards, checkpoints, configs, summaries,
reports, plots) goes through :func:`atomic_write_bytes` or :func:`temporary_sibling`: it
is written under a temporary name in the same directory, then renamed, so an interrupted
run never leaves a half-written file under the final name. Logs (``metrics.jsonl``,
``evaluations.jsonl``, behaviour ``log.jsonl``) are the exception: they are appended a
line at a time, so an interruption can cut at most the last line; readers skip a line
that does not parse, and a resumed run rewrites the log up to its checkpoint (atomically)
before appending again.

A write that fails (no space left, a file-size limit, a read-only directory) is a
:class:`~hissd.errors.WriteError`: one line naming the path and the cause, the temporary
file removed, the file under the final name as it was. JSON is strict (:func:`to_json`):
a NaN or an infinity is written as ``null``, so every reader (jq, a browser, another
language's parser) reads every file.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import json
import math
import os
import platform
import secrets
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path
from typing import Any

import jax
import numpy as np

from hissd.allocator import allocator_in_use
from hissd.errors import writing

RECORDED_PACKAGES = ("hissd", "jax", "jaxlib", "flax", "optax", "jaxmarl", "numpy", "h5py")


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` via a temporary file and ``os.replace``
    (:func:`atomic_write_files` of one file).

    Raises:
        WriteError: the directory cannot be made or written, or the disk is full.
    """
    path = Path(path)
    atomic_write_files({path: data})
    return path


def atomic_write_files(files: dict[Path, bytes]) -> None:
    """Write several files that belong together (a checkpoint's state and its record):
    every temporary file is written in full first (where a full disk fails, leaving the
    old files as they were), then each is renamed onto its name, in the order given."""
    temporaries = []
    try:
        for path, data in files.items():
            with writing(path):
                path.parent.mkdir(parents=True, exist_ok=True)
                fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp",
                                           dir=path.parent)  # fmt: skip
                temporaries.append(tmp)
                os.fchmod(fd, 0o666 & ~umask())
                with os.fdopen(fd, "wb") as f:
                    f.write(data)
                    f.flush()
                    os.fsync(f.fileno())
        for path, tmp in zip(files, temporaries, strict=True):
            with writing(path):
                os.replace(tmp, path)
    finally:
        for tmp in temporaries:
            Path(tmp).unlink(missing_ok=True)


def umask() -> int:
    """The process's file-creation mask (read without changing it)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def temporary_sibling(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path``, renamed onto it when the block succeeds.

    Same directory, so ``os.replace`` is an atomic rename on one filesystem. The name is
    fresh, so the file is created with the usual permissions (``mkstemp`` would make 0600).
    """
    with writing(path):
        path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        with writing(path):
            yield temporary
            with open(temporary, "rb+") as handle:
                os.fsync(handle.fileno())
            os.replace(temporary, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode())


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    return atomic_write_text(path, to_json(obj, indent=2) + "\n")


def to_json(obj: Any, indent: int | None = None) -> str:
    """Strict JSON of ``obj`` (dicts, lists, numbers, strings, NumPy and JAX arrays and
    scalars, paths): a NaN or an infinity becomes ``null``, as RFC 8259 has no such
    numbers and strict readers refuse Python's ``NaN``."""
    return json.dumps(_finite(obj), indent=indent, allow_nan=False)


def _finite(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, (str, int, bool)) or x is None:
        return x
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, (np.generic, np.ndarray, jax.Array)):
        return _finite(np.asarray(x).tolist())
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"cannot write {type(x).__name__} as JSON")


def package_versions() -> dict[str, str]:
    """Installed versions of the packages that decide a run's numbers."""
    versions = {}
    for name in RECORDED_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def git_revision() -> str:
    """The source tree's git commit (``+dirty`` with uncommitted changes), or ``unknown``."""
    src = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=src, capture_output=True, text=True, timeout=5
        )
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=src, capture_output=True, text=True, timeout=5,
        )  # fmt: skip
        return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def peak_memory_gb() -> float:
    """This process's peak resident memory so far, in GiB (``getrusage``: Linux reports
    kB, macOS bytes)."""
    import resource
    unit = 1024**3 if sys.platform == "darwin" else 1024**2
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / unit


def cpu_model() -> str:
    """The processor's model name (``/proc/cpuinfo``; elsewhere what ``platform`` knows).

    Recorded because XLA compiles for the host CPU's instruction set: the same program
    with the same seed rounds differently on another processor, and sampled episodes then
    diverge (Stalker-Zealot expert data collected by the same code, versions and seed on
    two machines hashed differently)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def cpu_features() -> str:
    """A short digest of the processor's instruction-set flags (``/proc/cpuinfo``), or
    ``""``: virtual machines may name every processor generation alike ("AMD EPYC"), and
    XLA compiles for the flags, so they tell apart machines that round differently."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                flags = " ".join(sorted(line.partition(":")[2].split()))
                return hashlib.sha256(flags.encode()).hexdigest()[:8]
    except OSError:
        pass
    return ""


def collection_machine() -> str:
    """Where episodes were played, as a dataset's ``extras['collected_on']`` records it:
    the CPU model, its instruction-set digest (:func:`cpu_features`), the architecture
    and the jaxlib build (bit-for-bit reproducible only on the same)."""
    try:
        jaxlib = "jaxlib " + metadata.version("jaxlib")
    except metadata.PackageNotFoundError:
        jaxlib = "jaxlib not installed"
    features = cpu_features()
    flags = f", cpu flags {features}" if features else ""
    return f"{cpu_model()}{flags}, {platform.machine()}, {jaxlib}"


def provenance() -> dict[str, Any]:
    """What a result file records about where it came from."""
    return {
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "git_revision": git_revision(),
        "versions": package_versions(),
        "python": platform.python_version(),
        "machine": f"{platform.machine()}, {os.cpu_count()} cpus, jax {jax.default_backend()}",
        "cpu": cpu_model(),
        "allocator": allocator_in_use(),
    }
