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
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax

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
    return jax.jit(fun, compiler_options=compiler_options(mode), **kwargs)


def xla_flags(mode: str) -> str:
    """``XLA_FLAGS`` that make every compilation of a process use ``mode``, jitted by this
    package or not (set it before JAX starts its backend: a test suite's conftest)."""
    return " ".join(f"--{k}={str(v).lower()}" for k, v in (compiler_options(mode) or {}).items())
