#!/usr/bin/env bash
# SAC behaviour policies for the HalfCheetah source tasks (hissd.mamujoco.sac), one after
# another, pinned to one core, in the background: the runs the committed
# behavior_policies/halfcheetah-*/ come from (expert and medium checkpoints both). One
# environment, evaluated every 1000 steps: HalfCheetah's return climbs by up to 1,000
# between two evaluations 4000 steps apart, past both the medium band and the paper's
# expert range (its data average 2,000-3,050). Each run stops at the target return or
# after STEPS; a run killed at any point continues from its last evaluation when the same
# command is started again. The actor is the learner's default, the decentralised one (a
# shared per-agent MLP, as the offline methods act); 128-unit networks (actor and
# critics): a third of the 256-unit decentralised update's time on this CPU.
#   scripts/train_behavior_sac.sh CORE [STEPS] [TARGET] [TASK ...]
# then, per task: hissd behavior export --run runs/behavior/sac_TASK
# Logs: runs/behavior/sac_TASK.log; run directories: runs/behavior/sac_TASK/
set -euo pipefail
. "$(dirname "$0")/common.sh"
core=$1 steps=${2:-150000} target=${3:-2900}
shift $(( $# < 3 ? $# : 3 ))
tasks=("$@")
[ ${#tasks[@]} -gt 0 ] || tasks=(halfcheetah-complete halfcheetah-back-thigh
  halfcheetah-back-foot halfcheetah-front-thigh halfcheetah-front-shin)
mkdir -p runs/behavior
(
  for task in "${tasks[@]}"; do
    nice -n 5 taskset -c "$core" hissd behavior train --map "$task" --steps "$steps" --target "$target" \
      --out "runs/behavior/sac_$task" --seed 1 num_envs=1 eval_every_steps=1000 hidden=128 actor=decentralised \
      >> "runs/behavior/sac_$task.log" 2>&1
  done
) > /dev/null 2>&1 &
echo "started ${tasks[*]} on core $core (pid $!), logs runs/behavior/sac_TASK.log"
