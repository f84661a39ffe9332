#!/usr/bin/env bash
# Behaviour policies with the PPO learner (hissd.behavior.ppo), one map per call, pinned
# to one core, in the background; a run killed at any point continues from its last
# evaluation when the same command is started again (resume.msgpack in its directory).
#   [RUN=NAME] scripts/train_behavior_ppo.sh MAP CORE [STEPS] [key=value ...]
# e.g. scripts/train_behavior_ppo.sh 5m_vs_6m 1 30000000 agent=mat
#      RUN=9m_vs_10m_scratch scripts/train_behavior_ppo.sh 9m_vs_10m 0 10000000 agent=mappo ...
# NAME (default MAP) names the run: log runs/behavior/ppo_NAME.log, run directory
# runs/behavior/ppo_NAME/, restored from the committed behavior_runs/ppo_NAME/ on a fresh
# clone (scripts/save_behavior_run.sh NAME keeps it there).

set -euo pipefail
. "$(dirname "$0")/common.sh"
map=$1 core=$2 steps=${3:-20000000}
name=${RUN:-$map}
shift $(( $# < 3 ? $# : 3 ))
mkdir -p runs/behavior
if [ ! -d "runs/behavior/ppo_$name" ] && [ -d "behavior_runs/ppo_$name" ]; then
  cp -r "behavior_runs/ppo_$name" "runs/behavior/ppo_$name"  # saved by save_behavior_run.sh
  echo "resuming from the committed behavior_runs/ppo_$name"
fi
nohup taskset -c "$core" hissd behavior train --map "$map" --steps "$steps" \
  --out "runs/behavior/ppo_$name" eval_every_steps=262144 "$@" \
  >> "runs/behavior/ppo_$name.log" 2>&1 &
echo "started $map ($name) on core $core (pid $!), log runs/behavior/ppo_$name.log"
