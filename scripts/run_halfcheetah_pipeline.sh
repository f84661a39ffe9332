#!/usr/bin/env bash
# One input pipeline for every MaMuJoCo method, measured both ways (issue 38, item 1): BC,
# TD3-BC, IQL and HiSSD at the small preset on the HalfCheetah expert data, 3 seeds, with
# the shared normalisation on (`normalise=true`, the default: observations and states
# standardised, rewards scaled to a return range of 1000) and off (`normalise=false`: raw).
#   [METHODS=a,b] [SEEDS=3] scripts/run_halfcheetah_pipeline.sh [CORE|both] [--save]
# Runs: runs/halfcheetah-pipeline/{normalised,raw}/ (one sweep each, the normalised first).
# Finished runs' records are copied to the committed results/halfcheetah-pipeline/MODE/,
# unfinished runs' last checkpoints to results/in-progress/halfcheetah-pipeline/MODE/; both
# are restored at the start, so the measurement goes on across sessions. --save: only the
# copy, while the sweeps run in another process. `hissd report results/halfcheetah-pipeline`
# gives the two modes side by side (each method's runs at the two settings are rows of
# their own, "bc (normalise=False)"). Cost on this CPU, one run per core: BC ~3 min,
# TD3-BC ~6, IQL ~8, HiSSD ~20-30.
set -euo pipefail
. "$(dirname "$0")/common.sh"
core=${1:-both}
modes=(normalised raw)
save() {
  local mode
  for mode in "${modes[@]}"; do
    save_sweep "runs/halfcheetah-pipeline/$mode" "results/halfcheetah-pipeline/$mode" \
      "results/in-progress/halfcheetah-pipeline/$mode"
  done
}
if [[ ${2:-} == --save ]]; then save; exit 0; fi
[ -f data/halfcheetah-complete/expert.h5 ] \
  || hissd data collect --task-set halfcheetah --quality expert --out data
lane_options "$core"
for mode in "${modes[@]}"; do
  sweep=runs/halfcheetah-pipeline/$mode
  restore_sweep "$sweep" "results/halfcheetah-pipeline/$mode" \
    "results/in-progress/halfcheetah-pipeline/$mode"
  normalise=true
  [[ $mode == raw ]] && normalise=false
  "${pin[@]}" hissd sweep --methods "${METHODS:-bc,td3-bc,iql,hissd-mujoco}" \
    --task-sets halfcheetah --qualities expert --seeds "${SEEDS:-3}" --config small \
    --results "$sweep" --data data --no-collect --no-report "${lanes[@]}" \
    "normalise=$normalise" || true
  save
  hissd report "results/halfcheetah-pipeline/$mode"
done
