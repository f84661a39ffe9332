#!/usr/bin/env bash
# HiSSD and its five ablations (the paper's Table 3) at the `small` preset on one task
# set's expert data, 3 seeds, through `hissd sweep`, pinned to one core or on both. Seed by
# seed (the sweep's order), so that a stopped session leaves whole seeds: finished runs'
# records (config, metrics, evaluations, summary; no checkpoint) are copied into the
# committed results/small-ablations-TASKSET-expert/ by `scripts/save_in_progress.sh
# --ablations TASKSET` (while the sweep runs, and by this script at its end), and a
# restart on a fresh clone copies them back so that the sweep skips them. Missing
# datasets are collected first (data/).
#   scripts/run_small_ablations.sh [CORE|both] [TASK_SET]     (default: 0 stalker-zealot)
# Cost on Marine-Hard: see CORE `both` below. On Stalker-Zealot (one core of the 2-core
# CPU): ~6 s per HiSSD update at the small preset with the core to itself, ~10 s beside
# other work (its expert episodes average 57-64 steps, 3-4x Marine-Hard's), and 11 GB of
# memory (measured before the data were held once): 60-100 min per run,
# 18-30 core-hours for the 18; a killed run resumes from its last checkpoint (every 100
# updates), so the sweep carries over sessions (on a fresh clone too, after
# `scripts/save_in_progress.sh --ablations TASK_SET` and a commit).
# Log: runs/ablations-TASKSET.log. Report: hissd report results/small-ablations-TASKSET-expert
set -euo pipefail
. "$(dirname "$0")/common.sh"
core=${1:-0} task_set=${2:-stalker-zealot}
sweep=runs/ablations-$task_set
kept=results/small-ablations-$task_set-expert
methods=hissd,hissd-no-planning,hissd-no-prediction,hissd-half-negative,hissd-l2-loss,hissd-no-specific
mkdir -p "$sweep" "$kept"

# a fresh clone: unfinished runs kept by `scripts/save_in_progress.sh --ablations TASK_SET`
# resume from their checkpoints, and the committed records make the sweep skip what is done
restore_runs "results/in-progress/ablations-$task_set" "$sweep"
for summary in "$kept"/*/"$task_set"/expert/seed*/summary.json; do
  [ -f "$summary" ] || continue
  run=$(dirname "$summary") rel=${run#"$kept"/}
  [ -f "$sweep/$rel/summary.json" ] || { mkdir -p "$sweep/$rel"; cp "$run"/* "$sweep/$rel/"; }
done

# HiSSD's own runs of the small comparison (scripts/run_small_marine_hard.sh: same preset,
# data and seeds) are the ablation table's HiSSD row: reuse the finished ones (the sweep
# checks that their configs are this sweep's and refuses them otherwise)
for summary in runs/hissd/"$task_set"/expert/seed*/summary.json; do
  [ -f "$summary" ] || continue
  run=$(dirname "$summary") dest="$sweep/hissd/$task_set/expert/$(basename "$(dirname "$summary")")"
  [ -f "$dest/summary.json" ] || copy_run_records "$run" "$dest"
done

# CORE `both`: two runs at a time, one per core (the sweep pins them). A HiSSD-family run
# holds its data once now: on Marine-Hard expert data two side by side peaked at 9.0 and
# 9.1 GB (10.7 GB before), 27 min (no planning) to 40 min per run
lane_options "$core"
# one sweep of the 3 seeds: it runs seed by seed (every variant's seed 0 first), and
# without a pause at each seed's end for the last run of the seed to finish on one lane
# (~20 min of an idle core per seed when the script ran one sweep per seed)
# --allow-other-data: SMAX collection is deterministic on one machine, not across CPUs
# (2026-12-22: this script's Stalker-Zealot expert data, recollected on a fresh machine by
# the same code, versions, seed and chunking, hashed otherwise than the data the first 9
# runs trained on, which no longer exist); runs committed from another machine are kept,
# and the report says which run trained on which episodes
"${pin[@]}" hissd sweep --methods "$methods" --task-sets "$task_set" \
  --qualities expert --seeds 3 --config small --results "$sweep" --no-report \
  --allow-other-data "${lanes[@]}"
# finished runs' records into $kept (and their in-progress copies dropped)
scripts/save_in_progress.sh --ablations "$task_set"
"${pin[@]}" hissd report "$kept"
