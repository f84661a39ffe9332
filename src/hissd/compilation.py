"""How XLA compiles the project's programs: ``optimized`` (the default) or ``fast``.

A tiny run (the test suite, ``hissd demo --tiny``) spends most of its time compiling:
on this 2-core CPU the tiny HiSSD update takes ~80 s to compile and 0.15 s to run, and
each SMAX evaluator ~8 s to compile and a fraction of a second to play. ``fast``
compiles with LLVM's optimisation level 0 and XLA's older elemental fusion emitters
instead of the MLIR ones, which cuts those compile times by about 4x (21 s and 2 s);
the programs then run about 3.5x slower. The numbers are not bit-identical across modes
(tiny HiSSD parameters differ by ~1e-4 after three updates), so the mode is part of a
run's config: a run is resumed, and reused by a sweep, only in the mode it was trained
in. Measured in ``benchmarks/compile_time.py``. Real experiments keep ``optimized``.

The ``hissd`` command keeps compiled programs in JAX's persistent compilation cache
(:func:`use_persistent_cache`), so a run after the first at the same shapes loads its
update and evaluators instead of compiling them: a BC-t run on Marine-Hard medium data
took 7.2 min with an empty cache and 2.5 min in the next seed (docs/performance.md,
Compilation).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from hissd.errors import HissdError

COMPILE_MODES: dict[str, dict[str, Any] | None] = {
    "optimized": None,  # XLA's defaults
    "fast": {"xla_backend_optimization_level": 0, "xla_cpu_use_fusion_emitters": False},
}


def compiler_options(mode: str) -> dict[str, Any] | None:
    """The XLA compiler options of a compile mode (raises on an unknown mode)."""
    if mode not in COMPILE_MODES:
        raise HissdError(
            f"config field 'compile' is {mode!r}, expected one of {', '.join(COMPILE_MODES)}"
        )
    return COMPILE_MODES[mode]


def jit(fun: Callable, mode: str = "optimized", **kwargs: Any) -> Callable:
    """``jax.jit(fun)`` compiled in ``mode``."""
    import jax

    return jax.jit(fun, compiler_options=compiler_options(mode), **kwargs)


def xla_flags(mode: str) -> str:
    """``XLA_FLAGS`` that make every compilation of a process use ``mode``, jitted by this
    package or not (set it before JAX starts its backend: a test suite's conftest)."""
    return " ".join(f"--{k}={str(v).lower()}" for k, v in (compiler_options(mode) or {}).items())


CACHE_ENV = "HISSD_COMPILATION_CACHE"


def compilation_cache_dir(environ: Mapping[str, str] = os.environ) -> Path | None:
    """Where the ``hissd`` command keeps compiled programs: JAX's own
    ``JAX_COMPILATION_CACHE_DIR`` when set, else ``$HISSD_COMPILATION_CACHE``, else
    ``$XDG_CACHE_HOME/hissd/jax`` (``~/.cache/hissd/jax``); ``None`` when
    ``HISSD_COMPILATION_CACHE`` is ``off``. JAX keys every entry by the program, the
    compiler options (the compile mode) and the JAX and XLA versions, so a cached program
    is the one that would be compiled: same numbers."""
    if environ.get(CACHE_ENV, "").lower() == "off":
        return None
    chosen = environ.get("JAX_COMPILATION_CACHE_DIR") or environ.get(CACHE_ENV)
    if chosen:
        return Path(chosen)
    home = environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(home) / "hissd" / "jax"


def use_persistent_cache(environ: dict[str, str] | None = None) -> Path | None:
    """Turn JAX's persistent compilation cache on for this process and the processes it
    starts (``hissd sweep``'s runs) in :func:`compilation_cache_dir`, through
    ``JAX_COMPILATION_CACHE_DIR`` in ``environ`` (default ``os.environ``), and in JAX's
    config where JAX is already imported; off, silently, where the directory cannot be
    made (compiling then works as without it). Programs that compile in under a second
    are not stored. Returns the directory in use."""
    import sys

    environ = os.environ if environ is None else environ
    path = compilation_cache_dir(environ)
    if path is None:
        return None
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    environ["JAX_COMPILATION_CACHE_DIR"] = str(path)
    if "jax" in sys.modules and environ is os.environ:
        sys.modules["jax"].config.update("jax_compilation_cache_dir", str(path))
    return path
