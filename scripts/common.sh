# Sourced by every script here: work from the repository root, and stop with one line
# when the hissd command is missing (a background start without the environment would
# otherwise fail silently into its log).
cd "$(dirname "${BASH_SOURCE[0]}")/.."
command -v hissd >/dev/null || {
  echo "$0: hissd is not on PATH; activate the environment it is installed in" >&2
  exit 2
}
# Runs of one script compile the same programs (a method's update and evaluators at the
# same shapes); the hissd command keeps them in JAX's persistent compilation cache
# (~/.cache/hissd/jax; HISSD_COMPILATION_CACHE=DIR or off), so every run after the first
# loads them instead of compiling again.

# copy_run_records RUN DEST: a finished run's records (config, metric and evaluation logs,
# summary; not its checkpoint) into DEST, which is made if missing: what results/ keeps of
# a run and what `hissd report` reads.
copy_run_records() {
  mkdir -p "$2" && cp "$1"/{config.json,metrics.jsonl,evaluations.jsonl,summary.json} "$2/"
}

# save_run_state RUN SAVED: what a fresh clone needs to go on with RUN, into SAVED: a
# finished run's records, or an unfinished run's last checkpoint (~1 MB) and its logs so
# far (the trainer renames each file into place: the tree is copied before its record, so
# SAVED never describes a tree it lacks). Nothing for a run without a checkpoint yet.
save_run_state() {
  local run=$1 saved=$2 f
  if [[ -f "$run/summary.json" ]]; then
    rm -f "$saved"/checkpoint.*
    copy_run_records "$run" "$saved"
    echo "finished $saved"
  elif [[ -f "$run/checkpoint.json" ]]; then
    mkdir -p "$saved"
    # the trainer may write its next checkpoint between the two copies: copy again until
    # the record's state_sha256 is the copied tree's (records before the field: once)
    for _ in 1 2 3 4 5; do
      cp "$run/checkpoint.msgpack" "$saved/" && cp "$run/checkpoint.json" "$saved/"
      checkpoint_consistent "$saved" && break
    done
    for f in config.json metrics.jsonl evaluations.jsonl; do
      [[ -f "$run/$f" ]] && cp "$run/$f" "$saved/"
    done
    echo "checkpoint at update $(checkpoint_step "$saved") $saved"
  fi
  return 0
}

# save_sweep SWEEP KEPT SAVED: every run of the sweep directory SWEEP: a finished run's
# records into KEPT (what results/ commits; its saved checkpoint dropped), an unfinished
# run's state into SAVED (save_run_state), each under its own METHOD/SET/QUALITY/seedN.
save_sweep() {
  local sweep=$1 kept=$2 saved=$3 config run rel
  for config in $(find "$sweep" -path "*/seed*/config.json" 2>/dev/null | sort); do
    run=$(dirname "$config") rel=${run#"$sweep"/}
    [[ $(basename "$run") =~ ^seed[0-9]+$ ]] || continue
    if [[ -f "$run/summary.json" ]]; then
      copy_run_records "$run" "$kept/$rel" && rm -rf "${saved:?}/$rel"
    else
      save_run_state "$run" "$saved/$rel"
    fi
  done
}

# restore_sweep SWEEP KEPT SAVED: save_sweep's counterpart at a script's start: the sweep
# directory SWEEP made, and every run restored into it from SAVED (unfinished runs'
# checkpoints) and KEPT (finished runs' records), so the sweep resumes the ones and skips
# the others (restore_runs).
restore_sweep() {
  mkdir -p "$1"
  restore_runs "$3" "$1"
  restore_runs "$2" "$1"
}

# lane_options CORE: the command prefix `pin` and the sweep options `lanes` of one lane
# pinned to CORE, or of two lanes, one per core, for `both` (the sweep pins its runs).
lane_options() {
  if [[ $1 == both ]]; then pin=() lanes=(--lanes 2); else pin=(taskset -c "$1") lanes=(--lanes 1); fi
}

checkpoint_consistent() {  # whether a directory's checkpoint tree is the one its record names
  python -c 'import hashlib, json, pathlib, sys
d = pathlib.Path(sys.argv[1])
want = json.loads((d / "checkpoint.json").read_text()).get("state_sha256")
sys.exit(0 if want in (None, hashlib.sha256((d / "checkpoint.msgpack").read_bytes()).hexdigest()) else 1)' "$1"
}

checkpoint_step() {  # the update a run directory's checkpoint was written at (0: none)
  python -c 'import json, pathlib, sys
p = pathlib.Path(sys.argv[1], "checkpoint.json")
print(json.loads(p.read_text())["step"] if p.exists() else 0)' "$1"
}

# restore_runs SAVED_ROOT RUNS_ROOT: every run that save_run_state kept under SAVED_ROOT
# copied to the same place under RUNS_ROOT, unless RUNS_ROOT's copy is finished or has a
# checkpoint at least as far on (the trainer then resumes from the saved checkpoint).
restore_runs() {
  local saved_root=$1 runs_root=$2 config saved run
  for config in $(find "$saved_root" -name config.json 2>/dev/null | sort); do
    saved=$(dirname "$config") run=$runs_root/${saved#"$saved_root"/}
    [[ -f "$run/summary.json" ]] && continue
    if [[ -f "$saved/summary.json" ]] || (( $(checkpoint_step "$saved") > $(checkpoint_step "$run") )); then
      mkdir -p "$run" && cp "$saved"/* "$run/" && echo "restored $run from $saved"
    fi
  done
  return 0
}
