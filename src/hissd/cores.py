"""The CPU cores this process may use: a sweep's lanes, parallel compilation of
evaluators, collection chunks and MaMuJoCo workers all size themselves by it."""

from __future__ import annotations

import os


def available_cores() -> list[int]:
    """The cores this process may run on (its affinity where the OS has one, e.g. a
    ``taskset``-pinned sweep lane; otherwise every core)."""
    if hasattr(os, "sched_getaffinity"):
        return sorted(os.sched_getaffinity(0))
    return list(range(os.cpu_count() or 1))
