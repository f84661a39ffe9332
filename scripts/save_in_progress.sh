#!/usr/bin/env bash
# Keep the small comparison's runs of one task set and quality in the repository while it
# is under way, so that a fresh clone resumes it instead of starting over: finished runs'
# records (config, metrics, evaluations, summary) and, for unfinished ones, their last
# checkpoint (about 1 MB each). `run_small_marine_hard.sh` restores a run from here when
# runs/ lacks it.
#   scripts/save_in_progress.sh [TASK_SET QUALITY]        (default: marine-hard expert)
# Saved to results/in-progress/small-TASK_SET-QUALITY/METHOD/seedN; commit that directory.
set -euo pipefail
. "$(dirname "$0")/common.sh"
task_set=${1:-marine-hard} quality=${2:-expert}
dest=results/in-progress/small-$task_set-$quality
for config in runs/*/"$task_set"/"$quality"/seed*/config.json; do
  [[ -f "$config" ]] || continue
  run=$(dirname "$config") method=${config#runs/}; method=${method%%/*}
  saved="$dest/$method/$(basename "$run")"
  mkdir -p "$saved"
  if [[ -f "$run/summary.json" ]]; then
    rm -f "$saved"/checkpoint.*
    copy_run_records "$run" "$saved"
    echo "finished $saved"
  elif [[ -f "$run/checkpoint.json" ]]; then
    # the trainer renames each file into place; the tree first, its description second
    cp "$run/checkpoint.msgpack" "$saved/" && cp "$run/checkpoint.json" "$saved/"
    for f in config.json metrics.jsonl evaluations.jsonl; do
      [[ -f "$run/$f" ]] && cp "$run/$f" "$saved/"
    done
    echo "checkpoint at update $(python -c 'import json,sys; print(json.load(open(sys.argv[1]))["step"])' "$saved/checkpoint.json") $saved"
  else
    rmdir "$saved" 2>/dev/null || true
  fi
done
