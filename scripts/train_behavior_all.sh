#!/usr/bin/env bash
# Trains the behaviour policies of the eight source maps, one after another, resuming any
# run that was interrupted. Asymmetric maps start from their symmetric neighbour's policy
# (a curriculum: the networks are population-invariant). Log: runs/behavior/train_all.log
set -euo pipefail
cd "$(dirname "$0")/.."
run() { hissd behavior train "$@"; }
run --map 3m --steps 400000 --target 0.97
run --map 5m --steps 500000 --target 0.97
run --map 5m_vs_6m --steps 1000000 --init-from runs/behavior/5m --target 0.80
run --map 10m --steps 500000 --target 0.97
run --map 9m_vs_10m --steps 800000 --init-from runs/behavior/10m --target 0.92
run --map 2s3z --steps 600000 --target 0.97
run --map 2s4z --steps 600000 --init-from runs/behavior/2s3z --target 0.97
run --map 3s5z --steps 800000 --init-from runs/behavior/2s4z --target 0.97
