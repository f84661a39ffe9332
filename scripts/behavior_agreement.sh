#!/usr/bin/env bash
# How alike each task set's source experts play, for one behaviour family: the expert
# datasets (EPISODES per map, the prefix of the 2000-episode collection with the same seed;
# collected into runs/agreement/FAMILY/data when missing, reused from data/FAMILY when
# there), then `hissd behavior agreement` for Marine-Easy, Marine-Hard and Stalker-Zealot
# into results/behavior-agreement/FAMILY/TASK_SET/. Pinned to one core.
#   scripts/behavior_agreement.sh FAMILY CORE [EPISODES] [TASK_SET ...]
# (default: all three task sets; one whose family lacks a source map's policy is skipped)
set -euo pipefail
. "$(dirname "$0")/common.sh"
family=$1 core=$2 episodes=${3:-500}
shift $(( $# < 3 ? $# : 3 ))
sets=("$@")
[ ${#sets[@]} -gt 0 ] || sets=(marine-easy marine-hard stalker-zealot)
data=runs/agreement/$family/data
mkdir -p "$data"
for set in "${sets[@]}"; do
  maps=$(python -c 'import sys; from hissd.envs import get_task_set
print(" ".join(get_task_set(sys.argv[1]).source))' "$set")
  missing=""
  for map in $maps; do
    [ -f "src/hissd/behavior_policies/$family/$map/expert.msgpack" ] || missing="$missing $map"
  done
  if [ -n "$missing" ]; then
    echo "$set: skipped, the $family family has no policy yet for$missing"; continue
  fi
  for map in $maps; do
    [ -f "$data/$map/expert.h5" ] && continue
    if [ -f "data/$family/$map/expert.h5" ]; then
      mkdir -p "$data/$map" && ln -sf "$PWD/data/$family/$map/expert.h5" "$data/$map/expert.h5"
    else
      taskset -c "$core" hissd data collect --maps "$map" --quality expert --family "$family" \
        --episodes "$episodes" --out "$data"
    fi
  done
  taskset -c "$core" hissd behavior agreement --task-set "$set" --family "$family" \
    --data "$data" --episodes "$episodes" --out "results/behavior-agreement/$family/$set" \
    --title "Greedy-action agreement, $set source experts ($family family)"
done
