# Sourced by every script here: work from the repository root, and stop with one line
# when the hissd command is missing (a background start without the environment would
# otherwise fail silently into its log).
cd "$(dirname "${BASH_SOURCE[0]}")/.."
command -v hissd >/dev/null || {
  echo "$0: hissd is not on PATH; activate the environment it is installed in" >&2
  exit 2
}
# Runs of one script compile the same programs (a method's update and evaluators at the
# same shapes): JAX's persistent compilation cache lets every run after the first load
# them instead of compiling again (minutes per run on this CPU). Same programs, same
# numbers; delete the directory to reclaim its disk space.
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$PWD/runs/.jax-cache}

# copy_run_records RUN DEST: a finished run's records (config, metric and evaluation logs,
# summary; not its checkpoint) into DEST, which is made if missing: what results/ keeps of
# a run and what `hissd report` reads.
copy_run_records() {
  mkdir -p "$2" && cp "$1"/{config.json,metrics.jsonl,evaluations.jsonl,summary.json} "$2/"
}
