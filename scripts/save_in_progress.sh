#!/usr/bin/env bash
# Keep long runs in the repository while they are under way, so that a fresh clone goes on
# with them instead of starting over: finished runs' records (config, metrics, evaluations,
# summary) and, for unfinished ones, their last checkpoint (about 1 MB each). The scripts
# that start the runs restore them from here (scripts/common.sh restore_runs).
#   scripts/save_in_progress.sh [TASK_SET QUALITY]   the small comparison
#       (scripts/run_small_marine_hard.sh; default marine-hard expert), saved to
#       results/in-progress/small-TASK_SET-QUALITY/METHOD/seedN
#   scripts/save_in_progress.sh --ablations TASK_SET   (scripts/run_small_ablations.sh)
#   scripts/save_in_progress.sh --baseline-settings QUALITY
#       (scripts/run_small_baseline_settings.sh)
#       unfinished runs only (those scripts commit finished runs' records themselves;
#       --ablations copies finished ones into results/small-ablations-TASK_SET-expert/
#       too), saved to results/in-progress/ablations-TASK_SET/ and
#       results/in-progress/baseline-settings-QUALITY/ in the runs' own layout
# Then commit results/in-progress/.
set -euo pipefail
. "$(dirname "$0")/common.sh"
unfinished() {  # save_run_state for every unfinished run of quality $3 under $1 into $2;
  local runs_root=$1 dest=$2 quality=$3 kept=${4:-} config run  # finished ones are dropped
  for config in $(find "$runs_root" -path "*/$quality/seed*/config.json" 2>/dev/null | sort); do
    run=$(dirname "$config")
    [[ $(basename "$run") =~ ^seed[0-9]+$ ]] || continue  # not a run set aside (.other-data)
    if [[ -f "$run/summary.json" ]]; then
      rm -rf "${dest:?}/${run#"$runs_root"/}"
      # and, given KEPT ($4), their records copied there now: the ablation script copies
      # them only once all of a seed's runs are done, which a session may not see
      [[ -z $kept ]] || copy_run_records "$run" "$kept/${run#"$runs_root"/}"
    else
      save_run_state "$run" "$dest/${run#"$runs_root"/}"
    fi
  done
}
case ${1:-} in
  --ablations) unfinished "runs/ablations-$2" "results/in-progress/ablations-$2" expert \
    "results/small-ablations-$2-expert" ;;
  --baseline-settings)
    unfinished runs/baseline-settings "results/in-progress/baseline-settings-$2" "$2" ;;
  *)
    task_set=${1:-marine-hard} quality=${2:-expert}
    dest=results/in-progress/small-$task_set-$quality
    for config in runs/*/"$task_set"/"$quality"/seed*/config.json; do
      [[ -f "$config" ]] || continue
      run=$(dirname "$config") method=${config#runs/}; method=${method%%/*}
      save_run_state "$run" "$dest/$method/$(basename "$run")"
    done ;;
esac
