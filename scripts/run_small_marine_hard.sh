#!/usr/bin/env bash
# HiSSD, BC-t and ODIS at the `small` preset on Marine-Hard data of one quality, 3 seeds,
# in two lanes pinned to one core each (two unpinned XLA processes on 2 cores ran HiSSD 3x
# slower than alone). Missing datasets are collected first, one map per core (3m's expert
# data runs rollout search: 8.5 min of one core for its 2000 episodes). Finished runs
# (summary.json) are skipped; killed ones resume from their checkpoint, and runs kept in
# results/in-progress/ by scripts/save_in_progress.sh are restored first (a fresh clone).
#   [FAMILY=independent|shared] scripts/run_small_marine_hard.sh [QUALITY]
# (default: expert; FAMILY: the behaviour family whose data, default shared, in data/FAMILY;
# the committed results/small-marine-hard-* tables are the shared family's)
# Runs: runs/METHOD/marine-hard/QUALITY/seedN (FAMILY=independent:
# runs/independent/METHOD/...), logs beside them; then
#   scripts/collect_small_results.sh runs marine-hard QUALITY
set -euo pipefail
. "$(dirname "$0")/common.sh"
quality=${1:-expert} family=${FAMILY:-shared}
root=runs
[[ $family == shared ]] || root=runs/$family
collect() {
  local core=$1 map=$2
  [[ -f "data/$family/$map/$quality.h5" ]] && return
  taskset -c "$core" hissd data collect --maps "$map" --quality "$quality" --family "$family" \
    > "data/$family/collect-$map-$quality.log" 2>&1 && echo "collected data/$family/$map/$quality.h5"
}
mkdir -p "data/$family"
{ collect 0 9m_vs_10m; } & { collect 1 3m; collect 1 5m_vs_6m; } & wait
run() {
  local core=$1 method=$2 seed=$3 out="$root/$2/marine-hard/$quality/seed$3"
  local saved="results/in-progress/small-marine-hard-$quality${root#runs}/$2/seed$3"
  # a run kept by scripts/save_in_progress.sh: finished, or resumed from its checkpoint
  [[ ! -d "$out" && -d "$saved" ]] && { mkdir -p "$out"; cp "$saved"/* "$out/"; }
  [[ -f "$out/summary.json" ]] && { echo "skip $out"; return; }
  mkdir -p "$out"
  taskset -c "$core" hissd train --method "$method" --task-set marine-hard --family "$family" \
    --quality "$quality" --seed "$seed" --config small --out "$out" --resume >> "$out.log" 2>&1 \
    && echo "done $out" || echo "failed $out (see $out.log); run the script again to resume it"
}
# Every HiSSD run is in lane 0 and the rest in lane 1 (HiSSD ~44 min, ODIS ~19, BC-t ~8
# per run on the expert data: 132 and 81 minutes). The lanes were laid out when two HiSSD
# runs did not fit side by side in 24 GB (10.7 GB each plus their evaluations: one was
# killed for memory); since a run holds its data once, two HiSSD-family runs peak at
# 9.0-9.1 GB each (scripts/run_small_ablations.sh both), so they would now fit
lane0() { run 0 hissd 0; run 0 hissd 1; run 0 hissd 2; }
lane1() { run 1 bc-t 0; run 1 odis 0; run 1 bc-t 1; run 1 odis 1; run 1 bc-t 2; run 1 odis 2; }
lane0 & lane1 & wait
