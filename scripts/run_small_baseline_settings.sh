#!/usr/bin/env bash
# ODIS and UPDeT-m at their authors' settings (the defaults now) and at this project's
# earlier ones, at the `small` preset on Marine-Hard data of one quality, 3 seeds, beside
# BC-t: is either setting weaker? Earlier settings: ODIS 4 skills, CQL 1.0, skill
# discovery for 150 of 600 updates, the action decoder trained on in Q-learning; UPDeT-m
# CQL 1.0. The authors' ODIS and both BC-t rows are the small comparison's own runs
# (scripts/run_small_marine_hard.sh, same preset, data and seeds), copied in when finished.
#   scripts/run_small_baseline_settings.sh [QUALITY [LANES [CORE]]]
# QUALITY: default expert. LANES: `both` (default: the ODIS lane on core 0, the UPDeT-m
# lane on core 1), or one lane alone on CORE (default 1), e.g. beside a HiSSD run on the
# other core (ODIS ~10 GB, HiSSD ~11: two fit, three do not): `odis`, `updet-m` (both
# UPDeT-m settings), `updet-m-authors` or `updet-m-earlier` (one setting each, to run the
# UPDeT-m runs on two cores). A killed lane started again resumes its run.
# Runs: runs/baseline-settings/{authors,earlier}/METHOD/marine-hard/QUALITY/seedN, each
# pinned to one core; a killed run resumes from its checkpoint. Finished runs'
# records are copied into the committed results/small-baseline-settings-marine-hard-QUALITY/
# and copied back on a fresh clone. Reports: one per setting in that directory.
set -euo pipefail
. "$(dirname "$0")/common.sh"
quality=${1:-expert} lanes=${2:-both} core=${3:-1}
case $lanes in both | odis | updet-m | updet-m-authors | updet-m-earlier) ;; *)
  echo "$0: LANES is $lanes; expected both, odis, updet-m, updet-m-authors or" \
    "updet-m-earlier" >&2; exit 2 ;; esac
root=runs/baseline-settings kept=results/small-baseline-settings-marine-hard-$quality
odis_earlier=(skills=4 conservative=1.0 pretrain_updates=150 freeze_decoder=false)
updet_earlier=(conservative=1.0)
mkdir -p "$root" "$kept"

# a fresh clone: unfinished runs kept by `scripts/save_in_progress.sh --baseline-settings
# QUALITY` resume from their checkpoints, and the committed records make finished runs skip
restore_runs "results/in-progress/baseline-settings-$quality" "$root"
for summary in "$kept"/*/*/marine-hard/"$quality"/seed*/summary.json; do
  [[ -f "$summary" ]] || continue
  run=$(dirname "$summary") rel=${run#"$kept"/}
  [[ -f "$root/$rel/summary.json" ]] || { mkdir -p "$root/$rel"; cp "$run"/* "$root/$rel/"; }
done
# the small comparison's BC-t (both tables) and ODIS (the authors' settings)
for method in bc-t odis; do
  for seed in 0 1 2; do
    for src in "runs/$method/marine-hard/$quality/seed$seed" \
               "results/small-marine-hard-$quality/$method/seed$seed"; do
      [[ -f "$src/summary.json" ]] || continue
      grep -q "\"quality\": \"$quality\"" "$src/config.json" || continue
      for setting in authors earlier; do
        [[ $method == odis && $setting == earlier ]] && continue
        dest="$root/$setting/$method/marine-hard/$quality/seed$seed"
        [[ -f "$dest/summary.json" ]] || copy_run_records "$src" "$dest"
      done
      break
    done
  done
done

keep() {  # the finished run's records into the committed directory
  local run=$1 rel=${1#"$root"/}
  copy_run_records "$run" "$kept/$rel"
}
run() {
  local core=$1 setting=$2 method=$3 seed=$4; shift 4
  local out="$root/$setting/$method/marine-hard/$quality/seed$seed"
  [[ -f "$out/summary.json" ]] && { echo "skip $out"; return; }
  mkdir -p "$out"
  taskset -c "$core" hissd train --method "$method" --task-set marine-hard \
    --quality "$quality" --seed "$seed" --config small --out "$out" --resume "$@" \
    >> "$out.log" 2>&1 && keep "$out" && echo "done $out" \
    || echo "failed $out (see $out.log); run the script again to resume it"
}
odis_lane() { for s in 0 1 2; do run "$1" earlier odis "$s" "${odis_earlier[@]}"; done; }
updet_lane() {  # CORE [SETTING]: both settings seed by seed, or one
  for s in 0 1 2; do
    [[ ${2:-both} == earlier ]] || run "$1" authors updet-m "$s"
    [[ ${2:-both} == authors ]] || run "$1" earlier updet-m "$s" "${updet_earlier[@]}"
  done
}
case $lanes in
  both) odis_lane 0 & updet_lane 1 & wait ;;
  odis) odis_lane "$core" ;;
  updet-m) updet_lane "$core" ;;
  updet-m-authors) updet_lane "$core" authors ;;
  updet-m-earlier) updet_lane "$core" earlier ;;
esac
for setting in authors earlier; do hissd report "$root/$setting" --out "$kept/$setting"; done
