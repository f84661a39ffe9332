#!/usr/bin/env bash
# The `independent` behaviour family: each source map's policy learnt on that map alone,
# from random weights (no --init-from, no curriculum), with the PPO learner. One chain per
# call, pinned to one core, in the background; started again it resumes the unfinished run
# from its last evaluation and skips finished ones (summary.json), so it survives restarts.
#   scripts/train_behavior_independent.sh CHAIN CORE
# CHAIN: quick (2s4z, 3s5z, 5m, 3m, 10m: decentralised MAPPO-size actors, minutes to an
# hour each), mat9 (9m_vs_10m with a MAT, Mava's settings: the long pole, ~1,400 env
# steps/s on a core of its own) or mat9b (a second such run: seed 2, half the lr).
# Runs: runs/behavior/ppo_NAME/ (NAME: <map>_scratch, 9m_vs_10m_mat_scratch; restored from
# the committed behavior_runs/ppo_NAME/ on a fresh clone; scripts/save_behavior_run.sh
# NAME keeps them there); chain log runs/behavior/independent_CHAIN.log.
# Already from scratch and kept: 5m_vs_6m (behavior_runs/ppo_5m_vs_6m_mava, MAT) and 2s3z
# (episode-batch MAPPO); 10m's expert is too (init_from null in its record) but its medium
# came from another run, so 10m runs again here for a medium from the same run.
set -euo pipefail
. "$(dirname "$0")/common.sh"
chain=$1 core=$2
mkdir -p runs/behavior

# The recipe that took 10m from scratch to 0.976: MAPPO-size, lr 2e-3 annealed over the
# budget, 4 epochs x 4 minibatches, no entropy bonus. Evaluations every 65k steps so the
# medium (0.4-0.6 of the expert) can come from the same run: at 131k, 2s4z's sampled win
# rate went from 0.28 to 0.78 between two evaluations.
MAPPO=(agent=mappo hidden=128 lr=0.002 anneal_lr=true epochs=4 minibatches=4 clip=0.2
       entropy_coef=0.0 max_grad_norm=0.25 eval_every_steps=65536)
# Mava's MAT settings (5m_vs_6m from scratch: 0.90 sampled at 9.96 M steps).
MAT=(agent=mat hidden=64 lr=0.001 epochs=2 minibatches=2 clip=0.1 entropy_coef=0.01
     max_grad_norm=10.0 eval_every_steps=524288)

one() {  # one NAME MAP STEPS TARGET key=value ...
  local name=ppo_$1 map=$2 steps=$3 target=$4
  shift 4
  # finished here, or finished and its records committed (behavior_runs/: no resume state)
  if [ -f "runs/behavior/$name/summary.json" ] || [ -f "behavior_runs/$name/summary.json" ]; then
    echo "$name: finished, skipped"; return 0
  fi
  if [ ! -d "runs/behavior/$name" ] && [ -d "behavior_runs/$name" ]; then
    cp -r "behavior_runs/$name" "runs/behavior/$name" && echo "$name: restored from behavior_runs/"
  fi
  echo "$name: $(date -u +%FT%TZ) start (steps $steps, target $target)"
  taskset -c "$core" hissd behavior train --map "$map" --steps "$steps" --target "$target" \
    --out "runs/behavior/$name" "$@"
}

case "$chain" in
  quick)
    run_chain() {
      one 2s4z_scratch 2s4z 3000000 0.98 "${MAPPO[@]}"
      one 3s5z_scratch 3s5z 4000000 0.98 "${MAPPO[@]}"
      one 5m_scratch 5m 4000000 0.98 "${MAPPO[@]}"
      one 3m_scratch 3m 4000000 0.98 "${MAPPO[@]}"
      one 10m_scratch 10m 4000000 0.98 "${MAPPO[@]}"
    } ;;
  mat9)
    run_chain() { one 9m_vs_10m_mat_scratch 9m_vs_10m 30000000 0.95 "${MAT[@]}" seed=1; } ;;
  # a second 9m_vs_10m run from random weights, at half the learning rate: seed 1's sampled
  # win rate swung between 0.48 and 0.78 from 7 to 11 M steps instead of climbing
  mat9b)
    run_chain() { one 9m_vs_10m_mat_scratch_s2 9m_vs_10m 30000000 0.95 "${MAT[@]}" lr=0.0005 \
                    seed=2; } ;;
  *) echo "$0: unknown chain '$chain': expected quick, mat9 or mat9b" >&2; exit 2 ;;
esac
run_chain >> "runs/behavior/independent_$chain.log" 2>&1 &
echo "started chain $chain on core $core (pid $!), log runs/behavior/independent_$chain.log"
