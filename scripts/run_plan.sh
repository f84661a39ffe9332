#!/usr/bin/env bash
# The long runs still planned for the paper's grid (issue 37) and the MaMuJoCo budget and
# width (issue 38), in their planned order, as two lanes of one core each. Every step is
# one of the resumable scripts here, so a lane started again skips what is finished,
# resumes what was checkpointed and goes on to the next step by itself:
#   nohup scripts/run_plan.sh smac 0 >> runs/plan_smac.log 2>&1 &
#   nohup scripts/run_plan.sh halfcheetah 1 >> runs/plan_halfcheetah.log 2>&1 &
# smac: Marine-Easy (3 seeds), Stalker-Zealot (3 seeds), HiSSD's five ablations at every
# Marine-Hard quality (3 seeds, expert first), the sensitivity studies. halfcheetah: the
# 200,000-update runs (2 seeds), then the width-256 baselines (1 seed), then the
# sensitivity studies, then the ablations from the other end (medium-replay first). Both
# lanes may reach the sensitivity studies and the ablations: each setting and each
# ablation quality is one sweep, whose directory lock refuses the second lane, which goes
# on to the next (and restores no checkpoint older than a running one's), so every
# setting and quality is trained once, by whichever lane reaches it first. Two HiSSD runs fit
# side by side in 24 GB: the grid's recorded peaks are 4.5-11.4 GB a run (Marine-Hard
# medium-expert the largest; its expert data, the sensitivity studies', 5.8-8.5).
#   scripts/run_plan.sh LANE CORE --save
# copies every step's finished records into results/ and its unfinished runs' last
# checkpoints into results/in-progress/ while the lane runs (then commit them).
# A lane runs the hissd package it imports: set PYTHONPATH to a worktree's src/ to keep
# a lane's code fixed while this checkout changes.
set -euo pipefail
. "$(dirname "$0")/common.sh"
lane=${1:?usage: $0 smac|halfcheetah CORE [--save]}
core=${2:?usage: $0 smac|halfcheetah CORE [--save]}
save=("${@:3:1}")
[[ ${#save[@]} == 0 || ${save[0]} == --save ]] || { echo "$0: expected --save, got '${save[0]}'" >&2; exit 2; }
# every script takes its own arguments, then the core, then an optional --save
step() { "$@" "$core" "${save[@]}"; }
case $lane in
  smac)
    step scripts/run_smac_grid.sh marine-easy 3
    step scripts/run_smac_grid.sh stalker-zealot 3
    step scripts/run_smac_ablations.sh
    step scripts/run_smac_sensitivity.sh ;;
  halfcheetah)
    step scripts/run_halfcheetah_long.sh narrow
    step scripts/run_halfcheetah_long.sh wide
    step scripts/run_smac_sensitivity.sh
    QUALITIES="medium-replay medium-expert medium expert" step scripts/run_smac_ablations.sh ;;
  *) echo "$0: expected smac or halfcheetah, got '$lane'" >&2; exit 2 ;;
esac
