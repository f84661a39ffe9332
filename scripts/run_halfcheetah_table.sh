#!/usr/bin/env bash
# The five MaMuJoCo methods (HiSSD, BC, TD3-BC, IQL, ODIS) at the `small` preset on the
# HalfCheetah data of one quality, 4 seeds (the paper's count on MaMuJoCo), through
# `hissd sweep`, one run per core.
#   [METHODS=a,b] [SEEDS=4] scripts/run_halfcheetah_table.sh [QUALITY] [CORE|both] [--save]
# e.g. nohup scripts/run_halfcheetah_table.sh expert 1 >> runs/halfcheetah_table.log 2>&1 &
# Runs: runs/halfcheetah-small/ (the sweep's results directory). Finished runs' records are
# copied to the committed results/halfcheetah-small/, unfinished runs' last checkpoints
# to results/in-progress/halfcheetah-small/; both are restored at the start, so the table
# goes on across sessions. The expert data's seeds 0-2 of BC, TD3-BC, IQL and HiSSD are
# results/halfcheetah-pipeline/normalised/ (the same preset, data, seeds and settings):
# restored as finished, never trained again. --save: only the copy, while the sweep runs
# in another process. Cost on this CPU, one run per core: BC ~3 min, TD3-BC ~6, IQL ~8,
# ODIS ~10, HiSSD 35-80 (before its update was made cheaper).
set -euo pipefail
. "$(dirname "$0")/common.sh"
quality=${1:-expert}
core=${2:-both}
sweep=runs/halfcheetah-small
kept=results/halfcheetah-small
saved=results/in-progress/halfcheetah-small
save() { save_sweep "$sweep" "$kept" "$saved"; }
if [[ ${3:-} == --save ]]; then save; exit 0; fi
[ -f "data/halfcheetah-complete/$quality.h5" ] \
  || hissd data collect --task-set halfcheetah --quality "$quality" --out data
mkdir -p "$kept"
restore_sweep "$sweep" "$kept" "$saved"
[[ $quality == expert ]] && restore_runs results/halfcheetah-pipeline/normalised "$sweep"
lane_options "$core"
"${pin[@]}" hissd sweep --methods "${METHODS:-hissd-mujoco,bc,td3-bc,iql,odis-mujoco}" \
  --task-sets halfcheetah --qualities "$quality" --seeds "${SEEDS:-4}" --config small \
  --results "$sweep" --data data --no-collect --no-report "${lanes[@]}" || true
save
hissd report "$kept"
