#!/usr/bin/env bash
# HiSSD, BC-t and ODIS at the `small` preset on Marine-Hard expert data, 3 seeds, two runs
# at a time (one per core). Finished runs (summary.json present) are skipped; killed ones
# resume from their checkpoint. Runs: runs/METHOD/marine-hard/expert/seedN; logs beside.
set -euo pipefail
cd "$(dirname "$0")/.."
SEEDS=${SEEDS:-"0 1 2"}
METHODS=${METHODS:-"hissd bc-t odis"}
jobs=()
for seed in $SEEDS; do for method in $METHODS; do jobs+=("$method $seed"); done; done
run() {
  local method=$1 seed=$2 out="runs/$1/marine-hard/expert/seed$2"
  [[ -f "$out/summary.json" ]] && { echo "skip $out"; return; }
  mkdir -p "$out"
  hissd train --method "$method" --task-set marine-hard --quality expert --seed "$seed" \
    --config small --resume > "$out.log" 2>&1 && echo "done $out"
}
export -f run
printf '%s\n' "${jobs[@]}" | xargs -P 2 -I{} bash -c 'run {}'
