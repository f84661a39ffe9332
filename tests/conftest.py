"""Shared test settings: JAX on the CPU, compiled with cheap optimisation.

The suite compiles SMAX for dozens of maps and runs each program only briefly, so XLA's
expensive backend passes cost more time than they save; numbers do not change.
"""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("XLA_FLAGS", "--xla_backend_optimization_level=0")
