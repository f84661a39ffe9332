#!/usr/bin/env bash
# Every report the results pages quote, written again from the committed run records with
# the options the pages name, then the pages' summary tables filled from them: run it
# after a lane's `--save` (scripts/run_plan.sh LANE CORE --save), before committing.
#   scripts/write_reports.sh
# The SMAC grid: one report per task set and one of the whole grid; the sensitivity
# studies; HalfCheetah at the small preset, with and without the input pipeline, the
# longer budget against the small preset and the width-256 runs against the longer
# budget; the grid's runs played greedy and sampled (results/sampled-play/). Every one
# sets each source task beside its data's own score (the cards in
# results/datasets-independent and results/halfcheetah-datasets).
# Directories not started yet are skipped. The earlier small-* directories are records
# of their time and stay as they were written.
set -euo pipefail
. "$(dirname "$0")/common.sh"
smac=(--data-cards results/datasets-independent)
cheetah=(--data-cards results/halfcheetah-datasets)
has_runs() { [[ -d $1 && -n $(find "$1" -name summary.json -print -quit) ]]; }
report() { has_runs "$1" && hissd report "$@" | tail -n 1; return 0; }
for dir in results/smac-grid/*/; do report "${dir%/}" "${smac[@]}"; done
report results/smac-grid "${smac[@]}"
report results/smac-sensitivity "${smac[@]}"
report results/halfcheetah-small "${cheetah[@]}"
report results/halfcheetah-pipeline "${cheetah[@]}"
report results/halfcheetah-long --against results/halfcheetah-small "${cheetah[@]}"
report results/halfcheetah-long-wide --against results/halfcheetah-long "${cheetah[@]}"
# greedy against sampled play of the grid's runs, from its committed records
for dir in results/sampled-play/*/; do
  [[ -d ${dir}runs ]] && python -m hissd.experiments.sampled --out "${dir%/}" --report-only \
    "${smac[@]}" | tail -n 1
done
python scripts/fill_summaries.py
