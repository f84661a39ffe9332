#!/usr/bin/env bash
# HiSSD's five ablations at every Marine-Hard quality on the independent family's data
# (issue 37): w/o planning, w/o prediction, half-negative, L2-loss, w/o specific at the
# small preset, 3 seeds, one sweep per quality, so that two lanes share the 60 runs:
#   [QUALITIES="medium-replay medium-expert"] [SEEDS=3] scripts/run_smac_ablations.sh CORE [--save]
# Each quality's sweep directory runs/smac-ablations/marine-hard-QUALITY/ is locked by the
# lane training it; a second lane that reaches it goes on to the next quality (and one
# that reaches a finished quality finds nothing to train), so every run is trained once.
# Finished runs' records go to results/smac-grid/marine-hard/ beside the grid's HiSSD runs
# of the same data and seeds (the report's ablation table of each cell), unfinished runs'
# last checkpoints to results/in-progress/smac-ablations/; both are restored at the start.
# Cost on this CPU: a variant 15-36 min a run on one core (HiSSD's own grid runs), so about
# 20 core-hours for the 60.
set -euo pipefail
. "$(dirname "$0")/common.sh"
core=${1:?usage: $0 CORE [--save]}
qualities=${QUALITIES:-expert medium medium-expert medium-replay}
variants=(hissd-no-planning hissd-no-prediction hissd-half-negative hissd-l2-loss hissd-no-specific)
kept=results/smac-grid/marine-hard
save() {
  local quality
  for quality in $qualities; do
    save_sweep "runs/smac-ablations/marine-hard-$quality" "$kept" \
      "results/in-progress/smac-ablations/marine-hard-$quality"
  done
}
if [[ ${2:-} == --save ]]; then save; exit 0; fi
lane_options "$core"
for quality in $qualities; do
  sweep=runs/smac-ablations/marine-hard-$quality
  mkdir -p "$sweep"
  restore_runs "results/in-progress/smac-ablations/marine-hard-$quality" "$sweep"
  for variant in "${variants[@]}"; do  # only this quality's variant runs, not the whole grid
    restore_runs "$kept/$variant/marine-hard/$quality" "$sweep/$variant/marine-hard/$quality"
  done
  "${pin[@]}" hissd sweep --family independent --methods "$(IFS=,; echo "${variants[*]}")" \
    --task-sets marine-hard --qualities "$quality" --seeds "${SEEDS:-3}" --config small \
    --results "$sweep" --no-report "${lanes[@]}" || true
  save
done
"${pin[@]}" hissd report "$kept" --data-cards results/datasets-independent
