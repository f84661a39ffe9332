#!/usr/bin/env bash
# The five MaMuJoCo methods at the `small` preset on HalfCheetah data of one quality,
# 3 seeds, through `hissd sweep` (two lanes, one core each; finished runs are skipped,
# killed ones resume from their last checkpoint, every 5000 updates), then the records
# into results/small-halfcheetah-QUALITY/ with their report. In the background:
#   nohup scripts/run_small_halfcheetah.sh expert >> runs/halfcheetah-small-expert.log 2>&1 &
# Cost on this 2-core CPU, one core per run: BC ~5 min, TD3-BC ~10, IQL ~13, ODIS ~12,
# HiSSD 45-60 min (the sweep starts each seed's costliest run first).
set -euo pipefail
. "$(dirname "$0")/common.sh"
quality=${1:-expert}
[ -f "data/halfcheetah-complete/$quality.h5" ] \
  || hissd data collect --task-set halfcheetah --quality "$quality" --out data
nice -n 5 hissd sweep --methods hissd-mujoco,bc,td3-bc,iql,odis-mujoco --task-sets halfcheetah \
  --qualities "$quality" --seeds 3 --config small --results "runs/halfcheetah-small-$quality" \
  --data data --lanes 2 --no-collect
scripts/collect_small_results.sh "runs/halfcheetah-small-$quality" halfcheetah "$quality" \
  "results/small-halfcheetah-$quality"
