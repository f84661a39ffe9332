#!/usr/bin/env bash
# Behaviour policies with the PPO learner (hissd.behavior.ppo), one map per call, pinned
# to one core, in the background; a run killed at any point continues from its last
# evaluation when the same command is started again (resume.msgpack in its directory).
#   scripts/train_behavior_ppo.sh MAP CORE [STEPS] [key=value ...]
# e.g. scripts/train_behavior_ppo.sh 5m_vs_6m 1 30000000 agent=mat
# Log: runs/behavior/ppo_MAP.log; run directory: runs/behavior/ppo_MAP/
set -euo pipefail
. "$(dirname "$0")/common.sh"
map=$1 core=$2 steps=${3:-20000000}
shift $(( $# < 3 ? $# : 3 ))
mkdir -p runs/behavior
if [ ! -d "runs/behavior/ppo_$map" ] && [ -d "behavior_runs/ppo_$map" ]; then
  cp -r "behavior_runs/ppo_$map" "runs/behavior/ppo_$map"  # saved by save_behavior_run.sh
  echo "resuming from the committed behavior_runs/ppo_$map"
fi
nohup taskset -c "$core" hissd behavior train --map "$map" --steps "$steps" \
  --out "runs/behavior/ppo_$map" eval_every_steps=262144 "$@" \
  >> "runs/behavior/ppo_$map.log" 2>&1 &
echo "started $map on core $core (pid $!), log runs/behavior/ppo_$map.log"
