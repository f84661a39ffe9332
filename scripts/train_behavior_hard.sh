#!/usr/bin/env bash
# The two asymmetric marine maps, each on its own core, started from the symmetric
# neighbour's expert (curriculum) with an entropy bonus: without one the fine-tuned
# 5m policy collapsed to a deterministic losing strategy on 5m_vs_6m (entropy 0.19 -> 0.04,
# win rate ~0.01 after 155k steps). Logs: runs/behavior/chain_hard_*.log
set -euo pipefail
. "$(dirname "$0")/common.sh"
mkdir -p runs/behavior
STEPS=${STEPS:-300000}
hissd behavior train --map 5m_vs_6m --out runs/behavior/5m_vs_6m_ent --steps "$STEPS" \
  --init-from src/hissd/behavior_policies/shared/5m/expert.msgpack --target 0.75 entropy_coef=0.01 lr=0.001 \
  > runs/behavior/chain_hard_5m_vs_6m.log 2>&1 &
hissd behavior train --map 9m_vs_10m --steps "$STEPS" \
  --init-from src/hissd/behavior_policies/shared/10m/expert.msgpack --target 0.92 entropy_coef=0.01 lr=0.001 \
  > runs/behavior/chain_hard_9m_vs_10m.log 2>&1 &
wait
