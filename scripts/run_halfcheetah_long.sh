#!/usr/bin/env bash
# A budget at which offline RL could pass its data (issue 38, item 5): BC, TD3-BC, IQL and
# HiSSD at the `long` preset (200,000 updates, 10x the small preset's, at its width 128)
# on the HalfCheetah expert data, 2 seeds; with `wide`, the three baselines at the
# paper's width 256 on one seed (results/halfcheetah-long-wide/).
#   [METHODS=a,b] [SEEDS=2] scripts/run_halfcheetah_long.sh [narrow|wide] [CORE|both] [--save]
# e.g. nohup scripts/run_halfcheetah_long.sh narrow 1 >> runs/halfcheetah_long.log 2>&1 &
# Runs: runs/halfcheetah-long[-wide]/; finished runs' records are copied to the committed
# results/halfcheetah-long[-wide]/, unfinished runs' last checkpoints (every 10,000
# updates) to results/in-progress/...; both are restored at the start, so a run goes on
# across sessions from its last checkpoint. --save: only the copy, while the sweep runs in
# another process. The report compares each method's runs with its runs at the smaller
# budget (narrow: results/halfcheetah-small) or width (wide: results/halfcheetah-long):
# P(longer > small), P(wide > narrow), per split. Cost on this CPU, one run per core
# (measured): BC 11 min, TD3-BC 40 min, IQL 79 min, HiSSD ~2 h; width 256 3.2x, 3.0x and
# 5.1x those (benchmarks/results/mamujoco_update_long_wide.md): ~35 min, ~2 h, ~6.7 h.
set -euo pipefail
. "$(dirname "$0")/common.sh"
width=${1:-narrow}
core=${2:-both}
case $width in
  narrow) name=halfcheetah-long methods=bc,td3-bc,iql,hissd-mujoco seeds=2 extra=()
    against=results/halfcheetah-small ;;
  wide) name=halfcheetah-long-wide methods=bc,td3-bc,iql seeds=1 extra=("hidden=[256,256]")
    against=results/halfcheetah-long ;;
  *) echo "$0: expected narrow or wide, got '$width'" >&2; exit 2 ;;
esac
sweep=runs/$name
kept=results/$name
saved=results/in-progress/$name
save() { save_sweep "$sweep" "$kept" "$saved"; }
if [[ ${3:-} == --save ]]; then save; exit 0; fi
[ -f data/halfcheetah-complete/expert.h5 ] \
  || hissd data collect --task-set halfcheetah --quality expert --out data
mkdir -p "$kept"
restore_sweep "$sweep" "$kept" "$saved"
lane_options "$core"
"${pin[@]}" hissd sweep --methods "${METHODS:-$methods}" --task-sets halfcheetah \
  --qualities expert --seeds "${SEEDS:-$seeds}" --config long --results "$sweep" --data data \
  --no-collect --no-report "${lanes[@]}" "${extra[@]}" || true
save
hissd report "$kept" --against "$against" --data-cards results/halfcheetah-datasets
