#!/usr/bin/env bash
# Copy the finished runs' records (config, metrics, evaluations, summary; no checkpoints)
# of one task set and quality into a committed results directory and write its report.
#   scripts/collect_small_results.sh [RUNS TASK_SET QUALITY DEST]
# default: runs/ marine-hard expert results/small-marine-hard-expert, e.g.
#   scripts/collect_small_results.sh runs/halfcheetah-small-expert halfcheetah expert \
#     results/small-halfcheetah-expert
set -euo pipefail
. "$(dirname "$0")/common.sh"
runs=${1:-runs} task_set=${2:-marine-hard} quality=${3:-expert}
dest=${4:-results/small-$task_set-$quality}
mkdir -p "$dest"
for summary in "$runs"/*/"$task_set"/"$quality"/seed*/summary.json; do
  run=$(dirname "$summary"); rel=${run#"$runs"/}; rel=${rel%%/"$task_set"/"$quality"/*}/$(basename "$run")
  copy_run_records "$run" "$dest/$rel"
done
hissd report "$dest"
