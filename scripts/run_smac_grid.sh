#!/usr/bin/env bash
# The paper's SMAC grid on the independent family's data (issue 37): HiSSD, BC-t, BC-r,
# ODIS and UPDeT-m at the small preset, at all four qualities of one task set, through
# `hissd sweep --family independent` (missing datasets are collected first).
#   [METHODS=a,b] scripts/run_smac_grid.sh TASK_SET [SEEDS] [CORE|both] [--save]
# e.g. scripts/run_smac_grid.sh marine-hard 5 both. Runs: runs/smac-grid/TASK_SET/ (the
# sweep's results directory). Finished runs' records are copied to the committed
# results/smac-grid/TASK_SET/, unfinished runs' last checkpoints to
# results/in-progress/smac-grid/TASK_SET/; both are restored on a fresh clone, so the grid
# goes on across sessions. Marine-Hard's seeds 0-2 of HiSSD, BC-t and ODIS at expert and
# medium are results/small-marine-hard-independent/ (issue 34: same preset, data and
# seeds): restored as finished, never trained again. At the end the main methods' runs
# are played sampled too (results/sampled-play/TASK_SET/). --save: only the copy and the
# sampled play of the runs finished since (pinned to CORE), while the
# sweep runs in another process. Cost on this CPU (Marine-Hard, one run per core): HiSSD
# 10-19 min, ODIS 5-8, UPDeT-m and BC-r/BC-t 3-8 per run.
set -euo pipefail
. "$(dirname "$0")/common.sh"
task_set=${1:?usage: $0 TASK_SET [SEEDS] [CORE|both] [--save]}
seeds=${2:-5}
core=${3:-both}
sweep=runs/smac-grid/$task_set
kept=results/smac-grid/$task_set
saved=results/in-progress/smac-grid/$task_set
save() { save_sweep "$sweep" "$kept" "$saved"; }
# the main methods' finished runs played again with sampled actions, beside their data
# (results/sampled-play/TASK_SET/; only runs not yet played). Checkpoints stay in runs/,
# on the machine that trained them, so a run is played in the session it finishes in:
# at the end of the task set, and by every --save.
play() {
  [[ -n ${METHODS:-} ]] && return 0
  "${pin[@]}" python -m hissd.experiments.sampled "$sweep" \
    --out "results/sampled-play/$task_set" --data-cards results/datasets-independent || true
}
lane_options "$core"
if [[ ${4:-} == --save ]]; then save; play; exit 0; fi
mkdir -p "$kept"
restore_sweep "$sweep" "$kept" "$saved"
[[ $task_set == marine-hard ]] && restore_runs results/small-marine-hard-independent "$sweep"
"${pin[@]}" hissd sweep --family independent --methods "${METHODS:-hissd,bc-t,bc-r,odis,updet-m}" \
  --task-sets "$task_set" --qualities expert,medium,medium-expert,medium-replay \
  --seeds "$seeds" --config small --results "$sweep" --no-report "${lanes[@]}" || true
save
"${pin[@]}" hissd report "$kept" --data-cards results/datasets-independent
play
