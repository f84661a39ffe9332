#!/usr/bin/env bash
# The small-preset Marine-Hard comparison on the independent family's data: HiSSD, BC-t and
# ODIS, seeds 0-2, expert and medium, through `hissd sweep --family independent` (missing
# datasets are collected first from behavior_policies/independent/, which needs all three
# source maps: 3m, 5m_vs_6m, 9m_vs_10m). Its counterpart on the shared family is
# results/small-marine-hard-{expert,medium}/ (scripts/run_small_marine_hard.sh).
#   scripts/run_independent_marine_hard.sh [CORE|both] [--save]
# Runs: runs/independent-marine-hard/ (the sweep's results directory: checkpoints, logs).
# Finished runs' records are copied to the committed results/small-marine-hard-independent/,
# unfinished runs' last checkpoints to results/in-progress/independent-marine-hard/ (both
# restored on a fresh clone, so the sweep goes on across sessions). --save: only that copy,
# while the sweep runs in another process. Cost (shared data, same preset, this CPU): HiSSD
# 40-44 min per expert run and 19-29 per medium run, ODIS 16-20 / 7-13, BC-t 7-9 / 2-7:
# about 5 core-hours for the 18 runs.
set -euo pipefail
. "$(dirname "$0")/common.sh"
core=${1:-both}
sweep=runs/independent-marine-hard
kept=results/small-marine-hard-independent
saved=results/in-progress/independent-marine-hard
save() { save_sweep "$sweep" "$kept" "$saved"; }
if [[ ${2:-} == --save ]]; then save; exit 0; fi
mkdir -p "$kept"
restore_sweep "$sweep" "$kept" "$saved"
lane_options "$core"
"${pin[@]}" hissd sweep --family independent --methods hissd,bc-t,odis --task-sets marine-hard \
  --qualities expert,medium --seeds 3 --config small --results "$sweep" --no-report \
  "${lanes[@]}"
save
"${pin[@]}" hissd report "$kept"
