#!/usr/bin/env bash
# Copy the finished small Marine-Hard runs' records (config, metrics, evaluations, summary;
# no checkpoints) into results/small-marine-hard-expert/ and write the report there.
set -euo pipefail
cd "$(dirname "$0")/.."
dest=results/small-marine-hard-expert
mkdir -p "$dest"
for summary in runs/*/marine-hard/expert/seed*/summary.json; do
  run=$(dirname "$summary"); rel=${run#runs/}; rel=${rel%%/marine-hard/expert/*}/$(basename "$run")
  mkdir -p "$dest/$rel"
  cp "$run"/{config.json,metrics.jsonl,evaluations.jsonl,summary.json} "$dest/$rel/"
done
hissd report "$dest"
