#!/usr/bin/env bash
# HiSSD's sensitivity studies on the independent family's Marine-Hard expert data (the
# paper's appendix tables): epsilon (expectile) 0.1, 0.3, 0.5, 0.7; alpha 1, 5, 20; beta
# 0.001, 0.01, 0.1, 1; small preset, 3 seeds each, one sweep per setting.
#   [SETTINGS="expectile=0.1 alpha=5"] [SEEDS=3] scripts/run_smac_sensitivity.sh [CORE|both] [--save]
# Runs: runs/smac-sensitivity/FIELD-VALUE/; finished runs' records are copied to the
# committed results/smac-sensitivity/FIELD-VALUE/, unfinished runs' last checkpoints to
# results/in-progress/smac-sensitivity/; both are restored at the start. The defaults'
# column (epsilon 0.9, alpha 10, beta 0.05) is the grid's HiSSD runs on the same data and
# seeds (results/smac-grid/marine-hard/hissd/marine-hard/expert/seed0-2), copied into
# results/smac-sensitivity/default/, never trained again. `hissd report
# results/smac-sensitivity` then gives every setting its own row ("hissd (alpha=5.0)").
# Cost on this CPU: HiSSD 13-20 min a run on one core, so ~8 core-hours for the 33 runs.
set -euo pipefail
. "$(dirname "$0")/common.sh"
core=${1:-both}
settings=${SETTINGS:-expectile=0.1 expectile=0.3 expectile=0.5 expectile=0.7 alpha=1 alpha=5 alpha=20 beta=0.001 beta=0.01 beta=0.1 beta=1}
save() {
  local setting name
  for setting in $settings; do
    name=${setting/=/-}
    save_sweep "runs/smac-sensitivity/$name" "results/smac-sensitivity/$name" \
      "results/in-progress/smac-sensitivity/$name"
  done
}
if [[ ${2:-} == --save ]]; then save; exit 0; fi
default=results/smac-grid/marine-hard/hissd/marine-hard/expert
for seed in 0 1 2; do
  [[ -f $default/seed$seed/summary.json ]] && \
    copy_run_records "$default/seed$seed" "results/smac-sensitivity/default/hissd/marine-hard/expert/seed$seed"
done
lane_options "$core"
for setting in $settings; do
  name=${setting/=/-}
  sweep=runs/smac-sensitivity/$name
  restore_sweep "$sweep" "results/smac-sensitivity/$name" "results/in-progress/smac-sensitivity/$name"
  "${pin[@]}" hissd sweep --family independent --methods hissd --task-sets marine-hard \
    --qualities expert --seeds "${SEEDS:-3}" --config small --results "$sweep" --no-report \
    "${lanes[@]}" "$setting" || true
  save
done
hissd report results/smac-sensitivity
