"""Aggregate statistics over runs and tasks with rliable (Agarwal et al., NeurIPS 2021).

The protocol (docs/design.md section 7) asks for the interquartile mean (IQM) of the
per-run, per-task scores with
95 % stratified-bootstrap confidence intervals, and we add rliable's probability of
improvement of each method over behaviour cloning. Scores are final win rates in [0, 1];
the tables print them in percent. The bootstrap resamples runs within each task
(stratified), with a fixed random state, so a report is reproducible.

Probability of improvement compares two methods run by run, so it uses the seeds both
methods have (rliable's bootstrap resamples the two score matrices together).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from rliable import library as rly
from rliable import metrics

from hissd.runs import RunResult

# (point estimate, lower, upper); the bounds are None where one run gives no interval
Interval = tuple[float, float | None, float | None]


@dataclass(frozen=True)
class ScoreMatrix:
    """Scores ``[runs, tasks]`` of one method, one row per seed."""

    seeds: tuple[int, ...]
    tasks: tuple[str, ...]
    scores: np.ndarray

    def for_seeds(self, seeds: Sequence[int]) -> np.ndarray:
        rows = [self.seeds.index(s) for s in seeds]
        return self.scores[rows]


def score_matrices(
    runs: Sequence[RunResult], tasks: Sequence[str], which: str = "final"
) -> dict[str, ScoreMatrix]:
    """``{method: ScoreMatrix}`` of the runs that evaluated every one of ``tasks``."""
    by_method: dict[str, list[RunResult]] = {}
    for run in runs:
        rates = getattr(run, which)
        if all(t in rates for t in tasks):
            by_method.setdefault(run.method, []).append(run)
    out = {}
    for method, method_runs in by_method.items():
        method_runs = sorted(method_runs, key=lambda r: r.seed)
        scores = np.array([[getattr(r, which)[t] for t in tasks] for r in method_runs])
        out[method] = ScoreMatrix(tuple(r.seed for r in method_runs), tuple(tasks), scores)
    return out


def _estimates(score_dict, func, reps: int, seed: int):
    # rliable's StratifiedBootstrap draws its resamples from NumPy's global generator
    # (np.random.choice in update_indices), not from the random_state it is given, so the
    # global generator is seeded for the call (and restored after it) to make a report
    # the same every time it is written
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():
            # arch deprecates the ``random_state`` rliable passes; results are unchanged
            warnings.simplefilter("ignore", FutureWarning)
            return rly.get_interval_estimates(
                score_dict, func, reps=reps, random_state=np.random.RandomState(seed)
            )
    finally:
        np.random.set_state(saved)


def _interval(point: np.ndarray, bounds: np.ndarray) -> Interval:
    return float(np.ravel(point)[0]), float(np.ravel(bounds[0])[0]), float(np.ravel(bounds[1])[0])


def iqm_intervals(
    matrices: dict[str, ScoreMatrix], reps: int = 2_000, seed: int = 0
) -> dict[str, Interval]:
    """IQM of each method's ``[runs, tasks]`` scores with a 95 % stratified-bootstrap CI;
    a method with one run gets its IQM and no bounds (``None``): resampling one run per
    task gives it back unchanged, an interval of width 0 that claims a certainty one
    seed does not have."""
    several = {m: s.scores for m, s in matrices.items() if len(s.seeds) >= 2}
    out: dict[str, Interval] = {}
    if several:
        points, intervals = _estimates(
            several, lambda x: np.array([metrics.aggregate_iqm(x)]), reps, seed
        )
        out = {m: _interval(points[m], intervals[m]) for m in several}
    for m, s in matrices.items():
        if m not in several:
            out[m] = (float(metrics.aggregate_iqm(s.scores)), None, None)
    return {m: out[m] for m in matrices}


def hissd_over_intervals(
    matrices: dict[str, ScoreMatrix], reps: int = 2_000, seed: int = 0
) -> dict[str, Interval | None]:
    """P(HiSSD > m) for every other method m, with m as the baseline of
    :func:`improvement_intervals`: the pair in the order that P(HiSSD > BC-best) is
    bootstrapped in the probability-of-improvement column (the order fixes the
    resamples), so one probability has one number wherever a report prints it."""
    if "hissd" not in matrices:
        return {}
    hissd = matrices["hissd"]
    return {m: improvement_intervals({"hissd": hissd, m: x}, m, reps, seed)["hissd"]
            for m, x in matrices.items() if m != "hissd"}  # fmt: skip


def probability_of_improvement(scores_x: np.ndarray, scores_y: np.ndarray) -> float:
    """P(X > Y) averaged over tasks for ``[runs, tasks]`` score matrices: rliable's
    ``metrics.probability_of_improvement`` (Agarwal et al. 2021, Eq. 4: per task the
    Mann-Whitney U statistic over every pair of runs, ties counting one half, divided by
    the number of pairs), the same numbers without its per-task ``scipy.stats`` calls. A
    bootstrap evaluates it once per resample, and rliable's version costs ~8 ms a call:
    minutes per table of a grid report (tested equal to it)."""
    x, y = np.asarray(scores_x)[:, None, :], np.asarray(scores_y)[None, :, :]
    return float(np.mean((x > y).mean((0, 1)) + 0.5 * (x == y).mean((0, 1))))


def improvement_intervals(
    matrices: dict[str, ScoreMatrix], baseline: str, reps: int = 2_000, seed: int = 0
) -> dict[str, Interval | None]:
    """P(method > baseline), averaged over tasks, with a 95 % bootstrap CI, on the seeds
    both have (None where they share fewer than two)."""
    if baseline not in matrices:
        return {}
    base = matrices[baseline]
    out: dict[str, Interval | None] = {}
    for method, matrix in matrices.items():
        if method == baseline:
            continue
        shared = sorted(set(matrix.seeds) & set(base.seeds))
        if len(shared) < 2:
            out[method] = None
            continue
        pair = {method: [matrix.for_seeds(shared), base.for_seeds(shared)]}
        points, intervals = _estimates(
            pair, lambda x, y: np.array([probability_of_improvement(x, y)]), reps, seed
        )
        out[method] = _interval(points[method], intervals[method])
    return out
