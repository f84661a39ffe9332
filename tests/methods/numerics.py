"""Every method's numbers on fixed data, recorded once and compared ever after, so that a
refactor of a method, its losses or the trainer cannot change what a committed result
means without a test saying so.

A record (``tests/methods/numerics/NAME.json``) holds, for a method's tiny training (fixed
data, seed and key): every metric of its first three updates, and a checksum of its
whole state after update 3 and after the last update (ODIS's tiny run reaches its second
phase only then). ``HISSD_RECORD_NUMERICS=1 pytest tests/methods -k numerics`` writes the
records instead of comparing; do it only for a change that is meant to move the numbers,
and say so in the commit.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import jax
import numpy as np

RECORDS = Path(__file__).parent / "numerics"
RECORDED_UPDATES = 3
# the records are made with the suite's fast XLA mode (conftest); on another x86 CPU the
# last bits of a few float reductions differ, which three Adam steps keep far below these
RTOL, ATOL = 1e-4, 1e-6


def checksum(tree) -> dict[str, float]:
    """Sum and sum of squares of every float leaf of ``tree`` (a method's whole state:
    parameters, optimiser moments, target networks): two numbers that move with any of them."""
    leaves = [np.asarray(x, dtype=np.float64) for x in jax.tree.leaves(tree)
              if jax.numpy.issubdtype(x.dtype, jax.numpy.inexact)]  # fmt: skip
    return {"sum": float(sum(x.sum() for x in leaves)),
            "sum_sq": float(sum((x * x).sum() for x in leaves)),
            "leaves": len(leaves)}  # fmt: skip


def numbers(metrics: list[dict], state_after_3, state_last) -> dict:
    """The record of one tiny training: ``metrics`` one dict per update."""
    first = [{k: np.asarray(v, dtype=np.float64).tolist() for k, v in sorted(m.items())}
             for m in metrics[:RECORDED_UPDATES]]  # fmt: skip
    return {"metrics": first, "state_after_3": checksum(state_after_3),
            "state_last": checksum(state_last), "updates": len(metrics)}


def check_or_record(name: str, measured: dict) -> None:
    """Compare ``measured`` with ``name``'s record (or write it, HISSD_RECORD_NUMERICS=1)."""
    path = RECORDS / f"{name}.json"
    if os.environ.get("HISSD_RECORD_NUMERICS") == "1":
        RECORDS.mkdir(exist_ok=True)
        path.write_text(json.dumps(measured, indent=1, sort_keys=True) + "\n")
        return
    recorded = json.loads(path.read_text())
    assert measured["updates"] == recorded["updates"]
    assert [sorted(m) for m in measured["metrics"]] == [sorted(m) for m in recorded["metrics"]]
    for i, (now, then) in enumerate(zip(measured["metrics"], recorded["metrics"], strict=True)):
        for term in then:
            np.testing.assert_allclose(now[term], then[term], rtol=RTOL, atol=ATOL,
                                       err_msg=f"{name}: {term} of update {i + 1}")  # fmt: skip
    for which in ("state_after_3", "state_last"):
        assert measured[which]["leaves"] == recorded[which]["leaves"], which
        for stat in ("sum", "sum_sq"):
            np.testing.assert_allclose(measured[which][stat], recorded[which][stat], rtol=RTOL,
                                       atol=ATOL, err_msg=f"{name}: {which} {stat}")  # fmt: skip
