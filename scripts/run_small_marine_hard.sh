#!/usr/bin/env bash
# HiSSD, BC-t and ODIS at the `small` preset on Marine-Hard expert data, 3 seeds, in two
# lanes pinned to one core each (two unpinned XLA processes on 2 cores ran HiSSD 3x
# slower than alone). Finished runs (summary.json) are skipped; killed ones resume from
# their checkpoint. Runs: runs/METHOD/marine-hard/expert/seedN, logs beside them.
set -euo pipefail
. "$(dirname "$0")/common.sh"
run() {
  local core=$1 method=$2 seed=$3 out="runs/$2/marine-hard/expert/seed$3"
  [[ -f "$out/summary.json" ]] && { echo "skip $out"; return; }
  mkdir -p "$out"
  taskset -c "$core" hissd train --method "$method" --task-set marine-hard --quality expert \
    --seed "$seed" --config small --resume > "$out.log" 2>&1 && echo "done $out"
}
# lanes balanced by measured cost (HiSSD ~2x ODIS ~3x BC-t)
lane0() { run 0 hissd 0; run 0 hissd 1; run 0 odis 2; }
lane1() { run 1 bc-t 0; run 1 odis 0; run 1 bc-t 1; run 1 odis 1; run 1 hissd 2; run 1 bc-t 2; }
lane0 & lane1 & wait
