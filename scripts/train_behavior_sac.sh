#!/usr/bin/env bash
# SAC behaviour policies for the HalfCheetah source tasks (hissd.behavior.sac), one after
# another, pinned to one core, in the background. Each run stops at the target return (the
# paper's expert data average 2,000-3,050) or after STEPS; a run killed at any point
# continues from its last evaluation when the same command is started again.
#   scripts/train_behavior_sac.sh CORE [STEPS] [TARGET] [TASK ...]
# Medium runs (KIND=medium: seed 1, one environment, evaluated every 1000 steps, so that a
# checkpoint lands near half the expert's return while the return climbs fast):
#   KIND=medium scripts/train_behavior_sac.sh CORE 60000 1500
# Logs: runs/behavior/sac[_medium]_TASK.log; run directories: runs/behavior/sac[_medium]_TASK/
set -euo pipefail
cd "$(dirname "$0")/.."
core=$1 steps=${2:-150000} target=${3:-3000}
shift $(( $# < 3 ? $# : 3 ))
tasks=("$@")
[ ${#tasks[@]} -gt 0 ] || tasks=(halfcheetah-complete halfcheetah-back-thigh
  halfcheetah-back-foot halfcheetah-front-thigh halfcheetah-front-shin)
if [ "${KIND:-expert}" = medium ]; then
  prefix=sac_medium extra=(--seed 1 num_envs=1 eval_every_steps=1000)
else
  prefix=sac extra=(eval_every_steps=4000)
fi
mkdir -p runs/behavior
(
  for task in "${tasks[@]}"; do
    taskset -c "$core" hissd behavior train --map "$task" --steps "$steps" --target "$target" \
      --out "runs/behavior/${prefix}_$task" "${extra[@]}" >> "runs/behavior/${prefix}_$task.log" 2>&1
  done
) > /dev/null 2>&1 &
echo "started ${tasks[*]} ($prefix) on core $core (pid $!), logs runs/behavior/${prefix}_TASK.log"
