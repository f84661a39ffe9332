#!/usr/bin/env bash
# Trains the behaviour policies of the eight source maps in two parallel chains (one per
# core: marines, stalkers and zealots), resuming any run that was interrupted. Asymmetric
# or larger maps start from a neighbour's policy (a curriculum: the networks are
# population-invariant). Logs: runs/behavior/chain_{marine,sz}.log
set -euo pipefail
. "$(dirname "$0")/common.sh"
mkdir -p runs/behavior
run() { hissd behavior train "$@"; }
marine() {
  run --map 3m --steps 400000 --target 0.97
  run --map 5m --steps 500000 --init-from runs/behavior/3m --target 0.97
  run --map 5m_vs_6m --steps 1000000 --init-from runs/behavior/5m --target 0.80
  run --map 10m --steps 500000 --init-from runs/behavior/5m --target 0.97
  run --map 9m_vs_10m --steps 800000 --init-from runs/behavior/10m --target 0.92
}
stalker_zealot() {
  run --map 2s3z --steps 600000 --target 0.97
  run --map 2s4z --steps 600000 --init-from runs/behavior/2s3z --target 0.97
  run --map 3s5z --steps 800000 --init-from runs/behavior/2s4z --target 0.97
}
case "${1:-both}" in
  marine) marine ;;
  sz) stalker_zealot ;;
  both) marine > runs/behavior/chain_marine.log 2>&1 &
        stalker_zealot > runs/behavior/chain_sz.log 2>&1 &
        wait ;;
esac
