#!/usr/bin/env bash
# The independent family's datasets of some maps at all four qualities (2000 episodes
# each, seed 0) into data/independent/MAP/, pinned to one core, and their cards copied to
# the committed results/datasets-independent/MAP-QUALITY.md (the data themselves are not
# committed: `hissd data collect --family independent` remakes them, bit for bit on the
# same CPU, and each card gives the file's sha256).
#   scripts/collect_independent.sh CORE MAP [MAP ...]
set -euo pipefail
. "$(dirname "$0")/common.sh"
core=$1
shift
mkdir -p results/datasets-independent
for map in "$@"; do
  taskset -c "$core" hissd data collect --maps "$map" --quality all --family independent \
    --out data/independent
  for quality in expert medium medium-expert medium-replay; do
    cp "data/independent/$map/$quality.md" "results/datasets-independent/$map-$quality.md"
  done
done
