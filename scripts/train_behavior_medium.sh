#!/usr/bin/env bash
# Maps whose expert was trained from a neighbour's policy (curriculum) start near expert
# level, so their learning curve has no medium checkpoint and their training episodes are
# no medium-replay data. This trains each from scratch until its sampled win rate passes
# about 0.6 of the expert's: the medium checkpoint and the replay episodes come from here
# (`hissd behavior export --run runs/behavior/MAP --medium-run runs/behavior/MAP_scratch`).
set -euo pipefail
. "$(dirname "$0")/common.sh"
for map in "$@"; do
  hissd behavior train --map "$map" --steps 800000 --target 0.62 --out "runs/behavior/${map}_scratch"
done
